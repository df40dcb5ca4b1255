"""`imuhoi_jax.body`, a name DESIGN section 10 fixes: the SMPL-24 tree and skinning of
`imuhoi_jax.model.body` (JOINT_NAMES, SMPL_PARENTS, default_offsets, forward_kinematics,
load_body_model, body_model_forward, ...), re-exported whole."""

from imuhoi_jax.model.body import *  # noqa: F401,F403
