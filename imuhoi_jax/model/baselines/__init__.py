"""Baselines for the paper's comparisons (DESIGN section 8; docs/baselines.md): DIP*, TransPose*,
TIP*, GlobalPose* ("*" = backbone + an object-velocity head) and the plug-in study (a backbone in
place of Stage II, with the main model's Stage I and Stage III fusion).

    from imuhoi_jax.model import baselines
    bcfg = baselines.BaselineConfig(backbone="dip", variant="star")
    params = baselines.init_params(jax.random.PRNGKey(0), bcfg)
    out = baselines.apply(params, bcfg, x, init)                 # one sequence
    res = evaluate.evaluate(params, bcfg, sequences)             # the same metrics pipeline
    train.train(TrainConfig(baseline={"backbone": "dip"}, ...), workdir)
"""

from imuhoi_jax.model.baselines.common import KINDS, LABELS, STAGES, STAR_HEAD, VARIANTS, BaselineConfig, is_baseline  # noqa: F401
from imuhoi_jax.model.baselines.pipeline import apply, backbone_apply, default_stages, eval_parts, init_params, load_any_weights, load_weights
