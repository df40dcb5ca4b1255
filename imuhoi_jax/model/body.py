"""The SMPL 24-joint kinematic tree: names, parents, a built-in default body, FK and IK.

Conventions (DESIGN section 1): Y up, the body faces +Z in the rest pose, its left side is +X
(as in SMPL). "Pose" = local joint rotations (..., 24, 3, 3); "root" = pelvis position (..., 3).
``offsets`` (24, 3): row j > 0 is joint j's rest position relative to its parent, row 0 is the
pelvis rest position (FK ignores it: the root is given).

Body models (SMPL / SMPL-H / SMPL-X files supplied by the user) live in ``imuhoi_jax.model.body_model``
and are re-exported here as ``BodyModel``, ``load_body_model`` and ``body_model_forward``, with the
SMPL mesh vertices the body IMUs sit on, ``IMU_VERTICES`` (the body model owns its mesh's ids;
``body_model`` imports nothing from this module).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from imuhoi_jax.model.body_model import IMU_VERTICES, BodyModel, body_model_forward, load_body_model  # noqa: F401  (re-exported)

JOINT_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hand", "right_hand",
)  # fmt: skip
SMPL_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)
N_JOINTS = 24

# DESIGN section 1
IMU_JOINTS_ORI = (0, 4, 5, 15, 18, 19)  # bone each body IMU is strapped to
IMU_JOINTS_POS = (0, 7, 8, 15, 20, 21)  # position source when no mesh is available
# IMU_VERTICES (body_model): the SMPL vertex ids of the 6 body IMUs when a body model is given
IMU_NAMES = ("pelvis", "left_lower_leg", "right_lower_leg", "head", "left_forearm", "right_forearm")
HAND_JOINTS = (20, 21)  # left_wrist, right_wrist: the hands for HOI
ANKLE_JOINTS = (7, 8)
FOOT_JOINTS = (10, 11)  # ball of the foot
BODY_JOINTS = tuple(range(22))  # joints scored by Pos Err / Ang Err

# Segment lengths as fractions of body height H, from Winter, "Biomechanics and Motor Control of
# Human Movement" (4th ed., 2009), Fig. 4.1 (Drillis & Contini proportions): thigh 0.245 H,
# shank 0.246 H, ankle height 0.039 H, foot length 0.152 H, upper arm 0.186 H, forearm 0.146 H,
# hand 0.108 H, shoulder height 0.818 H, chin 0.870 H. Joint spacings not in the figure (hip
# centres, spine subdivision, collar) are chosen to match the SMPL mean shape's joint layout.
_THIGH, _SHANK, _ANKLE_H, _FOOT_L = 0.245, 0.246, 0.039, 0.152
_UPPER_ARM, _FOREARM, _HAND = 0.186, 0.146, 0.108


def default_offsets(height: float = 1.75) -> np.ndarray:
    """Rest-pose offsets of the built-in default body, scaled with ``height`` (m). -> (24, 3) float32.

    The feet's lowest joint (``left_foot``/``right_foot``, the ball of the foot) sits 1.2 % of the
    height above the floor when the root is at ``offsets[0]``.
    """
    h = float(height)
    hip_drop = 0.05
    pelvis_y = _ANKLE_H + _SHANK + _THIGH + hip_drop  # ankle on its rest height
    o = np.zeros((24, 3), np.float64)
    o[0] = (0.0, pelvis_y, 0.0)
    for side, sx in (("left", 1.0), ("right", -1.0)):
        j = lambda n: JOINT_NAMES.index(f"{side}_{n}")
        o[j("hip")] = (sx * 0.035, -hip_drop, -0.005)
        o[j("knee")] = (sx * 0.003, -_THIGH, 0.002)
        o[j("ankle")] = (-sx * 0.003, -_SHANK, -0.010)
        o[j("foot")] = (sx * 0.008, -(_ANKLE_H - 0.012), 0.50 * _FOOT_L)
        o[j("collar")] = (sx * 0.040, 0.065, -0.004)
        o[j("shoulder")] = (sx * 0.068, -0.008, -0.004)
        o[j("elbow")] = (sx * _UPPER_ARM, 0.0, -0.006)
        o[j("wrist")] = (sx * _FOREARM, 0.0, 0.0)
        o[j("hand")] = (sx * 0.5 * _HAND, 0.0, 0.0)
    o[JOINT_NAMES.index("spine1")] = (0.0, 0.060, -0.006)
    o[JOINT_NAMES.index("spine2")] = (0.0, 0.075, 0.004)
    o[JOINT_NAMES.index("spine3")] = (0.0, 0.030, 0.002)
    o[JOINT_NAMES.index("neck")] = (0.0, 0.125, -0.010)
    o[JOINT_NAMES.index("head")] = (0.0, 0.055, 0.015)
    return (o * h).astype(np.float32)


def forward_kinematics(offsets, pose, root):
    """Local rotations + root -> global rotations and world joint positions.

    offsets: (..., 24, 3) (row 0 ignored); pose: (..., 24, 3, 3) local; root: (..., 3).
    -> (global_rot (..., 24, 3, 3), joints (..., 24, 3)). Leading axes broadcast.
    """
    offsets = jnp.asarray(offsets, jnp.float32)
    pose = jnp.asarray(pose, jnp.float32)
    root = jnp.asarray(root, jnp.float32)
    g = [pose[..., 0, :, :]]
    p = [jnp.broadcast_to(root, jnp.broadcast_shapes(root.shape, pose.shape[:-3] + (3,)))]
    for j in range(1, N_JOINTS):
        par = SMPL_PARENTS[j]
        g.append(g[par] @ pose[..., j, :, :])
        p.append(p[par] + jnp.einsum("...ij,...j->...i", g[par], offsets[..., j, :]))
    return jnp.stack(g, -3), jnp.stack(p, -2)


def inverse_kinematics(global_rot):
    """Global joint rotations -> local: R_local[j] = R_global[parent]^T R_global[j].

    global_rot: (..., 24, 3, 3) -> (..., 24, 3, 3).
    """
    global_rot = jnp.asarray(global_rot, jnp.float32)
    parents = np.array(SMPL_PARENTS[1:])
    par = global_rot[..., parents, :, :]
    local = jnp.swapaxes(par, -1, -2) @ global_rot[..., 1:, :, :]
    return jnp.concatenate([global_rot[..., :1, :, :], local], -3)


def bone_lengths(offsets):
    """|offset| of joints 1..23. offsets: (..., 24, 3) -> (..., 23)."""
    return jnp.linalg.norm(jnp.asarray(offsets)[..., 1:, :], axis=-1)

