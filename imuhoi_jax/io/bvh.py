"""BVH motion files onto the SMPL-24 tree: the public names of the BVH modules in one place.

The work is done in flat modules, each with its own docstring:

- `bvh_clip`: `BVHClip` (a parsed file) and `BVHError` (``file:line: message``);
- `bvh_file`: `read_bvh` / `parse_bvh` (any ROOT / JOINT / End Site hierarchy), `write_bvh`,
  `smpl_clip` (an SMPL-24 motion as a clip);
- `bvh_translation`: the two position-channel conventions (`detect_translation`);
- `bvh_kinematics`: Euler angles, `local_transforms`, `bvh_forward_kinematics`, `fk_from_local`,
  `axis_to_y`;
- `skeletons`: the rig maps (`SKELETONS`, `detect_skeleton`, `load_joint_map`, `resolve_map`),
  `rest_frame`, the unit from the rest height;
- `retarget`: `retarget` (a clip onto SMPL-24: rest reference, non-rigid links, missing joints,
  units, up axis, floor, resampling); `rest_pose`: the T-pose solve of ``rest="auto"``;
- `bvh_cuts`: `find_jumps`, `jump_parts`, `sub_clip` (jump cuts; docs/real-motion.md).
"""

from __future__ import annotations

from imuhoi_jax.io.bvh_clip import BVHClip, BVHError
from imuhoi_jax.motion.bvh_cuts import JOINT_SPEED_MAX_M_S, MIN_PART_S, ROOT_SPEED_MAX_M_S, find_jumps, jump_parts, sub_clip
from imuhoi_jax.io.bvh_file import parse_bvh, read_bvh, smpl_clip, write_bvh
from imuhoi_jax.io.bvh_kinematics import axis_to_y, bvh_forward_kinematics, euler_to_matrix, fk_from_local, local_transforms, matrix_to_euler
from imuhoi_jax.io.bvh_translation import detect_translation
from imuhoi_jax.motion.retarget import MAX_FK_ERR_M, ZERO_LEN_M, retarget
from imuhoi_jax.io.skeletons import CMU_UNIT_M, OPTIONAL_JOINTS, SKELETONS, detect_skeleton, load_joint_map, present_parents, resolve_map, rest_frame


__all__ = ["BVHError", "BVHClip", "read_bvh", "parse_bvh", "write_bvh", "smpl_clip", "detect_translation",
           "euler_to_matrix", "matrix_to_euler", "local_transforms", "fk_from_local", "bvh_forward_kinematics",
           "axis_to_y", "SKELETONS", "OPTIONAL_JOINTS", "CMU_UNIT_M", "detect_skeleton", "load_joint_map",
           "resolve_map", "present_parents", "rest_frame", "MAX_FK_ERR_M", "ZERO_LEN_M", "retarget",
           "ROOT_SPEED_MAX_M_S", "JOINT_SPEED_MAX_M_S", "MIN_PART_S", "find_jumps", "jump_parts", "sub_clip"]
