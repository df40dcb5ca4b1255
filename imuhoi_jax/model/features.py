"""Network-input normalisation of the IMU signals (DESIGN section 3, official).

Body: acc_n = R_0^T [a_0, a_i - a_0], ori_n = [R_0, R_0^T R_i] with R_0 / a_0 the pelvis IMU;
9 features per IMU (acc 3 + 6D 6), 54 in total, IMU order of DESIGN section 1.
Object: stays in the world frame, acc (3) + 6D (6) = 9.
``acc_scale`` divides accelerations (the official code divides by 30 m/s^2 so that acc and
rotation features have similar ranges); 1.0 leaves them in m/s^2.
"""

from __future__ import annotations

import jax.numpy as jnp

from imuhoi_jax.geometry import matrix_to_r6d


def body_imu_features(imu_acc, imu_ori, acc_scale: float = 1.0):
    """imu_acc: (..., 6, 3) world, imu_ori: (..., 6, 3, 3) sensor-to-world -> (..., 54)."""
    R0 = imu_ori[..., :1, :, :]
    a0 = imu_acc[..., :1, :]
    rel_acc = jnp.concatenate([a0, imu_acc[..., 1:, :] - a0], -2)  # (..., 6, 3)
    acc_n = jnp.einsum("...ji,...nj->...ni", R0[..., 0, :, :], rel_acc) / acc_scale  # R_0^T a
    ori_n = jnp.concatenate([R0, jnp.swapaxes(R0, -1, -2) @ imu_ori[..., 1:, :, :]], -3)
    feats = jnp.concatenate([acc_n, matrix_to_r6d(ori_n)], -1)  # (..., 6, 9)
    return feats.reshape(*feats.shape[:-2], 54)


def body_imu_features_world(imu_acc, imu_ori, acc_scale: float = 1.0):
    """The same 54 features without the pelvis normalisation (world frame). -> (..., 54)."""
    feats = jnp.concatenate([imu_acc / acc_scale, matrix_to_r6d(imu_ori)], -1)
    return feats.reshape(*feats.shape[:-2], 54)


def object_imu_features(obj_acc, obj_ori, acc_scale: float = 1.0):
    """obj_acc: (..., 3), obj_ori: (..., 3, 3) -> (..., 9), world frame."""
    return jnp.concatenate([obj_acc / acc_scale, matrix_to_r6d(obj_ori)], -1)
