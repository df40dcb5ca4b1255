"""IMU-HOI as a model family (``family.ModelFamily``): Stage I, II and III of ``imuhoi_jax.model.pipeline``
trained in the curriculum "1", "2", "3", "joint" (DESIGN section 6) on the terms of ``losses``.

Also the pieces every family shares: ``window_model_inputs`` (a sampler batch -> the model's
inputs, augmented in the jitted step) and ``fit_contact_temperature`` (after Stage I).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax.model import losses as L
from imuhoi_jax.model import pipeline as M
from imuhoi_jax.model.family import ModelFamily
from imuhoi_jax.train.optim import STAGES

STAGE_ORDER = ("1", "2", "3", "joint")
# the loss-term groups ("1": Stage I terms, "2": Stage II, "3": Stage III) each stage trains on
STAGE_GROUPS = {"1": ("1",), "2": ("2",), "3": ("3",), "joint": ("2", "3")}
HEAD_FIELDS = {"fusion": "obj_pos", "fk_only": "obj_pos_fk_only", "imu_only": "obj_pos_imu_only"}


def window_model_inputs(mcfg, batch, key=None, noise=None):
    """A sampler batch (B, W, ...) -> (Inputs, InitState) batched for ``vmap``; S0 from frame 0 of
    each window (ground truth, zero velocities: what a calibration gives at run time). With ``key``
    and ``noise`` the IMU signals get the training augmentation first. jit-able."""
    from imuhoi_jax.motion.imu import augment_imu_jax
    from imuhoi_jax.model.inputs import Frame, InitState, make_inputs

    acc, ori, oacc, oori = batch["imu_acc"], batch["imu_ori"], batch["obj_imu_acc"], batch["obj_imu_ori"]
    if key is not None and noise is not None and not noise.is_clean:
        acc, ori, oacc, oori = augment_imu_jax(key, acc, ori, oacc, oori, noise, mcfg.fps)
    frames = Frame(imu_acc=acc, imu_ori=ori, obj_acc=oacc, obj_ori=oori)
    B = acc.shape[0]
    init = InitState(
        pose=batch["pose"][:, 0], root=batch["root"][:, 0], offsets=batch["offsets"], joints=batch["joints"][:, 0],
        joint_vel=jnp.zeros((B, 24, 3)), obj_pos=batch["obj_pos"][:, 0], obj_rot=batch["obj_imu_ori"][:, 0],
        obj_vel=jnp.zeros((B, 3)),
    )  # fmt: skip
    x = jax.vmap(make_inputs, in_axes=(0, 0, None))(frames, init, mcfg.acc_scale)
    return x, init


def training_inputs(mcfg, tcfg, batch, key):
    """-> (x, init, mask, vmask) of a batch: augmented with ``tcfg.augment`` when ``key`` is given;
    vmask is the mask without each window's first frame (no velocity target there)."""
    from imuhoi_jax.motion.imu import NoiseConfig

    noise = NoiseConfig.from_dict(tcfg.augment) if key is not None else None
    x, init = window_model_inputs(mcfg, batch, key, noise)
    mask = batch["mask"]
    return x, init, mask, mask.at[:, 0].set(False)


def group_terms(params, mcfg, tcfg, groups, x, init, batch, mask, vmask, key=None) -> dict:
    """The loss terms of ``groups`` (a subset of "1", "2", "3"). -> {group: {term: value}}.

    Stage III always sees Stage I without gradient; it sees Stage II with gradient only when
    group "2" is trained with it (the joint stage). With ``key``, the fused recurrence starts from
    a perturbed object position (``tcfg.fused_init_noise_m``)."""
    fps = mcfg.fps
    out = {}
    s1 = jax.vmap(lambda x, i: M.run_stage1(params, mcfg, x, i))(x, init) if {"1", "3"} & set(groups) else None
    if "1" in groups:
        out["1"] = L.stage1_terms(s1, mcfg, tcfg, batch, mask, vmask)
    if {"2", "3"} & set(groups):
        s2, root = jax.vmap(lambda x, i, q: M.run_stage2(params, mcfg, x, i, q))(x, init, s1["phys"]) if s1 is not None \
            else jax.vmap(lambda x, i: M.run_stage2(params, mcfg, x, i))(x, init)
    if "2" in groups:
        out["2"] = L.stage2_terms(s2, root, batch, mask, vmask, fps)
    if "3" in groups:
        if "2" not in groups:
            s2, root = jax.tree.map(jax.lax.stop_gradient, (s2, root))
        p0 = init.obj_pos
        if key is not None and tcfg.fused_init_noise_m > 0:
            p0 = p0 + tcfg.fused_init_noise_m * jax.random.normal(jax.random.fold_in(key, 3), p0.shape)
        s3 = jax.vmap(lambda x, i, a, j, r, q: M.run_stage3(params, mcfg, x, i, a, j, r, fused_init=q))(
            x, init, jax.tree.map(jax.lax.stop_gradient, s1), s2["joints_rel"], root, p0)  # fmt: skip
        out["3"] = L.stage3_terms(s3, s2["joints_rel"], root, batch, mask, vmask, fps)
    return out


def stages(cfg) -> tuple:
    return STAGE_ORDER


def stage_loss(params, cfg, tcfg, stage, batch, key):
    """The terms of ``stage``'s groups on one batch. -> (weighted total, {term: unweighted})."""
    if stage not in STAGE_GROUPS:
        raise ValueError(f"stage {stage!r} does not apply to the IMU-HOI model (stages: {STAGE_ORDER})")
    x, init, mask, vmask = training_inputs(cfg, tcfg, batch, key)
    groups = group_terms(params, cfg, tcfg, STAGE_GROUPS[stage], x, init, batch, mask, vmask, key)
    terms = {k: v for g in groups.values() for k, v in g.items()}
    return sum(tcfg.weights[k] * v for k, v in terms.items()), terms


def validation_terms(params, cfg, tcfg, batch) -> dict:
    """Every loss-term group on one batch, without augmentation (the validation of all four
    stages, from one program). -> {"1" | "2" | "3": {term: value}}."""
    x, init, mask, vmask = training_inputs(cfg, tcfg, batch, None)
    return group_terms(params, cfg, tcfg, ("1", "2", "3"), x, init, batch, mask, vmask)


@functools.lru_cache(maxsize=8)
def _stage1_program(mcfg):
    """Jitted batched Stage I on sampler windows, compiled once per model config (not per stage
    or per ``train`` call)."""
    return jax.jit(lambda p, b: jax.vmap(lambda x, i: M.run_stage1(p, mcfg, x, i))(*window_model_inputs(mcfg, b)))


def fit_contact_temperature(params, mcfg, val_batches):
    """The contact temperature (``losses.fit_temperature``) of Stage I's raw logits on the
    validation windows, set in ``params["stage1"]``. -> (params, temperature)."""
    f = _stage1_program(mcfg)
    p1 = dict(params, stage1=dict(params["stage1"], temperature=jnp.ones_like(params["stage1"]["temperature"])))
    zs, ys = [], []
    for b in val_batches:
        s1 = f(p1, b)
        m = np.asarray(b["mask"])
        zs.append(np.asarray(s1["contact_logits_raw"])[m])
        ys.append(np.asarray(b["contact"])[m])
    t = L.fit_temperature(np.concatenate(zs), np.concatenate(ys))
    params = dict(params, stage1=dict(params["stage1"], temperature=jnp.asarray(t, jnp.float32)))
    return params, t


def after_stage(params, cfg, tcfg, stage, val_batches):
    """After Stage I (when ``tcfg.fit_temperature`` and the model uses one): the contact temperature."""
    if stage == "1" and tcfg.fit_temperature and cfg.use_temperature and val_batches:
        params, t = fit_contact_temperature(params, cfg, val_batches)
        return params, {"kind": "temperature", "stage": "1", "temperature": t}
    return params, None


def frozen_leaves(cfg) -> tuple:
    """Stage III's beta, tau stay fixed unless the model config learns them."""
    return () if cfg.learn_beta_tau else ("stage3/beta", "stage3/tau")


def eval_parts(params, cfg, x, init):
    """``family.ModelFamily.eval_parts`` of one sequence: Stage I, Stage II (body and root) and
    objects(root) re-running Stage III on a given root -> the three heads."""
    s1 = M.run_stage1(params, cfg, x, init)
    s2, root_pred = M.run_stage2(params, cfg, x, init, s1["phys"])

    def objects(root):
        s3 = M.run_stage3(params, cfg, x, init, s1, s2["joints_rel"], root, head="fusion")
        return {h: s3[HEAD_FIELDS[h]] for h in M.HEADS}

    return s1, s2, root_pred, objects


def config_from_meta(meta: dict):
    """``{"model": ModelConfig dict}`` (or the bare model dict of early weights) -> ModelConfig."""
    return M.ModelConfig.from_dict(meta.get("model", meta))


FAMILY = ModelFamily(
    name="imuhoi",
    extra_weights={},
    config_from_meta=config_from_meta,
    meta_of=lambda cfg: {"model": cfg.to_dict()},
    init_params=M.init_params,
    stages=stages,
    default_stages=lambda cfg, init_from=(): STAGE_ORDER,
    stage_subtrees=lambda cfg, stage: STAGES[stage],
    frozen_leaves=frozen_leaves,
    stage_loss=stage_loss,
    validation_terms=validation_terms,
    stage_groups=lambda cfg, stage: STAGE_GROUPS[stage],
    after_stage=after_stage,
    eval_parts=eval_parts,
    heads=lambda cfg: tuple(M.HEADS),
    has_translation=lambda cfg: True,
)
