"""Float64 numpy rotation helpers for file boundaries (vendor exports, calibration, BVH, Rerun).

``imuhoi_jax.geometry`` is the float32 JAX maths of the model; this module is its host-side,
double-precision twin for parsing and writing files, where no gradient is needed and text
round trips must be exact to ~1e-12. Quaternions are (w, x, y, z) like everywhere in the project.
Every function broadcasts over leading axes.
"""

from __future__ import annotations

import numpy as np

_AXES = {"X": 0, "Y": 1, "Z": 2}


def quat_to_matrix(q):
    """(..., 4) (w, x, y, z), normalised here -> (..., 3, 3)."""
    q = np.asarray(q, np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)  # fmt: skip


def matrix_to_quat(R):
    """(..., 3, 3) -> (..., 4) unit quaternion (w, x, y, z) with w >= 0 (Shepperd's method)."""
    R = np.asarray(R, np.float64)
    m = R.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)
    piv = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], -1)
    k = np.argmax(piv, -1)
    q = np.empty((m.shape[0], 4))
    for i in range(4):
        s = k == i
        a = m[s]
        if i == 0:
            r = np.sqrt(1 + np.trace(a, axis1=1, axis2=2))
            q[s] = np.stack([r / 2, (a[:, 2, 1] - a[:, 1, 2]) / (2 * r), (a[:, 0, 2] - a[:, 2, 0]) / (2 * r),
                             (a[:, 1, 0] - a[:, 0, 1]) / (2 * r)], -1)  # fmt: skip
            continue
        j, l = (i % 3), ((i + 1) % 3)  # the other two axes of pivot axis i-1
        c = i - 1
        r = np.sqrt(np.maximum(1 + a[:, c, c] - a[:, j, j] - a[:, l, l], 1e-300))
        out = np.empty((a.shape[0], 4))
        out[:, 0] = (a[:, l, j] - a[:, j, l]) / (2 * r)
        out[:, 1 + c] = r / 2
        out[:, 1 + j] = (a[:, j, c] + a[:, c, j]) / (2 * r)
        out[:, 1 + l] = (a[:, l, c] + a[:, c, l]) / (2 * r)
        q[s] = out
    q = np.where(q[:, :1] < 0, -q, q)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return q.reshape(R.shape[:-2] + (4,))


def axis_rotation(axis: str, angle):
    """Rotation about a coordinate axis "X" | "Y" | "Z" by angle (rad, (...,)) -> (..., 3, 3)."""
    angle = np.asarray(angle, np.float64)
    c, s = np.cos(angle), np.sin(angle)
    i = _AXES[axis.upper()]
    j, k = (i + 1) % 3, (i + 2) % 3
    R = np.zeros(angle.shape + (3, 3))
    R[..., i, i] = 1.0
    R[..., j, j], R[..., j, k], R[..., k, j], R[..., k, k] = c, -s, s, c
    return R


def euler_to_matrix(angles, order: str):
    """Intrinsic Euler angles -> matrix: order "ZYX" with angles (a, b, c) (rad, (..., 3)) gives
    R = R_Z(a) R_Y(b) R_X(c) (the BVH channel order convention). -> (..., 3, 3)."""
    angles = np.asarray(angles, np.float64)
    R = axis_rotation(order[0], angles[..., 0])
    for n in range(1, 3):
        R = R @ axis_rotation(order[n], angles[..., n])
    return R


def matrix_to_euler(R, order: str):
    """Inverse of ``euler_to_matrix`` for an order of three distinct axes (Tait-Bryan) -> (..., 3)
    rad, middle angle in [-pi/2, pi/2]. At gimbal lock (middle angle ±pi/2) the third angle is 0 and
    the first takes the whole rotation, so ``euler_to_matrix(matrix_to_euler(R))`` == R always."""
    R = np.asarray(R, np.float64)
    i, j, k = (_AXES[a] for a in order.upper())
    if len({i, j, k}) != 3:
        raise ValueError(f"matrix_to_euler: order {order!r} must name three different axes")
    sign = 1.0 if (j - i) % 3 == 1 else -1.0  # even permutation (XYZ, YZX, ZXY) or odd
    # R = R_i(a) R_j(b) R_k(c): R[i, k] = sign * sin(b)
    sb = np.clip(sign * R[..., i, k], -1.0, 1.0)
    b = np.arcsin(sb)
    cb = np.sqrt(np.maximum(1.0 - sb * sb, 0.0))
    lock = cb < 1e-9
    a = np.arctan2(-sign * R[..., j, k], R[..., k, k])
    c = np.arctan2(-sign * R[..., i, j], R[..., i, i])
    # gimbal lock: c = 0, a from the remaining 2x2 block of R_i(a) R_j(±90°)
    a_lock = np.arctan2(sign * R[..., k, j], R[..., j, j])
    a = np.where(lock, a_lock, a)
    c = np.where(lock, 0.0, c)
    return np.stack([a, b, c], -1)


def orthonormalize(R):
    """Nearest rotation (SVD, det +1) of (..., 3, 3) matrices."""
    U, _, Vt = np.linalg.svd(np.asarray(R, np.float64))
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def mean_rotation(R):
    """Chordal L2 mean of rotations (N, 3, 3) -> (3, 3): the rotation nearest to their sum."""
    return orthonormalize(np.asarray(R, np.float64).sum(0))


def orthonormality_error(R):
    """max |RᵀR - I| per matrix. (..., 3, 3) -> (...)."""
    R = np.asarray(R, np.float64)
    return np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-1, -2))


def geodesic_deg(Ra, Rb):
    """Angle of Raᵀ Rb in degrees. (..., 3, 3), (..., 3, 3) -> (...)."""
    Rr = np.swapaxes(np.asarray(Ra, np.float64), -1, -2) @ np.asarray(Rb, np.float64)
    v = np.stack([Rr[..., 2, 1] - Rr[..., 1, 2], Rr[..., 0, 2] - Rr[..., 2, 0], Rr[..., 1, 0] - Rr[..., 0, 1]], -1)
    return np.degrees(np.arctan2(np.linalg.norm(v, axis=-1), np.trace(Rr, axis1=-2, axis2=-1) - 1.0))


def slerp(qa, qb, alpha):
    """Spherical interpolation of unit quaternions (..., 4) at alpha (...,) in [0, 1], along the
    shorter arc. -> (..., 4) unit quaternions."""
    qa, qb = np.asarray(qa, np.float64), np.asarray(qb, np.float64)
    alpha = np.asarray(alpha, np.float64)[..., None]
    dot = np.sum(qa * qb, -1, keepdims=True)
    qb = np.where(dot < 0, -qb, qb)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    small = theta < 1e-6
    st = np.where(small, 1.0, np.sin(theta))
    wa = np.where(small, 1.0 - alpha, np.sin((1.0 - alpha) * theta) / st)
    wb = np.where(small, alpha, np.sin(alpha * theta) / st)
    q = wa * qa + wb * qb
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def yaw_of(R):
    """Heading (rad) of R (..., 3, 3) about world +Y, from the swing-twist split R = R_Y(yaw) S with S a
    swing about a horizontal axis (the minimal tilt). Undefined (ValueError) when R turns +Y upside down."""
    q = matrix_to_quat(R)
    w, y = q[..., 0], q[..., 2]
    if np.any(w * w + y * y < 1e-12):
        raise ValueError("yaw_of: the rotation turns +Y upside down; its heading is undefined")
    return 2.0 * np.arctan2(y, w)
