"""imuhoi-jax: IMU-HOI (contact-gated FK/IMU fusion for human-object interaction capture) in JAX.

The small public API (DESIGN section 10) is re-exported here. The subpackages follow the data's
path: ``io`` (BVH, sensor exports, dataset converters, schema-1 files, checkpoints and shipped
weights, exports, the live stream) -> ``motion`` (retargeting, the real-motion library, the
synthetic generator, the HOI composer, synthesised IMUs, datasets) -> ``model`` (inputs, the three
stages, physics cues, body model, losses, the model-family interface and the baselines; run by
``model.pipeline``) -> ``train`` (the curriculum) -> ``evaluation`` (metrics, ``evaluate``,
plausibility, analysis, rendering). CHANGELOG.md lists where each old module went.
"""

from imuhoi_jax import geometry  # noqa: F401
from imuhoi_jax.io.checkpoint import load_weights  # noqa: F401
from imuhoi_jax.io.data import Sequence, load_sequence, save_sequence  # noqa: F401
from imuhoi_jax.model import body, features, inputs, nn  # noqa: F401
from imuhoi_jax.model.body import JOINT_NAMES, SMPL_PARENTS, default_offsets, forward_kinematics, inverse_kinematics  # noqa: F401
from imuhoi_jax.model.pipeline import ModelConfig, init_carry, init_params, run, step  # noqa: F401

__version__ = "0.2.0"
