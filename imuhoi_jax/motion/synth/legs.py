"""The legs' two-bone IK: the pelvis height both legs reach and the leg joint rotations onto
planted ankles (used by ``placement`` while planning and by ``solve`` for the final pose)."""

from __future__ import annotations

import math

import numpy as np

from imuhoi_jax.motion.synth_motion import BodyDims, R_to_aa, aa_to_R, chain_rotations, fwd, left, rot_axis, two_bone_ik


def _softmin(*xs, k=0.004):
    x = np.stack(xs, 0)
    m = np.min(x, 0)
    return m - k * np.log(np.sum(np.exp(-(x - m) / k), 0))


def max_reach_d(l1, l2, max_flex):
    """Shortest root-end distance of a 2-bone chain flexed by at most max_flex (rad)."""
    return math.sqrt(l1**2 + l2**2 + 2 * l1 * l2 * math.cos(max_flex))


def pelvis_height(d: BodyDims, rx, rz, R0, y_des, foot_pos):
    """Pelvis height: the desired height, smoothly capped (soft-min) by what both legs reach.
    rx, rz, y_des: (...,); R0 (..., 3, 3); foot_pos (..., 2, 3) ankle targets."""
    L_max = 0.997 * d.leg
    caps = []
    for side, hip in enumerate((1, 2)):
        hr = np.einsum("...ij,j->...i", R0, d.offsets[hip])
        a = foot_pos[..., side, :]
        dh2 = (rx + hr[..., 0] - a[..., 0]) ** 2 + (rz + hr[..., 2] - a[..., 2]) ** 2
        caps.append(a[..., 1] + np.sqrt(np.maximum(L_max**2 - dh2, 1e-4)) - hr[..., 1])
    return _softmin(y_des, *caps)


def solve_legs(d: BodyDims, root, R0, foot_pos, foot_yaw, foot_pitch, swing=None, ankle_max=0.6) -> dict:
    """Two-bone IK of both legs onto the ankle targets; the ankle takes the foot orientation
    yaw/pitch. root (..., 3), R0 (..., 3, 3), foot_pos (..., 2, 3), foot_yaw/pitch (..., 2).
    swing (..., 2) bool: on those frames the foot's rotation relative to the shank is clamped to
    ``ankle_max`` (rad) and the ankle is raised if that would put the ball or heel below their
    standing height; stance feet keep their exact placement.
    -> {joint: local rotation (..., 3, 3)} for hips, knees, ankles."""
    o = d.offsets
    mv = lambda R, v: np.einsum("...ij,...j->...i", R, v)
    knee_min = max_reach_d(d.thigh, d.shank, math.radians(150))
    out = {}
    for side, (hip, knee, ankle, ball) in enumerate(((1, 4, 7, 10), (2, 5, 8, 11))):
        sgn = 1.0 if side == 0 else -1.0
        hp = root + mv(R0, o[hip])
        a = foot_pos[..., side, :].copy()
        fy = foot_yaw[..., side]
        pole = fwd(fy) + 0.12 * sgn * left(fy)
        Rf = rot_axis(1, fy) @ rot_axis(0, foot_pitch[..., side])
        for it in range(2 if swing is not None else 1):
            mid, end, nrm = two_bone_ik(hp, a, d.thigh, d.shank, pole, min_d=knee_min, max_d=0.999 * d.leg)
            R1, R2 = chain_rotations(o[knee], o[ankle], np.array([0.0, 0.0, 1.0]), mid, hp, end, nrm)
            if it == 0 and swing is not None:
                rel = R_to_aa(np.swapaxes(R2, -1, -2) @ Rf)
                ang = np.linalg.norm(rel, axis=-1, keepdims=True)
                k = np.where(swing[..., side][..., None], np.minimum(1.0, ankle_max / np.maximum(ang, 1e-9)), 1.0)
                Rf = R2 @ aa_to_R(rel * k)
                h_off = np.array([0.0, d.ball_rest - d.ankle_rest, -0.04 * d.height])
                low = np.minimum(mv(Rf, o[ball])[..., 1], mv(Rf, h_off)[..., 1])
                a[..., 1] = np.maximum(a[..., 1], d.ball_rest - low)
        out[hip] = np.swapaxes(R0, -1, -2) @ R1
        out[knee] = np.swapaxes(R1, -1, -2) @ R2
        out[ankle] = np.swapaxes(R2, -1, -2) @ Rf
    return out
