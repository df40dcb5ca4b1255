"""World frames of the converters: source up axis -> Y-up (``up_axis_rotation``, auto-detection
from the body), rotation conversions, FK and the floor height.

The per-frame maths is numpy (float64): the converters see a new sequence length every time, and
eager JAX would compile every primitive again for each new shape.
"""

from __future__ import annotations

import math

import numpy as np

from imuhoi_jax.model import body


# Rotation C with C @ up = +Y for each signed source up axis; every C is a proper rotation
# (det +1), so handedness is kept: a counter-clockwise turn about the source up axis stays
# counter-clockwise (right-handed) about +Y.
_UP_TO_Y = {
    "y": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "-y": ((1, 0, 0), (0, -1, 0), (0, 0, -1)),  # 180° about x: (x, y, z) -> (x, -y, -z)
    "z": ((1, 0, 0), (0, 0, 1), (0, -1, 0)),  # -90° about x: (x, y, z) -> (x, z, -y)
    "-z": ((1, 0, 0), (0, 0, -1), (0, 1, 0)),  # +90° about x: (x, y, z) -> (x, -z, y)
    "x": ((0, -1, 0), (1, 0, 0), (0, 0, 1)),  # +90° about z: (x, y, z) -> (-y, x, z)
    "-x": ((0, 1, 0), (-1, 0, 0), (0, 0, 1)),  # -90° about z: (x, y, z) -> (y, -x, z)
}


UP_AXES = tuple(_UP_TO_Y)


def up_axis_rotation(up: str) -> np.ndarray:
    """Signed source up axis ('x', '-x', 'y', '-y', 'z', '-z') -> C (3, 3) float64, C @ up = +Y."""
    if up not in _UP_TO_Y:
        raise ValueError(f"up axis {up!r} is not one of {UP_AXES}")
    return np.array(_UP_TO_Y[up], np.float64)


def detect_up_axis(root_rot, min_cos: float = 0.8) -> str:
    """The signed world axis the body's up direction points along, from SMPL root rotations.

    root_rot: (T, 3, 3) pelvis-to-world rotations of an SMPL-family body (the body's rest "up" is
    its local +Y). The mean of R @ (0, 1, 0) over the frames is snapped to the nearest signed axis;
    ValueError if it is not within acos(min_cos) of one (pass the axis explicitly then).
    """
    R = np.asarray(root_rot, np.float64)
    u = R[:, :, 1].mean(0)
    n = np.linalg.norm(u)
    if not n > 0:
        raise ValueError("cannot detect the up axis: the body's mean up direction is zero")
    u = u / n
    k = int(np.argmax(np.abs(u)))
    if abs(u[k]) < min_cos:
        raise ValueError(
            f"cannot detect the up axis: the body's mean up direction {np.round(u, 3).tolist()} is "
            f"not within {math.degrees(math.acos(min_cos)):.0f}° of a coordinate axis; pass "
            f"--up-axis (one of {UP_AXES})")
    return ("" if u[k] > 0 else "-") + "xyz"[k]


def rotvec_to_matrix(aa) -> np.ndarray:
    """Axis-angle (..., 3) -> rotation matrices (..., 3, 3), float64 (Rodrigues)."""
    aa = np.asarray(aa, np.float64)
    t2 = np.sum(aa * aa, -1)[..., None, None]
    k = np.zeros(aa.shape[:-1] + (3, 3))
    x, y, z = aa[..., 0], aa[..., 1], aa[..., 2]
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -z, y, -x
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = z, -y, x
    small = t2 < 1e-12
    t = np.sqrt(np.where(small, 1.0, t2))
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(t)) / np.where(small, 1.0, t2))
    return np.eye(3) + a * k + b * (k @ k)


def rotation_angle(Ra, Rb) -> np.ndarray:
    """Geodesic angle (rad) of Ra^T Rb, float64. (..., 3, 3), (..., 3, 3) -> (...)."""
    R = np.swapaxes(np.asarray(Ra, np.float64), -1, -2) @ np.asarray(Rb, np.float64)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    return np.arctan2(np.linalg.norm(v, axis=-1), tr - 1.0)


def matrix_to_quat_np(R) -> np.ndarray:
    """(..., 3, 3) -> unit quaternions (..., 4) (w, x, y, z), w >= 0; largest-pivot (Shepperd)."""
    R = np.asarray(R, np.float64)
    m = [[R[..., i, j] for j in range(3)] for i in range(3)]
    piv = np.stack([1 + m[0][0] + m[1][1] + m[2][2], 1 + m[0][0] - m[1][1] - m[2][2],
                    1 - m[0][0] + m[1][1] - m[2][2], 1 - m[0][0] - m[1][1] + m[2][2]], -1)
    cands = np.stack([
        np.stack([piv[..., 0], m[2][1] - m[1][2], m[0][2] - m[2][0], m[1][0] - m[0][1]], -1),
        np.stack([m[2][1] - m[1][2], piv[..., 1], m[1][0] + m[0][1], m[0][2] + m[2][0]], -1),
        np.stack([m[0][2] - m[2][0], m[1][0] + m[0][1], piv[..., 2], m[2][1] + m[1][2]], -1),
        np.stack([m[1][0] - m[0][1], m[2][0] + m[0][2], m[2][1] + m[1][2], piv[..., 3]], -1)], -2)
    k = np.argmax(piv, -1)
    q = np.take_along_axis(cands, k[..., None, None], -2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_to_matrix_np(q) -> np.ndarray:
    """(..., 4) (w, x, y, z), normalised here -> (..., 3, 3)."""
    q = np.asarray(q, np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = (q[..., i] for i in range(4))
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)


def matrix_to_rotvec(R) -> np.ndarray:
    """(..., 3, 3) -> axis-angle (..., 3), angle in [0, pi]."""
    q = matrix_to_quat_np(R)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    ang = 2.0 * np.arctan2(s, q[..., :1])
    scale = np.where(s > 1e-12, ang / np.maximum(s, 1e-300), 2.0 / np.maximum(q[..., :1], 1e-12))
    return q[..., 1:] * scale


def forward_kinematics_np(offsets, pose, root):
    """numpy twin of ``body.forward_kinematics`` (same maths, float64, no per-length compiles).

    offsets (24, 3); pose (T, 24, 3, 3) local; root (T, 3) -> (global_rot (T, 24, 3, 3), joints (T, 24, 3)).
    """
    offsets = np.asarray(offsets, np.float64)
    pose = np.asarray(pose, np.float64)
    g = np.empty_like(pose)
    p = np.empty(pose.shape[:-2] + (3,))
    g[:, 0], p[:, 0] = pose[:, 0], np.asarray(root, np.float64)
    for j in range(1, body.N_JOINTS):
        q = body.SMPL_PARENTS[j]
        g[:, j] = g[:, q] @ pose[:, j]
        p[:, j] = p[:, q] + g[:, q] @ offsets[j]
    return g, p


def orthonormalize(R) -> np.ndarray:
    """Nearest rotation (SVD polar factor) of each (..., 3, 3) matrix, float64."""
    R = np.asarray(R, np.float64)
    u, _, vt = np.linalg.svd(R)
    d = np.sign(np.linalg.det(u @ vt))
    u = u.copy()
    u[..., :, 2] *= d[..., None]
    return u @ vt


def rest_pelvis_height(offsets, clearance: float = 0.02) -> float:
    """Pelvis height above the floor in the rest pose of a skeleton (no mesh): minus the lowest
    rest joint's height (the balls of the feet), plus ``clearance`` for the sole. offsets (24, 3)."""
    _, p = forward_kinematics_np(offsets, np.tile(np.eye(3), (1, 24, 1, 1)), np.zeros((1, 3)))
    return float(-p[0, :, 1].min() + clearance)


def floor_height(min_height, from_mesh: bool, clearance: float = 0.02, percentile: float = 1.0) -> float:
    """Height of the floor under a recording.

    min_height: (T,) per-frame height of the lowest mesh vertex (from_mesh) or of the lowest foot
    joint (ankles and feet). The floor is the ``percentile``-th percentile of it (robust to a few
    frames of a fit sinking through the floor), minus ``clearance`` (the sole below the foot
    joints) when no mesh is used.
    """
    h = float(np.percentile(np.asarray(min_height, np.float64), percentile))
    return h if from_mesh else h - clearance
