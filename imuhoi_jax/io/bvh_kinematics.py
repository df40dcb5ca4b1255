"""BVH kinematics: Euler angles as the channels order them, local transforms, forward kinematics.

Rotation channels are intrinsic Euler angles in degrees, in the order they are listed
(``Zrotation Yrotation Xrotation`` -> R = Rz Ry Rx); position channels follow the clip's convention
(`bvh_translation`). Everything stays in the file's world axes and units; `axis_to_y` is the turn
that brings a file's up axis to +Y (`retarget`, `rest_pose`).
"""

from __future__ import annotations

import numpy as np

from imuhoi_jax.io.bvh_clip import BVHClip
from imuhoi_jax.io.bvh_translation import local_translations

__all__ = ["euler_to_matrix", "matrix_to_euler", "local_transforms", "fk_from_local", "bvh_forward_kinematics",
           "axis_to_y"]


def _axis_rot(axis: str, deg) -> np.ndarray:
    a = np.deg2rad(np.asarray(deg, np.float64))
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    i = "XYZ".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    R[..., i, i] = 1.0
    R[..., j, j] = c
    R[..., k, k] = c
    R[..., j, k] = -s
    R[..., k, j] = s
    return R


def euler_to_matrix(order: str, angles_deg) -> np.ndarray:
    """Intrinsic Euler rotation R = R_{order[0]} R_{order[1]} ..., ``angles_deg`` (..., len(order))."""
    angles_deg = np.asarray(angles_deg, np.float64)
    R = np.broadcast_to(np.eye(3), angles_deg.shape[:-1] + (3, 3)).copy()
    for n, ax in enumerate(order):
        R = R @ _axis_rot(ax, angles_deg[..., n])
    return R


def matrix_to_euler(order: str, R) -> np.ndarray:
    """Inverse of `euler_to_matrix` for a 3-axis ``order`` (all distinct). (..., 3, 3) -> degrees."""
    i, j, k = ("XYZ".index(a) for a in order)
    R = np.asarray(R, np.float64)
    sign = 1.0 if (j - i) % 3 == 1 else -1.0  # even (cyclic) or odd permutation
    b = np.arcsin(np.clip(sign * R[..., i, k], -1.0, 1.0))
    a = np.arctan2(-sign * R[..., j, k], R[..., k, k])
    c = np.arctan2(-sign * R[..., i, j], R[..., i, i])
    return np.rad2deg(np.stack([a, b, c], -1))


def local_transforms(clip: BVHClip, frames=None):
    """Per-joint local rotations and translations. -> (rot (F, J, 3, 3), trans (F, J, 3)) in file
    units: rot from the rotation channels (their order is the Euler order), trans under the
    clip's position-channel convention (`bvh_translation.local_translations`)."""
    fr = clip.frames if frames is None else np.asarray(frames, np.float64)
    F, J = fr.shape[0], len(clip.names)
    rot = np.broadcast_to(np.eye(3), (F, J, 3, 3)).copy()
    for j, (k0, chs) in enumerate(zip(clip.channel_start, clip.channels)):
        order = "".join(c[0] for c in chs if c.endswith("rotation"))
        if order:
            cols = [k0 + n for n, c in enumerate(chs) if c.endswith("rotation")]
            rot[:, j] = euler_to_matrix(order, fr[:, cols])
    return rot, local_translations(clip, fr)


def bvh_forward_kinematics(clip: BVHClip, frames=None):
    """World rotations and positions of every joint (End Sites included), file units and axes.
    -> (global_rot (F, J, 3, 3), positions (F, J, 3))."""
    return fk_from_local(clip, *local_transforms(clip, frames))


def fk_from_local(clip: BVHClip, rot, trans):
    """Forward kinematics of ``clip``'s tree from local transforms (`local_transforms`, possibly
    resampled). rot: (F, J, 3, 3), trans: (F, J, 3) in the parent's frame.
    -> (global_rot (F, J, 3, 3), positions (F, J, 3)), the file's world and units."""
    G = np.empty_like(rot)
    P = np.empty_like(trans)
    for j, p in enumerate(clip.parents):
        if p < 0:
            G[:, j], P[:, j] = rot[:, j], trans[:, j]
        else:
            G[:, j] = G[:, p] @ rot[:, j]
            P[:, j] = P[:, p] + np.einsum("fij,fj->fi", G[:, p], trans[:, j])
    return G, P


def axis_to_y(u) -> np.ndarray:
    """Proper rotation C (3, 3) with C @ (the signed coordinate axis nearest u) = +Y: a file's
    world turned Y-up. u: (3,), any length > 0."""
    k = int(np.argmax(np.abs(u)))
    s = np.sign(u[k])
    e = np.zeros(3)
    e[k] = s
    if k == 1:
        return np.eye(3) if s > 0 else np.diag([1.0, -1.0, -1.0])
    # rotate e onto +Y about the axis e x Y (90 degrees)
    axis = np.cross(e, [0.0, 1.0, 0.0])
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + K + K @ K  # sin 90 = 1, 1 - cos 90 = 1
