"""What the dataset converters share (DESIGN sections 1, 2, 3, 9): one import for all of it.

A dataset module reads its files into `Motion` records: one recording in the dataset's own world
frame and frame rate, with the human either as a skeleton (offsets + local rotations + root, OMOMO)
or as SMPL-family parameters (`SmplParams`, BEHAVE / IMHD²), the object as reference point +
rotation, its mesh as `ObjectPart`s, and optionally a real object IMU. `convert_motion` then

1. resamples to the output rate (`Resampler`: decimation for integer ratios, else linear /
   normalised-quaternion interpolation);
2. rotates the world into Y-up (`up_axis_rotation`): p' = C p for points and vectors, R' = C R for
   sensor/bone/object-to-world rotations (bone and object frames are unchanged);
3. builds the 24-joint skeleton: pose (T, 24, 3, 3) local, root, offsets (24, 3) such that
   ``body.forward_kinematics(offsets, pose, root)`` gives ``joints`` exactly;
4. moves the floor to y = 0 (`floor_height`);
5. synthesises the body IMUs (DESIGN 3: mesh vertices ``body.IMU_VERTICES`` when a SMPL/SMPL-H model
   is given, joints ``body.IMU_JOINTS_POS`` otherwise) and the object IMU (at ``obj_pos`` with
   the object's rotation), or keeps a real object IMU;
6. labels hand-object contact, object motion and foot contact (`contact_labels`,
   `foot_contact_labels`: the official heuristic, thresholds in `LabelConfig`).

`write_dataset` splits (by sequence, before cropping), cuts 5-10 s windows (`crop_windows`) and
writes the schema-1 files plus ``manifest.json``.

The code lives in one module per concern; every name stays importable from here:
``axes`` (frames, rotations, FK, floor), ``resample``, ``records`` (`Motion`, `SmplParams`,
`ObjectPart`, `Item`, `ConvertOptions`), ``body_imus`` (body models -> joints and IMU vertices),
``contact`` (contact / motion / foot-contact heuristics, `LabelConfig`), ``pipeline``
(`convert_motion`), ``crops`` (windows, contiguous runs), ``splits`` (splits and the dataset
writer) and ``files`` (small readers).
"""

from __future__ import annotations

from imuhoi_jax.model import body
from imuhoi_jax.io import data
from imuhoi_jax.motion import imu  # noqa: F401  (module attributes before the split)
from imuhoi_jax.io.convert.axes import detect_up_axis, floor_height, forward_kinematics_np, matrix_to_quat_np, matrix_to_rotvec, orthonormalize, quat_to_matrix_np, rest_pelvis_height, rotation_angle, rotvec_to_matrix, UP_AXES, up_axis_rotation, _UP_TO_Y  # fmt: skip
from imuhoi_jax.io.convert.body_imus import _chunk_forward, fit_betas, _FORWARD_CACHE, model_help, model_motion, _MODEL_NAMES, ModelCache, resolve_body_model_file  # fmt: skip
from imuhoi_jax.io.convert.contact import contact_labels, drop_short_segments, foot_contact_labels, LabelConfig, object_moving, _per_frame_velocity, surface_distance, velocity_similarity  # fmt: skip
from imuhoi_jax.io.convert.crops import contiguous_runs, crop_windows  # noqa: F401
from imuhoi_jax.io.convert.files import _as_str, load_mesh_vertices, read_json, require  # noqa: F401
from imuhoi_jax.io.convert.pipeline import convert_motion, _remove_gravity  # noqa: F401
from imuhoi_jax.io.convert.records import ConvertOptions, Item, Motion, ObjectPart, SmplParams  # noqa: F401
from imuhoi_jax.io.convert.resample import Resampler  # noqa: F401
from imuhoi_jax.io.convert.splits import assign_splits, _jsonable, _NAME_OK, pick_share, safe_name, stable_rng, write_dataset  # fmt: skip

__all__ = [
    "ConvertOptions", "Item", "LabelConfig", "ModelCache", "Motion", "ObjectPart", "Resampler",
    "SmplParams", "UP_AXES", "assign_splits", "contact_labels", "contiguous_runs", "convert_motion",
    "crop_windows", "detect_up_axis", "drop_short_segments", "fit_betas", "floor_height",
    "foot_contact_labels", "forward_kinematics_np", "load_mesh_vertices", "matrix_to_quat_np",
    "matrix_to_rotvec", "model_help", "model_motion", "object_moving", "orthonormalize", "pick_share",
    "quat_to_matrix_np", "read_json", "require", "resolve_body_model_file", "rest_pelvis_height",
    "rotation_angle", "rotvec_to_matrix", "safe_name", "stable_rng", "surface_distance",
    "up_axis_rotation", "velocity_similarity", "write_dataset",
]  # fmt: skip
