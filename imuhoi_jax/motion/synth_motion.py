"""Numpy kinematics for the procedural generator: rotations, analytic two-bone IK, body sampling and
the per-frame solver that turns planned control channels into SMPL-24 local rotations.

Everything here is numpy (float64 inside) and vectorised over frames: the generator runs thousands
of frames per second without any JAX dispatch. Conventions are those of ``imuhoi_jax.model.body``: Y up,
the body faces +Z at rest (heading yaw 0), its left is +X; ``fwd(yaw) = (sin yaw, 0, cos yaw)``,
``left(yaw) = (cos yaw, 0, -sin yaw)``.
"""

from __future__ import annotations

import numpy as np

from imuhoi_jax.model import body

P = body.SMPL_PARENTS
J = {n: i for i, n in enumerate(body.JOINT_NAMES)}


# ----------------------------------------------------------------------------------- rotations
def rot_axis(axis: int, ang) -> np.ndarray:
    """Rotation by ``ang`` (rad, any shape) about a coordinate axis (0 x, 1 y, 2 z). -> (..., 3, 3)."""
    ang = np.asarray(ang, np.float64)
    c, s = np.cos(ang), np.sin(ang)
    o, i = np.zeros_like(ang), np.ones_like(ang)
    if axis == 0:
        m = [[i, o, o], [o, c, -s], [o, s, c]]
    elif axis == 1:
        m = [[c, o, s], [o, i, o], [-s, o, c]]
    else:
        m = [[c, -s, o], [s, c, o], [o, o, i]]
    return np.stack([np.stack(r, -1) for r in m], -2)


def aa_to_R(v) -> np.ndarray:
    """Axis-angle (..., 3) -> (..., 3, 3) (Rodrigues)."""
    v = np.asarray(v, np.float64)
    t = np.linalg.norm(v, axis=-1)[..., None, None]
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    k = k - np.swapaxes(k, -1, -2)
    small = t < 1e-8
    ts = np.where(small, 1.0, t)
    a = np.where(small, 1.0 - t**2 / 6, np.sin(ts) / ts)
    b = np.where(small, 0.5 - t**2 / 24, (1 - np.cos(ts)) / ts**2)
    return np.eye(3) + a * k + b * (k @ k)


def R_to_aa(R) -> np.ndarray:
    """(..., 3, 3) -> axis-angle (..., 3); accurate near 0 and near pi."""
    R = np.asarray(R, np.float64)
    tr = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0)
    ang = np.arccos(tr)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = np.sin(ang)
    out = w * np.where(s > 1e-6, ang / np.maximum(2 * s, 1e-12), 0.5)[..., None]
    near_pi = ang > np.pi - 1e-3
    if np.any(near_pi):  # axis from the diagonal of (R + I) / 2
        Rn = R[near_pi]
        B = (Rn + np.eye(3)) / 2
        k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), -1)
        ax = B[np.arange(len(k)), :, k] / np.sqrt(np.maximum(B[np.arange(len(k)), k, k], 1e-12))[:, None]
        sign = np.sign(np.sum(ax * w[near_pi], -1) + 1e-12)
        out[near_pi] = ax * sign[:, None] * ang[near_pi][:, None]
    return out


def angle_of(R) -> np.ndarray:
    """Rotation angle (rad) of (..., 3, 3) -> (...)."""
    return np.arccos(np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0))


def slerp_R(A, B, s) -> np.ndarray:
    """Geodesic interpolation A -> B by s (...,) in [0, 1]. A, B: (..., 3, 3)."""
    rel = R_to_aa(np.swapaxes(A, -1, -2) @ B)
    return A @ aa_to_R(np.asarray(s)[..., None] * rel)


def min_rot(u, v) -> np.ndarray:
    """Smallest rotation taking unit vectors u to v (..., 3) -> (..., 3, 3)."""
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    ax = np.cross(u, v)
    s = np.linalg.norm(ax, axis=-1)
    c = np.sum(u * v, -1)
    ang = np.arctan2(s, c)
    ax = ax / np.maximum(s, 1e-12)[..., None]
    anti = (s < 1e-9) & (c < 0)
    if np.any(anti):  # any axis perpendicular to u
        alt = np.cross(u[anti], np.array([1.0, 0.0, 0.0]))
        bad = np.linalg.norm(alt, axis=-1) < 1e-6
        alt[bad] = np.cross(u[anti][bad], np.array([0.0, 1.0, 0.0]))
        ax[anti] = alt / np.linalg.norm(alt, axis=-1, keepdims=True)
    return aa_to_R(ax * ang[..., None])


def ortho_frame(z, y_hint) -> np.ndarray:
    """Rotation whose columns are (x, y, z) with z along ``z`` and y as close to ``y_hint`` as possible."""
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    y = y_hint - np.sum(y_hint * z, -1, keepdims=True) * z
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([np.cross(y, z), y, z], -1)


def fwd(yaw) -> np.ndarray:
    yaw = np.asarray(yaw, np.float64)
    return np.stack([np.sin(yaw), np.zeros_like(yaw), np.cos(yaw)], -1)


def left(yaw) -> np.ndarray:
    yaw = np.asarray(yaw, np.float64)
    return np.stack([np.cos(yaw), np.zeros_like(yaw), -np.sin(yaw)], -1)


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def minjerk(u) -> np.ndarray:
    """Minimum-jerk ease 0 -> 1 over u in [0, 1] (clipped): zero velocity and acceleration at both ends."""
    u = np.clip(np.asarray(u, np.float64), 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def bump(u) -> np.ndarray:
    """Smooth 0 -> 1 -> 0 over u in [0, 1] (zero slope at the ends)."""
    u = np.clip(np.asarray(u, np.float64), 0.0, 1.0)
    return np.sin(np.pi * u) ** 2


def smooth_noise(rng, n: int, fps: float, amp: float, f_lo: float = 0.15, f_hi: float = 0.6, k: int = 3):
    """A smooth random signal (sum of k sinusoids), RMS ~ amp. -> (n,)."""
    t = np.arange(n) / fps
    f = rng.uniform(f_lo, f_hi, k)
    ph = rng.uniform(0, 2 * np.pi, k)
    a = rng.uniform(0.5, 1.0, k)
    a = a / np.sqrt(np.sum(a**2) / 2)
    return amp * np.sum(a[:, None] * np.sin(2 * np.pi * f[:, None] * t[None] + ph[:, None]), 0)


# ---------------------------------------------------------------------------------------- body
def sample_body(rng, height_range=(1.5, 1.95), proportion_sd=0.03) -> tuple[float, np.ndarray]:
    """A body: height ~ U(height_range) and per-segment proportion factors ~ N(1, sd) (clipped to
    +-2.5 sd), symmetric left/right. -> (height, offsets (24, 3) float64). Row 0 is re-derived so the
    ball of the foot sits 1.2 % of the height above the floor at rest, as in ``body.default_offsets``."""
    h = float(rng.uniform(*height_range))
    o = body.default_offsets(h).astype(np.float64)
    f = lambda: float(np.clip(rng.normal(1.0, proportion_sd), 1 - 2.5 * proportion_sd, 1 + 2.5 * proportion_sd))
    groups = {
        ("hip",): f(), ("knee",): f(), ("ankle",): f(), ("foot",): f(),
        ("collar", "shoulder"): f(), ("elbow",): f(), ("wrist",): f(), ("hand",): f(),
    }  # fmt: skip
    for names, k in groups.items():
        for n in names:
            for side in ("left", "right"):
                o[J[f"{side}_{n}"]] *= k
    spine = f()
    for n in ("spine1", "spine2", "spine3", "neck"):
        o[J[n]] *= spine
    o[J["head"]] *= f()
    leg = o[J["left_hip"]] + o[J["left_knee"]] + o[J["left_ankle"]] + o[J["left_foot"]]
    o[0] = (0.0, 0.012 * h - leg[1], 0.0)
    return h, o


class BodyDims:
    """Derived lengths of a body (offsets (24, 3)) that the planner needs."""

    def __init__(self, offsets: np.ndarray, height: float):
        o = self.offsets = np.asarray(offsets, np.float64)
        self.height = height
        self.thigh = np.linalg.norm(o[J["left_knee"]])
        self.shank = np.linalg.norm(o[J["left_ankle"]])
        self.upper_arm = np.linalg.norm(o[J["left_elbow"]])
        self.forearm = np.linalg.norm(o[J["left_wrist"]])
        self.arm = self.upper_arm + self.forearm
        self.leg = self.thigh + self.shank
        # rest heights (root at rest): ankle joint and the ball of the foot above the floor
        self.pelvis_rest = o[0, 1]
        self.ankle_rest = o[0, 1] + (o[J["left_hip"]] + o[J["left_knee"]] + o[J["left_ankle"]])[1]
        self.ball_rest = self.ankle_rest + o[J["left_foot"], 1]
        self.hip_width = 2 * abs(o[J["left_hip"], 0])
        # ankle xz relative to the root at rest (left foot), used to place stance feet
        a = o[J["left_hip"]] + o[J["left_knee"]] + o[J["left_ankle"]]
        self.ankle_lat, self.ankle_fwd = abs(a[0]), a[2]
        self.stand_height = self.pelvis_rest - 0.0025 * height  # knees slightly soft (~10 deg)
        self.max_drop = 0.52 * self.leg  # deepest crouch


# --------------------------------------------------------------------------------------- IK
def two_bone_ik(root, target, l1, l2, pole, min_d=None, max_d=None):
    """Analytic two-bone IK. root, target, pole: (..., 3); l1, l2: bone lengths.

    The middle joint is displaced from the root->target line towards ``pole``. The reach is
    clamped to [min_d, max_d]. -> (mid (..., 3), end (..., 3), plane normal n (..., 3)).
    """
    v = target - root
    D = np.linalg.norm(v, axis=-1, keepdims=True)
    d = v / np.maximum(D, 1e-9)
    lo = abs(l1 - l2) + 1e-3 if min_d is None else min_d
    hi = 0.995 * (l1 + l2) if max_d is None else max_d
    Dc = np.clip(D, lo, hi)
    cos_a = np.clip((l1**2 + Dc**2 - l2**2) / (2 * l1 * Dc), -1.0, 1.0)
    sin_a = np.sqrt(1 - cos_a**2)
    perp = pole - np.sum(pole * d, -1, keepdims=True) * d
    pn = np.linalg.norm(perp, axis=-1, keepdims=True)
    if np.any(pn < 1e-4):  # pole along the line: fall back to any perpendicular
        alt = np.cross(d, np.array([0.0, 0.0, 1.0]))
        alt2 = np.cross(d, np.array([1.0, 0.0, 0.0]))
        alt = np.where(np.linalg.norm(alt, axis=-1, keepdims=True) > 1e-3, alt, alt2)
        perp = np.where(pn < 1e-4, alt, perp)
        pn = np.linalg.norm(perp, axis=-1, keepdims=True)
    perp = perp / pn
    mid = root + l1 * (cos_a * d + sin_a * perp)
    end = root + Dc * d
    n = np.cross(d, perp)
    return mid, end, n / np.linalg.norm(n, axis=-1, keepdims=True)


def chain_rotations(o1, o2, b0, mid, root, end, n):
    """Global rotations of the two bones of a solved 2-bone chain.

    o1: rest offset of the middle joint from the root joint (3,); o2: of the end from the middle;
    b0: rest bend direction (where the middle joint goes when the chain flexes). The upper bone's
    rotation maps the rest bend plane onto the solved plane (normal n); the lower bone adds the
    smallest swing that points it at ``end``, so the middle joint is a near-pure hinge.
    -> (R1, R2) each (..., 3, 3).
    """
    u1 = o1 / np.linalg.norm(o1)
    n0 = np.cross(u1, b0)
    n0 = n0 / np.linalg.norm(n0)
    F0 = np.stack([u1, np.cross(n0, u1), n0], -1)
    d1 = (mid - root) / np.linalg.norm(mid - root, axis=-1, keepdims=True)
    F1 = np.stack([d1, np.cross(n, d1), n], -1)
    R1 = F1 @ F0.T
    cur = np.einsum("...ij,j->...i", R1, o2)
    R2 = min_rot(cur, end - mid) @ R1
    return R1, R2


def fk(offsets, pose, root):
    """Numpy forward kinematics (same maths as ``body.forward_kinematics``).

    offsets (24, 3), pose (T, 24, 3, 3) local, root (T, 3) -> (global_rot (T, 24, 3, 3), joints (T, 24, 3)).
    """
    g = np.empty_like(pose)
    p = np.empty(pose.shape[:-3] + (24, 3), pose.dtype)
    g[..., 0, :, :] = pose[..., 0, :, :]
    p[..., 0, :] = root
    for j in range(1, 24):
        q = P[j]
        g[..., j, :, :] = g[..., q, :, :] @ pose[..., j, :, :]
        p[..., j, :] = p[..., q, :] + np.einsum("...ij,j->...i", g[..., q, :, :], offsets[j])
    return g, p


# --------------------------------------------------------------------------- trunk posture
def trunk_rotations(yaw, pitch, twist, lean, crouch):
    """Pelvis global rotation and spine1..3 / neck / head local rotations from posture controls.

    yaw: heading; pitch: total forward trunk bend (rad, pelvis 40 %, each spine joint 20 %; the
    crouch adds pelvis tilt); twist: trunk yaw relative to the pelvis (spread over the spine);
    lean: sideways bend. All (...,). -> (R_pelvis (..., 3, 3), locals (..., 5, 3, 3)).
    """
    # in a crouch the pelvis tilts less and the spine flexes more (as in a deep squat)
    share = 0.6 * (1.0 - 0.6 * np.asarray(crouch))
    pelvis_pitch = share * pitch + 0.1 * crouch
    R0 = rot_axis(1, yaw) @ rot_axis(0, pelvis_pitch) @ rot_axis(2, 0.3 * lean)
    sp = rot_axis(1, twist / 3) @ rot_axis(0, (1.0 - share) * pitch / 3) @ rot_axis(2, 0.23 * lean)
    # the neck/head keep the gaze roughly level: they undo part of the trunk bend
    neck = rot_axis(0, -0.3 * (pitch + 0.1 * crouch))
    head = rot_axis(0, -0.12 * (pitch + 0.1 * crouch))
    return R0, np.stack([sp, sp, sp, neck, head], -3)


def crouch_back(crouch, dims: BodyDims):
    """How far the pelvis moves back (m) in a crouch of depth ``crouch`` in [0, 1]."""
    return 0.38 * crouch * dims.max_drop


def upper_chain(offsets, root, R0, spine_locals):
    """Shoulder positions and the globals of spine3 / collars. -> (shoulders (..., 2, 3), G9, G13, G14, p9)."""
    o = offsets
    G3 = R0 @ spine_locals[..., 0, :, :]
    G6 = G3 @ spine_locals[..., 1, :, :]
    G9 = G6 @ spine_locals[..., 2, :, :]
    mv = lambda R, v: np.einsum("...ij,j->...i", R, v)
    p3 = root + mv(R0, o[J["spine1"]])
    p6 = p3 + mv(G3, o[J["spine2"]])
    p9 = p6 + mv(G6, o[J["spine3"]])
    sh = []
    for c, s in ((13, 16), (14, 17)):
        pc = p9 + mv(G9, o[c])
        sh.append(pc + mv(G9, o[s]))  # collar local = identity here
    return np.stack(sh, -2), G9, p9
