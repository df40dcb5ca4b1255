"""A T-pose for rigs whose zero pose is not one (``imuhoi convert bvh --rest auto``).

`retarget.retarget` expresses SMPL rotations relative to a rest pose of the rig, so the rest must be
SMPL's: a T-pose facing +Z, left at +X, palms down. Many rigs record none: the Bandai Namco
files' zero pose lays every bone along its parent's X axis and no clip holds a T-pose.

`zero_pose_is_tpose` tests the rig's zero pose (spine up, legs down and straight, arms straight
and level, the left arm on the left hip's side); `solve_tpose` builds a T-pose from the rig where
it fails:

- **swing**: every mapped bone (a joint towards the next mapped joint of its chain) is turned onto
  its SMPL T-pose direction: spine, neck up; legs down; collars and arms along +-X; the foot along
  SMPL's ankle-to-toe direction (forward and down).
- **twist** about the bone, from the rig itself:
  - pelvis: the hip line onto +X; chest (spine3): the shoulder line onto +X;
  - thigh and upper arm: the knee / elbow flexion axis, estimated from the motion (the principal
    axis of the hinge's rotations away from its straightest frame; signed so that flexion is a
    positive angle), onto SMPL's: +X for the knees, -Y / +Y for the left / right elbow (the
    forearm bends forward). Where a hinge hardly moves in the clip (< 20 degrees), the axis is
    the hip line carried into the thigh / upper arm frame (a standing body's flexion axis);
  - shin and forearm: the rig's own hinge at its straightest frame, then swung straight;
  - spine1/spine2, neck, collars, feet, hands, head: the rig's zero rotation relative to the
    parent, then swung (hands and feet follow forearm and shin).

Joints the map does not use keep their zero local rotation. All in the file's world and units:
``(global rest rotations (J, 3, 3), rest positions (J, 3))`` of every BVH joint.

**Zero-length bones** (the CMU MotionBuilder-friendly rig: ``LowerBack``, ``Neck``, the collars
``LeftShoulder`` / ``RightShoulder`` and the hands ``LeftFingerBase`` / ``RightFingerBase`` sit at
their parent's place, ``OFFSET 0 0 0``): a bone with no length has no direction to swing, so the
joint is merged with its parent (it keeps its zero rotation relative to it; listed in
``info["zero_length"]``). A bone the solve cannot do without (the pelvis' spine and hip lines, the
thighs, shins, upper arms and forearms that the hinges are estimated on) raises `RestSolveError`
naming the joint; `rest_auto` then falls back to the zero pose and says why (``info["fallback"]``).
No division or eigen-decomposition runs on a degenerate vector: every one is guarded, and
`rest_auto` turns any floating-point error left into the same fallback.
"""

from __future__ import annotations

import numpy as np

from imuhoi_jax.model import body
from imuhoi_jax.io.bvh_kinematics import axis_to_y, bvh_forward_kinematics, fk_from_local, local_transforms
from imuhoi_jax.io.skeletons import present_parents, rest_frame
from imuhoi_jax.motion.synth_motion import R_to_aa, min_rot

TPOSE_TOL_DEG = 20.0  # the zero-pose T-pose test's tolerance on every bone direction
HINGE_MIN_RANGE_DEG = 20.0  # below this a hinge's flexion axis is not estimated from the motion
HINGE_SNAP_DEG = 20.0  # an estimated flexion axis this close to a joint axis is that axis
MAX_FRAMES = 600  # frames used for the estimates (evenly spaced)
# a bone shorter than this share of the rig's longest OFFSET has no direction (the MotionBuilder-
# friendly CMU rig's zero offsets are exactly 0; real bones are >= 1 % of the longest)
ZERO_BONE_REL = 1e-6


class RestSolveError(ValueError):
    """The T-pose solve cannot run on this rig; ``joint`` names the SMPL joint, the message why."""

    def __init__(self, joint: str, why: str):
        super().__init__(f"{joint}: {why}")
        self.joint = joint

_X, _Y, _Z = np.eye(3)
# SMPL T-pose direction of the bone each joint owns (towards its chain child); pelvis and spine3
# are set by two lines each (`_TRIADS`), leaves follow their parent
_BONE_TARGET = {
    "spine1": _Y, "spine2": _Y, "neck": _Y,
    "left_hip": -_Y, "right_hip": -_Y, "left_knee": -_Y, "right_knee": -_Y,
    "left_ankle": None, "right_ankle": None,  # SMPL's ankle -> foot direction (filled below)
    "left_collar": _X, "right_collar": -_X, "left_shoulder": _X, "right_shoulder": -_X,
    "left_elbow": _X, "right_elbow": -_X, "left_wrist": _X, "right_wrist": -_X,
}
_SMPL_DIR = body.default_offsets(1.75).astype(np.float64)
for _s, _j in (("left", 10), ("right", 11)):
    _BONE_TARGET[f"{_s}_ankle"] = _SMPL_DIR[_j] / np.linalg.norm(_SMPL_DIR[_j])
# hinge (owner of the bone above it): (child joint, SMPL flexion axis of the child in the T-pose)
_HINGES = {"left_hip": ("left_knee", _X), "right_hip": ("right_knee", _X),
           "left_shoulder": ("left_elbow", -_Y), "right_shoulder": ("right_elbow", _Y)}
# joints resting at the rig's zero rotation relative to their parent, unswung (the rig's spine
# curve; toes follow the foot)
_ZERO_REL = ("spine1", "spine2", "spine3", "neck", "left_foot", "right_foot")
# the main chain child of each SMPL joint (spine3 -> neck, not a collar)
_CHAIN = {j: min((c for c in range(24) if body.SMPL_PARENTS[c] == j), default=None) for j in range(24)}
_CHAIN[0] = 3  # the pelvis' chain goes up the spine
J = {n: i for i, n in enumerate(body.JOINT_NAMES)}


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _eps(clip) -> float:
    """The length below which a bone of ``clip`` has no direction (file units)."""
    return ZERO_BONE_REL * float(np.max(np.linalg.norm(clip.offsets, axis=-1), initial=0.0))


def _unit_or_raise(v, eps: float, joint: str, what: str):
    """v / |v| (..., 3); `RestSolveError` naming ``joint`` when any |v| <= eps."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if not np.all(n > eps):
        raise RestSolveError(joint, f"{what} has zero length")
    return v / n


def _triad(v1, v2, t1, t2, eps: float = 0.0, joint: str = "") -> np.ndarray:
    """Rotation R with R v1 = t1 (directions) and R v2 in the half plane of t1 and t2.
    `RestSolveError` naming ``joint`` when v1 has no length or v2 lies along it."""
    def frame(a, b, what):
        e1 = _unit_or_raise(a, eps, joint, what)
        e2 = _unit_or_raise(b - np.dot(b, e1) * e1, eps * 1e-3 + 1e-12 * np.linalg.norm(b), joint,
                            f"the second line of its {what} (it lies along the first)")
        return np.stack([e1, e2, np.cross(e1, e2)], 1)

    return frame(t1, t2, "target frame") @ frame(v1, v2, "bone").T


def _chain_vector(clip, a: int, b: int, trans) -> np.ndarray:
    """BVH joint b relative to its ancestor a in a's frame, every joint between at zero rotation."""
    v = np.zeros(3)
    k = b
    while k != a:
        v += trans[k]
        k = clip.parents[k]
        if k < 0:
            raise ValueError(f"{clip.names[b]} is not below {clip.names[a]}")
    return v


def _anchor(idx, j):
    """The next mapped SMPL joint along j's main chain (None for a leaf)."""
    c = _CHAIN[j]
    while c is not None and idx[c] is None:
        c = _CHAIN[c]
    return c


def _frames(clip):
    stride = max(1, clip.n_frames // MAX_FRAMES)
    rot, trans = local_transforms(clip, clip.frames[::stride])
    return fk_from_local(clip, rot, trans)


def _up_axis(idx, P) -> np.ndarray:
    """The file's world up (a signed coordinate axis) from the motion: the median head-over-ankles."""
    v = P[:, idx[15]] - 0.5 * (P[:, idx[7]] + P[:, idx[8]])
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if not np.any(n > 0):
        raise RestSolveError("head", "the head is at the ankles in every frame: no up axis")
    m = np.median(v[n[:, 0] > 0] / n[n[:, 0] > 0], 0)
    k = int(np.argmax(np.abs(m)))
    e = np.zeros(3)
    e[k] = np.sign(m[k])
    return e


def zero_pose_is_tpose(clip, idx, tol_deg: float = TPOSE_TOL_DEG) -> tuple[bool, str]:
    """Is the rig's zero pose a T-pose? -> (verdict, the first failed check or "")."""
    fr, _ = rest_frame(clip, "zero")
    _, P = bvh_forward_kinematics(clip, fr)
    P = P[0]
    p = {n: P[idx[i]] for n, i in J.items() if idx[i] is not None}
    eps = _eps(clip)
    up = p["head"] - 0.5 * (p["left_ankle"] + p["right_ankle"])
    if np.linalg.norm(up) <= max(eps, 1e-9):
        return False, "the head is at the feet"
    up = _unit(up)
    hip = p["left_hip"] - p["right_hip"]
    hip = hip - np.dot(hip, up) * up
    if np.linalg.norm(hip) <= eps:
        return False, "the hips coincide"
    hip = _unit(hip)
    cos = np.cos(np.deg2rad(tol_deg))

    def along(a, b, d):  # a bone of no length points nowhere: not along d
        v = p[b] - p[a]
        n = np.linalg.norm(v)
        return bool(n > eps) and float(np.dot(v / max(n, 1e-300), d)) >= cos

    checks = [(along("pelvis", "head", up), "the spine is not up"),
              (along("left_hip", "left_knee", -up) and along("left_knee", "left_ankle", -up), "the left leg is not down"),
              (along("right_hip", "right_knee", -up) and along("right_knee", "right_ankle", -up), "the right leg is not down"),
              (along("left_shoulder", "left_elbow", hip) and along("left_elbow", "left_wrist", hip),
               "the left arm is not straight out at the left"),
              (along("right_shoulder", "right_elbow", -hip) and along("right_elbow", "right_wrist", -hip),
               "the right arm is not straight out at the right")]
    for ok, why in checks:
        if not ok:
            return False, why
    return True, ""


def _hinge_axis(clip, idx, G, P, owner: str, child: str):
    """Flexion axis of the hinge ``child`` in the frame of ``owner`` (its SMPL parent), signed so
    that flexion is positive, and the hinge's relative rotation at its straightest frame.
    -> (axis (3,), R_straight (3, 3), range_deg, "motion" | "hip line")."""
    a, b = idx[J[owner]], idx[J[child]]
    eps = _eps(clip)
    tip = idx[_anchor(idx, J[child])]
    Rrel = np.swapaxes(G[:, a], -1, -2) @ G[:, b]  # (F, 3, 3) the hinge in the owner's frame
    d_up = _unit_or_raise(P[:, b] - P[:, a], eps, owner, f"the bone {owner} -> {child}")
    d_lo = _unit_or_raise(P[:, tip] - P[:, b], eps, child, f"the bone below {child}")
    k = int(np.argmax(np.sum(d_up * d_lo, -1)))  # straightest frame
    rv = R_to_aa(Rrel @ np.swapaxes(Rrel[k], -1, -2))
    # flexion is about an axis across the limb: the twist about the lower bone (pronation, tibial
    # rotation) is taken out before the principal axis
    bone = _unit_or_raise(Rrel[k] @ _chain_vector(clip, b, tip, clip.offsets), eps, child,
                          f"the bone below {child}")
    rv = rv - np.outer(rv @ bone, bone)
    rng = float(np.rad2deg(np.linalg.norm(rv, axis=-1).max()))
    if rng >= HINGE_MIN_RANGE_DEG:
        w, V = np.linalg.eigh(np.einsum("fi,fj->ij", rv, rv))
        ax, src = V[:, -1], "motion"
        if np.mean(rv @ ax) < 0:
            ax = -ax
    else:
        # a standing body flexes knees about its left direction, hanging elbows about its right
        hl = _unit_or_raise(P[:, idx[J["left_hip"]]] - P[:, idx[J["right_hip"]]], eps, "pelvis",
                            "the hip line (left_hip -> right_hip)")
        ax = _unit_or_raise(np.einsum("fji,fj->i", G[:, a], hl), 1e-9, owner,
                            "the hip line carried into its frame")
        ax, src = (ax if child.endswith("knee") else -ax), "hip line"
    # rigs hinge about one of their frame axes: snap to it when close, so that every clip of a
    # rig gets the same rest
    k_ax = int(np.argmax(np.abs(ax)))
    if np.abs(ax[k_ax]) >= np.cos(np.deg2rad(HINGE_SNAP_DEG)):
        ax = np.sign(ax[k_ax]) * np.eye(3)[k_ax]
        src += f", snapped to the {owner} frame's {'xyz'[k_ax]} axis"
    return ax, Rrel[k], rng, src


def solve_tpose(clip, idx) -> tuple[np.ndarray, np.ndarray, dict]:
    """A T-pose of the rig (module docstring). idx: (24,) BVH joint per SMPL joint or None.
    -> (Gr (J, 3, 3) global rest rotations, Pr (J, 3) rest positions, info)."""
    G, P = _frames(clip)
    C = axis_to_y(_up_axis(idx, P))  # file world -> Y up; targets below are in that frame
    trans = clip.offsets  # the rest: every joint at its OFFSET
    smpl_of = {b: j for j, b in enumerate(idx) if b is not None}
    hinge = {}
    for owner, (child, _) in _HINGES.items():
        hinge[owner] = _hinge_axis(clip, idx, G, P, owner, child)
    # the hinges' rest relative to their mapped SMPL parent: the rig's own at its straightest frame
    rpar = present_parents(idx)
    rel = {child: hinge[owner][1] for owner, (child, _) in _HINGES.items()}

    n = len(clip.names)
    eps = _eps(clip)
    zero_length = []
    Gr = np.empty((n, 3, 3))
    for b in range(n):
        p = clip.parents[b]
        parent_g = np.eye(3) if p < 0 else Gr[p]
        j = smpl_of.get(b)
        name = None if j is None else body.JOINT_NAMES[j]
        if name is None:
            Gr[b] = parent_g  # zero local rotation (above the pelvis: the world frame)
            continue
        c = _anchor(idx, j)
        if name in rel:
            init = Gr[idx[rpar[j]]] @ rel[name]
        else:
            init = parent_g
        if name == "pelvis":
            up = _spine_line(clip, idx, trans)
            hl = _chain_vector(clip, b, idx[1], trans) - _chain_vector(clip, b, idx[2], trans)
            Gr[b] = _triad(up, hl, _Y, _X, eps, "pelvis")
        elif name in _ZERO_REL:
            Gr[b] = init
        elif name in _HINGES:
            ax = hinge[name][0]
            Gr[b] = _triad(_chain_vector(clip, b, idx[c], trans), ax, _BONE_TARGET[name], _HINGES[name][1],
                           eps, name)
        elif c is not None and _BONE_TARGET.get(name) is not None:
            v = init @ _chain_vector(clip, b, idx[c], trans)
            if np.linalg.norm(v) <= eps:  # a zero-length bone: merged with its parent
                Gr[b] = init
                zero_length.append(name)
                continue
            Gr[b] = min_rot(v, _BONE_TARGET[name]) @ init
        else:
            Gr[b] = init  # leaves and joints whose chain child the rig lacks follow their parent
    Gr = np.einsum("ij,bjk->bik", C.T, Gr)  # back into the file's world
    Pr = _rest_positions(clip, Gr, trans)
    info = {"hinges": {_HINGES[o][0]: {"axis_from": h[3], "range_deg": round(h[2], 1)} for o, h in hinge.items()}}
    if zero_length:
        info["zero_length"] = zero_length
    return Gr, Pr, info


def _spine_line(clip, idx, trans) -> np.ndarray:
    """Pelvis to neck (or head) in the pelvis' frame, the spine at the rig's zero pose."""
    top = idx[12] if idx[12] is not None else idx[15]
    return _chain_vector(clip, idx[0], top, trans)


def _rest_positions(clip, Gr, trans) -> np.ndarray:
    P = np.zeros((len(clip.names), 3))
    for b, p in enumerate(clip.parents):
        P[b] = trans[b] if p < 0 else P[p] + Gr[p] @ trans[b]
    return P


def _is_rotation(R, tol: float = 1e-6) -> bool:
    """(J, 3, 3) all finite, orthonormal and proper."""
    if not np.all(np.isfinite(R)):
        return False
    err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max()
    return bool(err < tol and np.all(np.linalg.det(R) > 0))


def rest_auto(clip, idx):
    """``--rest auto``: the zero pose when it is a T-pose, else `solve_tpose`; where the solve
    cannot run (`RestSolveError`, a floating-point error, a non-finite or improper result), the
    zero pose with the reason in ``info["fallback"]`` (and the description).
    -> (Gr (J, 3, 3), Pr (J, 3), description, info)."""
    fr, _ = rest_frame(clip, "zero")
    ok, why = zero_pose_is_tpose(clip, idx)
    if ok:
        Gr, Pr = bvh_forward_kinematics(clip, fr)
        return Gr[0], Pr[0], "auto: zero pose (a T-pose)", {}
    try:
        with np.errstate(divide="raise", invalid="raise", over="raise"):
            Gr, Pr, info = solve_tpose(clip, idx)
        if not (_is_rotation(Gr) and np.all(np.isfinite(Pr))):
            bad = int(np.flatnonzero(~np.all(np.isfinite(Gr.reshape(len(Gr), -1)), 1))[0]) \
                if not np.all(np.isfinite(Gr)) else 0
            raise RestSolveError(clip.names[bad], "the solved rest rotation is not a rotation")
    except RestSolveError as e:
        reason = f"the T-pose solve failed at {e}"
    except (FloatingPointError, np.linalg.LinAlgError) as e:
        reason = f"the T-pose solve failed: {type(e).__name__}: {e}"
    else:
        return Gr, Pr, f"auto: T-pose solved from the rig (zero pose: {why})", info
    Gr, Pr = bvh_forward_kinematics(clip, fr)
    return (Gr[0], Pr[0], f"auto: zero pose, a fallback ({reason}; zero pose: {why})",
            {"fallback": f"zero pose: {reason}"})
