"""HOI on real motion: turn any body motion (a library clip or a user BVH) into an HOI sequence.

``compose(clip, rng, cfg) -> dict`` (the same keys as ``synth.generate_motion``, so
``dataset.make_sequence(motion_fn=...)`` turns it into a schema-1 sequence with IMUs and noise)
puts one catalogue object (``imuhoi_jax.motion.objects``) where a hand actually goes:

* **Pick-ups and put-downs** happen at reach endpoints of a wrist trajectory: frames where the
  wrist is slow (speed minima), preferring low wrists and a palm that faces the grasp. At a
  pick-up the object rests upright (a yaw only) with the hand at its grasp's wrist point
  (``ObjectSpec.wrist_point``); its support is the floor or a surface at the height of the
  object's bottom (a table, a shelf, a bench).
* **Holds** are rigid in the hand frame (the object-frame wrist offset is constant within a
  contact segment, DESIGN section 4): one hand (top or handle grasp), two hands where the wrists
  keep the object's grasp width (side grasps, the object frame spanned by the wrists), and **hand
  transfers** where the wrists meet (the other hand takes the object, both in contact for a few
  frames). A put-down is only allowed where the object is nearly upright and above the floor, and
  no hold lets the object go through the floor.
* **Arm IK** (optional, ``cfg.arm_ik``): when the object's bottom at a pick-up would float a
  little above the floor (< ``floor_snap``), it is put on the floor and the arm reaches down to it
  with two-bone IK blended in around the pick-up; used IK is flagged in ``activity`` ("+ik").
* A put-down object stays where it is: it is picked up again only at a moment when a wrist comes
  back to its grasp (within ``regrasp_dist``), so an object never jumps.
* Between holds the object rests where it was put, still; a sequence may start mid-hold (a crop
  of a longer recording) or hold nothing at all (the object at rest away from the body's path).
* **Randomised grasps** (``cfg.grasp_random``, the share of sequences; flagged "+grasp"): what a
  real user does. The object IMU is strapped on in a uniformly random orientation (``obj_mount``
  in the result, the sensor frame in the object frame; ``obj_pos`` / ``obj_rot`` stay the
  object's); each one-hand pick-up takes the object anywhere on its surface (the wrist 6-12 cm
  from the object's centre, or 2-5 cm off the surface of a larger object, any direction:
  ``objects.grasp_ok``), from a rest on any of its faces (boxes; cylinders and tools on either
  end / side of their Y axis), at whatever speed the wrist has up to ``cfg.grasp_speed_max``
  (pick-ups, put-downs and two-hand holds; not only at speed minima); a hand-over needs the
  taking wrist at such a grasp too. Two-hand holds keep their side grasps. The extra draws come
  from a generator seeded by one draw of ``rng``, made only when ``grasp_random > 0``: at 0 the
  output is exactly that of the composer without the option.

Labels by construction: ``contact`` per hand, ``obj_moving`` (the object's own motion), and
``foot_contact`` (ankle slow and near its lowest height).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from imuhoi_jax.model import body
from imuhoi_jax.motion import objects
from imuhoi_jax.motion.synth_motion import min_rot, rot_axis, two_bone_ik
from imuhoi_jax.motion.objects import OBJECTS

ONE_HAND = ("box_small", "bottle", "box_medium", "bucket", "bat", "racket", "broom")
TWO_HAND = ("box_small", "box_medium", "bucket", "crate", "drum", "box_large")
FOOT_LABEL_JOINTS = {"ball": body.FOOT_JOINTS, "ankle": body.ANKLE_JOINTS}  # ComposeConfig.foot_label
L_WRIST, R_WRIST = body.HAND_JOINTS


@dataclasses.dataclass(frozen=True)
class ComposeConfig:
    """Shares and limits of the composer (times in s, distances in m, angles in degrees)."""

    p_idle: float = 0.08  # no contact in the whole sequence
    p_two_hand: float = 0.25  # try a two-hand hold first
    p_start_held: float = 0.3  # the sequence begins mid-hold
    p_transfer: float = 0.5  # a one-hand hold ends in a hand-over where the wrists meet
    hold_s: tuple = (1.0, 5.0)
    rest_s: tuple = (0.5, 2.5)  # object at rest between two holds, at least
    max_speed: float = 0.8  # m/s: the wrist at a pick-up / put-down
    max_rest_tilt_deg: float = 30.0
    two_hand_tol: float = 0.05  # |wrist distance - grasp width| during a two-hand hold
    transfer_dist: float = 0.30  # wrists this close allow a hand-over
    transfer_overlap: int = 3  # frames both hands hold during a hand-over
    floor_snap: float = 0.15
    regrasp_dist: float = 0.08  # a put-down object is picked up again only by a wrist this close
    arm_ik: bool = True
    # which joint's speed labels a planted foot: "ball" the ball-of-foot joints 10 / 11 (flat
    # stance and heel-off, as the generator labels its feet); "ankle" joints 7 / 8 (the rule the
    # data of v2-real and v3's round 1 were made with)
    foot_label: str = "ball"
    grasp_random: float = 0.0  # share of sequences with randomised grasps (mount, grasp point, speed)
    grasp_speed_max: float = 1.5  # m/s: the wrist at a pick-up / put-down of a randomised sequence

    def __post_init__(self):
        if self.foot_label not in FOOT_LABEL_JOINTS:
            raise ValueError(f"ComposeConfig.foot_label: expected one of {sorted(FOOT_LABEL_JOINTS)}, "
                             f"found {self.foot_label!r}")
        if not 0.0 <= self.grasp_random <= 1.0:
            raise ValueError(f"ComposeConfig.grasp_random: expected a share in [0, 1], found {self.grasp_random!r}")
        if not self.grasp_speed_max > 0:
            raise ValueError(f"ComposeConfig.grasp_speed_max: expected a speed > 0 m/s, found {self.grasp_speed_max!r}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ComposeConfig":
        d = dict(d)
        for k in ("hold_s", "rest_s"):
            if k in d:
                d[k] = tuple(d[k])
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"ComposeConfig: unknown fields {sorted(unknown)}")
        return cls(**d)


@functools.lru_cache(maxsize=None)
def _vertices(name):
    return np.asarray(objects.object_mesh(name).vertices, np.float64)


def _lowest(verts, R, c):
    """Lowest world height of the object's vertices. R (..., 3, 3), c (..., 3) -> (...)."""
    return np.min(np.einsum("...ij,vj->...vi", R, verts)[..., 1], -1) + c[..., 1]


def _tilt_deg(R):
    return np.degrees(np.arccos(np.clip(R[..., 1, 1], -1.0, 1.0)))


def _rest_turns(spec):
    """Object rotations of the faces a randomised object may rest on: each turns one object axis
    to world +Y (boxes: any of ±X, ±Y, ±Z; cylinders and tools: ±Y). -> (k, 3, 3)."""
    axes = [(1, 0.0), (0, np.pi)]  # +Y up; -Y up (half a turn about X)
    if len(spec.parts) == 1 and spec.parts[0].kind == "box":
        axes += [(2, np.pi / 2), (2, -np.pi / 2), (0, np.pi / 2), (0, -np.pi / 2)]  # ±X up, ±Z up
    return np.stack([rot_axis(ax, ang) for ax, ang in axes])


def _rest_tilt_deg(spec, R):
    """Angle (deg) between world +Y and the nearest object axis a face it may rest on turns up
    (``_rest_turns``). R (..., 3, 3) -> (...)."""
    up_axes = _rest_turns(spec)[:, 1, :]  # (k, 3): Q_k^T e_y, the object axis each turn puts up
    return np.degrees(np.arccos(np.clip((R[..., 1, None, :] * up_axes).sum(-1).max(-1), -1.0, 1.0)))


class _Scene:
    """The body's hands over time and the object's track being written. ``grng``: the generator
    of a randomised sequence's grasp draws (None: the grasps of the catalogue)."""

    def __init__(self, clip, rng, cfg: ComposeConfig, grng=None):
        self.clip, self.rng, self.cfg, self.grng = clip, rng, cfg, grng
        self.speed_max = cfg.max_speed if grng is None else cfg.grasp_speed_max
        self.G, self.J = clip.joints()
        self.T, self.fps = clip.n_frames, clip.fps
        self.W = self.J[:, [L_WRIST, R_WRIST]]  # (T, 2, 3)
        self.RH = self.G[:, [L_WRIST, R_WRIST]]  # (T, 2, 3, 3)
        v = np.gradient(self.W, axis=0) * self.fps if self.T > 1 else np.zeros_like(self.W)
        self.speed = np.linalg.norm(v, axis=-1)  # (T, 2)
        self.palm_down = -self.RH[..., 1, 1]  # palm normal (-Y of the hand) . -world Y
        self.contact = np.zeros((self.T, 2), bool)
        self.c = np.full((self.T, 3), np.nan)  # object centre
        self.R = np.full((self.T, 3, 3), np.nan)
        self.flags = []

    def sec(self, s):
        return int(round(s * self.fps))

    def candidates(self, hand, lo, hi, low_pref=True):
        """Frames in [lo, hi) where the wrist(s) move slower than ``speed_max``, weighted for
        sampling: slow frames, low wrists and (one hand) a palm facing down first; with randomised
        grasps any speed and palm direction weigh alike. -> (frames, w)."""
        lo, hi = max(0, lo), min(self.T, hi)
        if hi <= lo:
            return np.zeros(0, int), np.zeros(0)
        hs = [0, 1] if hand == 2 else [hand]
        sp = self.speed[lo:hi, hs].max(1)
        ok = sp < self.speed_max
        f = np.arange(lo, hi)[ok]
        if len(f) == 0:
            return f, np.zeros(0)
        w = np.exp(-sp[ok] / 0.25) if self.grng is None else np.ones(len(f))
        if low_pref:
            y = self.W[f][:, hs, 1].mean(1)
            w = w * np.exp(-np.maximum(y - 0.4, 0.0) / 0.5)
        if hand != 2 and self.grng is None:
            w = w * (0.3 + np.clip(self.palm_down[f, hand], 0.0, 1.0))
        return f, w / w.sum()

    def pick(self, f, w, k=6):
        """Up to k distinct candidate frames, sampled by weight."""
        if len(f) == 0:
            return []
        n = min(k, len(f))
        return [int(x) for x in self.rng.choice(f, size=n, replace=False, p=w)]


def _one_hand_grasp(spec):
    return "handle" if spec.category == "tool" else "top"


def _rest_pose_for_grasp(sc: _Scene, spec, verts, hand, a, grasp):
    """Object resting upright with the hand's wrist at its grasp at frame a; in a randomised
    sequence (``_rest_pose_random``) on a random face with the wrist at a random grasp.
    -> (c, R, lowest height) or None."""
    if sc.grng is not None:
        return _rest_pose_random(sc, spec, verts, hand, a)
    R0 = rot_axis(1, sc.rng.uniform(-np.pi, np.pi))
    c = sc.W[a, hand] - R0 @ spec.wrist_point(grasp)
    low = _lowest(verts, R0, c)
    if low < -0.01:
        return None
    return c, R0, low


def _rest_pose_random(sc: _Scene, spec, verts, hand, a):
    """Object resting on a random face (``_rest_turns``, a random yaw) with the hand's wrist at a
    random grasp (``objects.grasp_candidates``) at frame a: the first grasp that keeps the object
    above the floor and the wrist ``GRASP_CLEARANCE[0]`` above the support (the object's lowest
    point). -> (c, R, lowest height) or None."""
    turns = _rest_turns(spec)
    R0 = rot_axis(1, sc.grng.uniform(-np.pi, np.pi)) @ turns[int(sc.grng.integers(len(turns)))]
    w = sc.W[a, hand]
    for q in objects.grasp_candidates(spec.name, sc.grng):
        c = w - R0 @ q
        low = _lowest(verts, R0, c)
        if low >= -0.01 and w[1] >= low + objects.GRASP_CLEARANCE[0]:
            return c, R0, low
    return None


def _regrasp_frames(sc: _Scene, spec, verts, hand, f, c, R, grasp):
    """Of the candidate frames f, those where ``hand``'s wrist comes back to the object resting at
    (c, R): within ``regrasp_dist`` of its grasp's wrist point, or in a randomised sequence at any
    grasp (``objects.grasp_ok``) above the support. -> list of frames."""
    if len(f) == 0:
        return []
    Wf = sc.W[f, hand]
    if sc.grng is None:
        return [int(x) for x, d in zip(f, np.linalg.norm(Wf - (c + R @ spec.wrist_point(grasp)), axis=-1))
                if d < sc.cfg.regrasp_dist]
    ok = objects.grasp_ok(spec.name, (Wf - c) @ R) & (Wf[:, 1] >= _lowest(verts, R, c) + objects.GRASP_CLEARANCE[0])
    return [int(x) for x in np.asarray(f)[ok]]


def _hold_track(sc: _Scene, hand, a, b, c_a, R_a):
    """Rigid hold by ``hand`` over [a, b): the grasp fixed at frame a. -> (c (n, 3), R (n, 3, 3))."""
    Rg = sc.RH[a, hand].T @ R_a
    pg = sc.RH[a, hand].T @ (c_a - sc.W[a, hand])
    R = sc.RH[a:b, hand] @ Rg
    c = sc.W[a:b, hand] + np.einsum("tij,j->ti", sc.RH[a:b, hand], pg)
    return c, R


def _two_hand_frame(W):
    """Object rotation from the two wrists: +X from the right to the left wrist, +Y world up
    made orthogonal. W (n, 2, 3) -> (n, 3, 3)."""
    x = W[:, 0] - W[:, 1]
    x = x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-9)
    up = np.array([0.0, 1.0, 0.0])
    y = up - x * (x @ up)[:, None]
    y = y / np.maximum(np.linalg.norm(y, axis=-1, keepdims=True), 1e-9)
    z = np.cross(x, y)
    return np.stack([x, y, z], -1)


def _ok_hold(sc, verts, c, R):
    return bool(np.all(_lowest(verts, R, c) > -0.01))


def _put_down_ok(sc, spec, verts, c, R):
    tilt = _tilt_deg(R) if sc.grng is None else _rest_tilt_deg(spec, R)
    return tilt <= sc.cfg.max_rest_tilt_deg and _lowest(verts, R, c) > -0.01


def _plan_one_hand(sc: _Scene, spec, verts, t0, start_held):
    """Write one-hand holds (with hand-overs) from frame t0 on. -> frame where it ended."""
    cfg = sc.cfg
    grasp = _one_hand_grasp(spec)
    t = t0
    hand = int(sc.rng.integers(2))
    first = True
    while t < sc.T - sc.sec(0.5):
        if first and start_held:
            a = 0
            got = None
            for _ in range(8):
                got = _rest_pose_for_grasp(sc, spec, verts, hand, 0, grasp)
                if got:
                    break
            if not got:
                return t
            c_a, R_a, _ = got
        elif not first:
            # picked up again from where it was put down: only where a wrist comes back to it
            lo = t + sc.sec(sc.rng.uniform(*cfg.rest_s))
            c_a, R_a = sc.c[t], sc.R[t]
            a = None
            for h in sc.rng.permutation(2):
                f, w = sc.candidates(int(h), lo, sc.T - sc.sec(0.5))
                near = _regrasp_frames(sc, spec, verts, int(h), f, c_a, R_a, grasp)
                if near:
                    a, hand = int(near[int(sc.rng.integers(len(near)))]), int(h)
                    break
            if a is None:
                return t
        else:
            f, w = sc.candidates(hand, t, sc.T - sc.sec(0.5))
            got = None
            for a in sc.pick(f, w):
                got = _rest_pose_for_grasp(sc, spec, verts, hand, a, grasp)
                if got:
                    break
            if not got:
                return t
            c_a, R_a, low = got
            if cfg.arm_ik and 0.0 < low < cfg.floor_snap and a > sc.sec(0.5):
                if _reach_down(sc, hand, a, low):
                    c_a = c_a - np.array([0.0, low, 0.0])
                    sc.flags.append("ik")
            if t < a:  # at rest, waiting to be picked up
                sc.c[t:a] = np.where(np.isnan(sc.c[t:a]), c_a, sc.c[t:a])
                sc.R[t:a] = np.where(np.isnan(sc.R[t:a]), R_a, sc.R[t:a])
        first = False
        L = sc.sec(sc.rng.uniform(*cfg.hold_s))
        b_nom = min(sc.T, a + max(L, sc.sec(0.6)))
        c, R = _hold_track(sc, hand, a, sc.T, c_a, R_a)
        # a hand-over where the wrists meet inside the hold (randomised: the other wrist at a grasp)
        d = np.linalg.norm(sc.W[:, 0] - sc.W[:, 1], axis=-1)
        if sc.grng is not None:
            q = np.einsum("tji,tj->ti", R, sc.W[a:, 1 - hand] - c)
            d = np.where(np.r_[np.zeros(a, bool), objects.grasp_ok(spec.name, q)], d, np.inf)
        meet = [m for m in range(a + sc.sec(0.4), min(sc.T - 2, b_nom + sc.sec(1.0))) if d[m] < cfg.transfer_dist]
        if meet and sc.rng.random() < cfg.p_transfer:
            m = int(meet[int(sc.rng.integers(len(meet)))])
            if _ok_hold(sc, verts, c[: m - a], R[: m - a]):
                sc.c[a:m], sc.R[a:m] = c[: m - a], R[: m - a]
                c_a, R_a = c[m - a], R[m - a]  # where the first hand has it at the hand-over
                k = min(cfg.transfer_overlap, sc.T - m)
                sc.contact[a:m + k, hand] = True
                hand = 1 - hand
                a = m
                b_nom = min(sc.T, m + max(sc.sec(sc.rng.uniform(*cfg.hold_s)), sc.sec(0.6)))
                c, R = _hold_track(sc, hand, m, sc.T, c_a, R_a)
                sc.flags.append("transfer")
        # put down at a slow, nearly upright moment near b_nom (or hold to the end); it rests in
        # its pose of the last held frame, which a randomised sequence checks (else the next one)
        b = None
        last = 1 if sc.grng is not None else 0
        if b_nom < sc.T:
            f, w = sc.candidates(hand, b_nom - sc.sec(0.5), b_nom + sc.sec(1.0), low_pref=False)
            for cand in sc.pick(f, w, k=12):
                k = cand - a - last
                if cand > a + sc.sec(0.5) and _put_down_ok(sc, spec, verts, c[k], R[k]) and \
                        _ok_hold(sc, verts, c[: cand - a], R[: cand - a]):
                    b = cand
                    break
        if b is None:
            if not _ok_hold(sc, verts, c, R):  # held to the end it would go through the floor:
                sc.c[a:] = np.where(np.isnan(sc.c[a:]), c_a, sc.c[a:])  # drop the hold
                sc.R[a:] = np.where(np.isnan(sc.R[a:]), R_a, sc.R[a:])
                return sc.T
            b = sc.T
        sc.c[a:b], sc.R[a:b] = c[: b - a], R[: b - a]
        sc.contact[a:b, hand] = True
        if b >= sc.T:
            return sc.T
        sc.c[b:], sc.R[b:] = c[b - a - 1], R[b - a - 1]  # resting where it was put
        t = b
    return t


def _plan_two_hand(sc: _Scene, spec, verts, start_held):
    """One two-hand hold where the wrists keep the grasp width. -> True if written."""
    cfg = sc.cfg
    wl, wr = spec.wrist_point("side_l"), spec.wrist_point("side_r")
    width = float(np.linalg.norm(wl - wr))
    d = np.linalg.norm(sc.W[:, 0] - sc.W[:, 1], axis=-1)
    good = np.abs(d - width) < cfg.two_hand_tol
    # runs of good frames at least hold_s[0] long
    runs, s = [], None
    for i, g in enumerate(np.append(good, False)):
        if g and s is None:
            s = i
        elif not g and s is not None:
            if i - s >= sc.sec(cfg.hold_s[0]):
                runs.append((s, i))
            s = None
    if not runs:
        return False
    a0, b0 = runs[int(sc.rng.integers(len(runs)))]
    a = a0 if (start_held and a0 == 0) else int(a0 + sc.rng.integers(0, max(1, (b0 - a0) // 3)))
    b = int(min(b0, a + sc.sec(sc.rng.uniform(*cfg.hold_s))))
    if b - a < sc.sec(cfg.hold_s[0] * 0.8):
        return False
    ends = [f for f in (a, b) if 0 < f < sc.T]  # the pick-up and put-down frames inside the clip
    if sc.grng is not None and ends and sc.speed[ends].max() >= sc.speed_max:
        return False
    W = sc.W[a:b]
    R = _two_hand_frame(W)
    mid_o = 0.5 * (wl + wr)
    c = W.mean(1) - np.einsum("tij,j->ti", R, mid_o)
    # the object is upright (a yaw) when it rests before and after
    if not (_ok_hold(sc, verts, c, R) and _tilt_deg(R[0]) <= cfg.max_rest_tilt_deg):
        return False
    if b < sc.T and not _put_down_ok(sc, spec, verts, c[-1], R[-1]):
        return False
    sc.c[a:b], sc.R[a:b] = c, R
    sc.c[:a], sc.R[:a] = c[0], R[0]
    sc.c[b:], sc.R[b:] = c[-1], R[-1]
    sc.contact[a:b] = True
    sc.flags.append("two_hand")
    return True


def _place_away(sc: _Scene, spec, verts):
    """The object at rest away from the body's path, on the floor or a surface."""
    root = sc.J[:, 0]
    for _ in range(50):
        ang = sc.rng.uniform(-np.pi, np.pi)
        r = sc.rng.uniform(0.8, 2.5)
        p = root[0] + r * np.array([math.cos(ang), 0.0, math.sin(ang)])
        if np.min(np.linalg.norm((root - p)[:, [0, 2]], axis=-1)) > spec.size_hint + 0.5:
            break
    R0 = rot_axis(1, sc.rng.uniform(-np.pi, np.pi))
    if sc.grng is not None:
        turns = _rest_turns(spec)
        R0 = R0 @ turns[int(sc.grng.integers(len(turns)))]
    h = 0.0 if sc.rng.random() < 0.5 else sc.rng.uniform(0.4, 1.0)
    c = np.array([p[0], 0.0, p[2]])
    c[1] = h - _lowest(verts, R0, c)
    sc.c[:], sc.R[:] = c, R0


def _reach_down(sc: _Scene, hand, a, drop) -> bool:
    """Two-bone arm IK: the wrist reaches ``drop`` m lower around frame a (a bump over +-0.4 s).
    Rewrites the clip's arm rotations in place (sc.clip, sc.G, sc.J, sc.W, sc.RH). -> success."""
    sh, el, wr = (16, 18, 20) if hand == 0 else (17, 19, 21)
    n = sc.sec(0.4)
    lo, hi = max(0, a - n), min(sc.T, a + n + 1)
    u = np.clip(1.0 - np.abs(np.arange(lo, hi) - a) / max(n, 1), 0.0, 1.0)
    u = u * u * (3 - 2 * u)
    l1 = float(np.linalg.norm(sc.clip.offsets[el]))
    l2 = float(np.linalg.norm(sc.clip.offsets[wr]))
    pose = sc.clip.pose.copy()
    for i, t in enumerate(range(lo, hi)):
        S, E, Wp = sc.J[t, sh], sc.J[t, el], sc.J[t, wr]
        target = Wp - np.array([0.0, drop * u[i], 0.0])
        if np.linalg.norm(target - S) > 0.995 * (l1 + l2):
            return False
        pole = E - S
        e_new = two_bone_ik(S, target, l1, l2, pole)[0]
        # rotate the upper arm so the elbow moves to e_new, then the forearm to the target
        Gs, Ge = sc.G[t, sh], sc.G[t, el]
        R1 = min_rot((E - S)[None], (e_new - S)[None])[0]
        Gs_new = R1 @ Gs
        Ge_tmp = R1 @ Ge
        R2 = min_rot((Ge_tmp @ sc.clip.offsets[wr])[None], (target - e_new)[None])[0]
        Ge_new = R2 @ Ge_tmp
        Gpar = sc.G[t, body.SMPL_PARENTS[sh]]
        pose[t, sh] = Gpar.T @ Gs_new
        pose[t, el] = Gs_new.T @ Ge_new
        pose[t, wr] = Ge_new.T @ sc.G[t, wr]  # the hand keeps its world rotation
    sc.clip = sc.clip.replace(pose=pose)
    sc.G, sc.J = sc.clip.joints()
    sc.W = sc.J[:, [L_WRIST, R_WRIST]]
    sc.RH = sc.G[:, [L_WRIST, R_WRIST]]
    return True


def compose(clip, rng, cfg: ComposeConfig | None = None, obj_name: str | None = None) -> dict:
    """An HOI sequence on ``clip`` (a ``realmotion.Clip``). -> dict like ``synth.generate_motion``:
    pose (T, 24, 3, 3), root (T, 3), joints (T, 24, 3), global_rot, offsets (24, 3), obj_pos (T, 3)
    (the object IMU's mounting point), obj_rot (T, 3, 3), contact (T, 2), foot_contact (T, 2),
    obj_moving (T,), object, activity (the clip and what the object does, "+"-joined), subject;
    a sequence with randomised grasps (``cfg.grasp_random``, "+grasp") also ``obj_mount`` (3, 3),
    the object IMU's frame in the object frame."""
    from imuhoi_jax.io.convert.common import foot_contact_labels, object_moving
    from imuhoi_jax.rotations_np import quat_to_matrix

    cfg = cfg or ComposeConfig()
    grng = np.random.default_rng(int(rng.integers(2**62))) if cfg.grasp_random > 0 else None
    if grng is not None and not grng.random() < cfg.grasp_random:
        grng = None
    sc = _Scene(clip, rng, cfg, grng)
    r = rng.random()
    idle = r < cfg.p_idle
    two = (not idle) and rng.random() < cfg.p_two_hand
    start_held = rng.random() < cfg.p_start_held
    done = False
    if two:
        for name in rng.permutation(TWO_HAND):
            if obj_name and name != obj_name:
                continue
            spec = OBJECTS[str(name)]
            verts = _vertices(spec.name)
            if _plan_two_hand(sc, spec, verts, start_held):
                done = True
                break
    if not done:
        name = obj_name or str(rng.choice(ONE_HAND))
        spec = OBJECTS[name]
        verts = _vertices(name)
        if not idle:
            t = _plan_one_hand(sc, spec, verts, 0, start_held)
            if t < sc.T and np.isnan(sc.c[t:]).any():
                last = np.flatnonzero(~np.isnan(sc.c[:, 0]))
                if len(last):
                    k = last[-1]
                    sc.c[k + 1:], sc.R[k + 1:] = sc.c[k], sc.R[k]
        if np.isnan(sc.c).any():
            sc.contact[:] = False
            _place_away(sc, spec, verts)
            sc.flags.append("idle")
    ref = spec.ref_point
    obj_pos = sc.c + np.einsum("tij,j->ti", sc.R, ref)
    moving = object_moving(obj_pos, sc.R, sc.fps)
    foot = foot_contact_labels(sc.J, sc.fps, floor_margin=0.08, foot=FOOT_LABEL_JOINTS[cfg.foot_label])
    f32 = lambda x: np.ascontiguousarray(x, np.float32)
    if grng is not None:
        sc.flags.append("grasp")
    acts = [clip.name] + sorted(set(sc.flags))
    if sc.contact.any() and "two_hand" not in sc.flags:
        acts.append("hold_" + "".join(s for s, h in (("L", 0), ("R", 1)) if sc.contact[:, h].any()))
    out = {
        "pose": f32(sc.clip.pose), "root": f32(sc.clip.root), "joints": f32(sc.J), "global_rot": f32(sc.G),
        "offsets": f32(sc.clip.offsets), "obj_pos": f32(obj_pos), "obj_rot": f32(sc.R),
        "contact": sc.contact.copy(), "foot_contact": foot, "obj_moving": moving,
        "object": spec.name, "activity": "+".join(acts), "subject": f"cmu_{clip.subject}" if clip.subject.isdigit() else clip.subject,
    }
    if grng is not None:
        out["obj_mount"] = quat_to_matrix(grng.standard_normal(4))  # uniform over rotations
    return out
