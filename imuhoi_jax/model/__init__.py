"""The model: IMU inputs, the three stages (contact / velocity, poser + root, object fusion),
the physics cues, the body model, the losses, and the model-family interface with the baselines.
`imuhoi_jax.model` itself is the pipeline's API of DESIGN section 10 (`model.pipeline` holds it).
"""

from imuhoi_jax.model.pipeline import (  # noqa: F401
    HEADS, Carry, ModelConfig, Outputs, init_carry, init_params, jit_run, make_step, run, run_stage1, run_stage2,
    run_stage3, step,
)
