"""Baseline models as a whole: parameters, apply, the evaluation parts, the loss terms, weights;
``FAMILY``, the baselines' ``family.ModelFamily`` (what ``train`` and ``evaluate`` call).

    bcfg = BaselineConfig(backbone="transpose", variant="star")
    params = init_params(jax.random.PRNGKey(0), bcfg)   # {"backbone", "obj_head"} or {"backbone", "stage1", "stage3"}
    out = apply(params, bcfg, x, init)                  # one sequence (vmap for a batch)

"*" (``variant="star"``): the backbone's body + the "*" object head (``common.obj_head_apply``).
Plug-in (``variant="plugin"``): the backbone's body replaces Stage II; Stage I (``model.run_stage1``)
and Stage III (``model.run_stage3`` with the backbone's joints_rel / root) are the main model's.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax.model import imuhoi_family as IH
from imuhoi_jax.model import losses as L
from imuhoi_jax.model import pipeline as model
from imuhoi_jax.model.family import ModelFamily
from imuhoi_jax.model.baselines import common as C
from imuhoi_jax.model.baselines import dip, globalpose, tip, transpose

MODULES = {"dip": dip, "transpose": transpose, "tip": tip, "globalpose": globalpose}
# loss terms only baselines have (kept out of train.DEFAULT_WEIGHTS so the main model's saved
# configs are unchanged); TrainConfig.weights may override them
EXTRA_WEIGHTS = {"leaf_joints": 1.0, "all_joints": 1.0, "gravity": 1.0}


def init_params(key, bcfg: C.BaselineConfig) -> dict:
    """Random parameters (host-side, deterministic in key). Star: {"backbone", "obj_head"};
    plug-in: {"backbone", "stage1", "stage3"} (Stage I / III from ``model.init_params``)."""
    kb, ko, km = jax.random.split(key, 3)
    p = {"backbone": MODULES[bcfg.backbone].init_params(kb, bcfg)}
    if bcfg.variant == "star":
        p["obj_head"] = C.obj_head_init(ko, bcfg)
    else:
        mp = model.init_params(km, bcfg.model)
        p["stage1"], p["stage3"] = mp["stage1"], mp["stage3"]
    return p


def has_translation(bcfg: C.BaselineConfig) -> bool:
    """Whether the backbone learns its root translation (DIP does not: its root is a heuristic,
    kept out of its training losses)."""
    return MODULES[bcfg.backbone].HAS_TRANSLATION


def backbone_apply(params_backbone, bcfg: C.BaselineConfig, x, init, offline: bool = False) -> dict:
    """The backbone interface (``common``): -> dict pose, global_rot, joints_rel, root,
    reduced_pose_6d, + the backbone's loss outputs. x: ``inputs.Inputs`` (T, ...), init:
    ``InitState`` (unbatched). offline: DIP's whole-sequence bidirectional mode (training)."""
    return MODULES[bcfg.backbone].apply(params_backbone, bcfg, x, init, offline)


def apply(params, bcfg: C.BaselineConfig, x, init, root_override=None, offline: bool = False) -> dict:
    """The whole baseline over one sequence. root_override (T, 3): the ground-truth root (the
    without-root protocol); it drives the body and the wrists that feed Stage III (plug-in).
    -> dict: the backbone's fields, joints (T, 24, 3) world, and the object: star -> obj_vel_star,
    obj_pos_star (= obj_pos); plug-in -> Stage I's and Stage III's fields (``model.Outputs`` names)."""
    out = dict(backbone_apply(params["backbone"], bcfg, x, init, offline))
    root = out["root"] if root_override is None else jnp.asarray(root_override, jnp.float32)
    out["root"] = root
    if bcfg.variant == "star":
        o = C.obj_head_apply(params["obj_head"], bcfg, x, init)
        out.update(o, obj_pos=o["obj_pos_star"])
    else:
        s1 = model.run_stage1(params, bcfg.model, x, init)
        out.update(s1)
        out.update(model.run_stage3(params, bcfg.model, x, init, s1, out["joints_rel"], root))
    out["joints"] = out["joints_rel"] + root[:, None, :]
    return out


def eval_parts(params, bcfg: C.BaselineConfig, x, init):
    """What ``evaluate`` needs, as for the main model: -> (s1 dict with contact_prob, or None for a
    "*" model; body dict with joints_rel, global_rot; predicted root (T, 3); objects(root) ->
    {head: obj_pos (T, 3)} for the heads of ``bcfg.heads``)."""
    b = backbone_apply(params["backbone"], bcfg, x, init)
    if bcfg.variant == "star":
        o = C.obj_head_apply(params["obj_head"], bcfg, x, init)
        return None, b, b["root"], lambda root: {C.STAR_HEAD: o["obj_pos_star"]}
    s1 = model.run_stage1(params, bcfg.model, x, init)

    def objects(root):
        s3 = model.run_stage3(params, bcfg.model, x, init, s1, b["joints_rel"], root, head="fusion")
        return {"fusion": s3["obj_pos"], "fk_only": s3["obj_pos_fk_only"], "imu_only": s3["obj_pos_imu_only"]}

    return s1, b, b["root"], objects


# ----------------------------------------------------------------------------------- training
def default_stages(bcfg: C.BaselineConfig, init_from=()) -> tuple:
    """The curriculum of a baseline run, minus the subtrees loaded with ``init_from``:
    star: backbone, obj_head; plug-in: 1 (Stage I), backbone, 3 (Stage III on the backbone's body)."""
    if bcfg.variant == "star":
        st = (("backbone", "backbone"), ("obj_head", "obj_head"))
    else:
        st = (("1", "stage1"), ("backbone", "backbone"), ("3", "stage3"))
    have = set(init_from)
    return tuple(s for s, key in st if s == "3" or key not in have)


def stages_for(bcfg: C.BaselineConfig) -> tuple:
    """Stage names valid for this variant (anything else is an error)."""
    return ("backbone", "obj_head") if bcfg.variant == "star" else ("1", "backbone", "3")


def _gravity_targets(batch):
    """Ground-truth root-frame gravity R_pelvisᵀ (0, -1, 0) (B, T, 3); the pelvis local rotation
    is its global one."""
    R = batch["pose"][:, :, 0]
    return jnp.einsum("btji,j->bti", R, jnp.asarray(globalpose.DOWN, jnp.float32))


def _rel_joint_targets(batch, joints):
    """Pelvis-frame root-relative positions of ``joints`` (B, T, n, 3) (clean pelvis IMU frame)."""
    J = batch["joints"]
    rel = J[:, :, np.asarray(joints)] - J[:, :, :1]
    return jnp.einsum("btji,btnj->btni", batch["imu_ori"][:, :, 0], rel)


def extra_backbone_terms(out, batch, mask):
    """The backbone-specific loss terms (unweighted): leaf_joints, all_joints (TransPose /
    GlobalPose position stages, MSE), gravity (GlobalPose, mean 1 - cos over its three estimates)."""
    terms = {}
    if "leaf_joints" in out:
        terms["leaf_joints"] = L.mse(out["leaf_joints"], _rel_joint_targets(batch, transpose.LEAF_JOINTS), mask)
    if "all_joints" in out:
        terms["all_joints"] = L.mse(out["all_joints"], _rel_joint_targets(batch, transpose.ALL_JOINTS), mask)
    if "gravity" in out:
        g = _gravity_targets(batch)
        terms["gravity"] = L.masked_mean(1.0 - jnp.sum(out["gravity"] * g[:, :, None, :], -1), mask)
    return terms


def star_terms(o, wrists, batch, mask, vmask, fps, integral_k: int = 5):
    """The "*" head's HOI losses (unweighted): obj_vel (Huber on the velocity), obj_trans (position,
    integrated from S0), hoi_offset (‖(p̂_O - p̂_H) - (p_O - p_H)‖ on contact frames, the backbone's
    wrists), integral (k-frame displacement consistency)."""
    gt = batch["obj_pos"]
    v_gt = jnp.concatenate([jnp.zeros_like(gt[:, :1]), jnp.diff(gt, axis=1)], 1) * fps
    cmask = jnp.logical_and(batch["contact"], mask[..., None])
    d_pred = o["obj_pos_star"][:, :, None] - wrists
    d_gt = gt[:, :, None] - batch["joints"][:, :, 20:22]
    return {
        "obj_vel": L.huber(o["obj_vel_star"], v_gt, vmask),
        "obj_trans": L.l2_dist(o["obj_pos_star"], gt, mask),
        "hoi_offset": L.masked_mean(jnp.sqrt(jnp.sum((d_pred - d_gt) ** 2, -1) + 1e-12), cmask),
        "integral": L.integral_consistency(o["obj_vel_star"], gt, fps, integral_k, mask),
    }


def stage_subtrees(bcfg: C.BaselineConfig, stage: str) -> tuple:
    """The top-level keys ``stage`` trains: backbone, obj_head, stage1 ("1"), stage3 ("3")."""
    return {**C.STAGES, "1": ("stage1",), "3": ("stage3",)}[stage]


def _weight(w, name):
    return w[name] if name in w else EXTRA_WEIGHTS[name]


def stage_terms(params, bcfg: C.BaselineConfig, tcfg, stage: str, batch, key=None) -> dict:
    """The unweighted loss terms of ``stage`` on a sampler batch (B, W, ...). backbone: the Stage
    II terms where the outputs agree (DIP, which learns no root, is scored on the ground-truth
    root, without root_trans) plus its own (``extra_backbone_terms``); obj_head: ``star_terms`` on
    the frozen backbone's wrists; "1" / "3": Stage I / Stage III's terms on the backbone's body."""
    if stage not in stages_for(bcfg):
        raise ValueError(f"stage {stage!r} does not apply to a {bcfg.variant} baseline (stages: {stages_for(bcfg)})")
    mc = bcfg.model  # Stage I / III (and fps, acc_scale)
    x, init, mask, vmask = IH.training_inputs(mc, tcfg, batch, key)
    fps = mc.fps
    terms = {}
    run1 = jax.vmap(lambda x, i: model.run_stage1(params, mc, x, i))
    offline = stage == "backbone"  # DIP trains bidirectionally on whole windows
    body = jax.vmap(lambda x, i: backbone_apply(params["backbone"], bcfg, x, i, offline))(x, init)
    if stage == "backbone":
        if has_translation(bcfg):
            terms.update(L.stage2_terms(body, body["root"], batch, mask, vmask, fps))
        else:  # DIP: no learned root; its pose is scored on the ground-truth root (root_trans = 0)
            body_pose = {k: v for k, v in body.items() if k not in ("root_vel", "root_vel_local")}
            terms.update(L.stage2_terms(body_pose, batch["root"], batch, mask, vmask, fps))
            terms.pop("root_trans")
        terms.update(extra_backbone_terms(body, batch, mask))
    else:
        body = jax.tree.map(jax.lax.stop_gradient, body)
    if stage == "obj_head":
        o = jax.vmap(lambda x, i: C.obj_head_apply(params["obj_head"], bcfg, x, i))(x, init)
        terms.update(star_terms(o, body["joints_rel"][:, :, 20:22] + body["root"][:, :, None], batch, mask,
                                vmask, fps, tcfg.integral_k))  # fmt: skip
    if stage == "1":
        terms.update(L.stage1_terms(run1(x, init), mc, tcfg, batch, mask, vmask))
    if stage == "3":
        s1 = jax.tree.map(jax.lax.stop_gradient, run1(x, init))
        s3 = jax.vmap(lambda x, i, a, j, r: model.run_stage3(params, mc, x, i, a, j, r))(
            x, init, s1, body["joints_rel"], body["root"])  # fmt: skip
        terms.update(L.stage3_terms(s3, body["joints_rel"], body["root"], batch, mask, vmask, fps))
    return terms


def stage_loss(params, bcfg: C.BaselineConfig, tcfg, stage: str, batch, key):
    """-> (weighted total, {term: unweighted}) of ``stage_terms``; weights ``tcfg.weights``, then
    ``EXTRA_WEIGHTS`` for the backbone-only terms."""
    terms = stage_terms(params, bcfg, tcfg, stage, batch, key)
    return sum(_weight(tcfg.weights, k) * v for k, v in terms.items()), terms


def validation_terms(params, bcfg: C.BaselineConfig, tcfg, batch) -> dict:
    """Every stage's terms without augmentation. -> {stage: {term: value}} (one program)."""
    return {stage: stage_terms(params, bcfg, tcfg, stage, batch) for stage in stages_for(bcfg)}


# ----------------------------------------------------------------------------------- weights
def config_from_meta(meta: dict) -> C.BaselineConfig:
    """A saved ``{"model": ModelConfig dict, "baseline": other fields}`` -> BaselineConfig."""
    if "baseline" not in meta:
        raise ValueError("no 'baseline' entry: these are the main model's weights (load them with checkpoint.load_weights)")
    return C.BaselineConfig.from_dict({**meta["baseline"], "model": meta.get("model", {})})


def meta_of(bcfg: C.BaselineConfig) -> dict:
    """Inverse of ``config_from_meta`` (the layout of a baseline's weights ``config.json``)."""
    d = bcfg.to_dict()
    return {"model": d.pop("model"), "baseline": d}


def load_weights(directory):
    """Weights written by ``train.train`` for a baseline config. -> (params, BaselineConfig)."""
    from imuhoi_jax.io.checkpoint import CheckpointError
    from imuhoi_jax.io.checkpoint import load_weights as load_family

    d = Path(directory)
    cfg_path = d / "config.json"
    if not cfg_path.exists():
        raise CheckpointError(f"{d}: no config.json (is this a weights folder?)")
    if "baseline" not in json.loads(cfg_path.read_text()):
        raise CheckpointError(f"{cfg_path}: no 'baseline' entry: these are the main model's weights "
                              "(load them with checkpoint.load_weights)")  # fmt: skip
    return load_family(d)


def load_any_weights(directory):
    """Main-model or baseline weights (a folder or a shipped name). -> (params, ModelConfig |
    BaselineConfig). ``checkpoint.load_weights``."""
    from imuhoi_jax.io.checkpoint import load_weights as load_family

    return load_family(directory)


FAMILY = ModelFamily(
    name="baseline",
    extra_weights=EXTRA_WEIGHTS,
    config_from_meta=config_from_meta,
    meta_of=meta_of,
    init_params=init_params,
    stages=stages_for,
    default_stages=default_stages,
    stage_subtrees=stage_subtrees,
    frozen_leaves=lambda bcfg: IH.frozen_leaves(bcfg.model),
    stage_loss=stage_loss,
    validation_terms=validation_terms,
    stage_groups=lambda bcfg, stage: (stage,),
    after_stage=lambda params, bcfg, tcfg, stage, val_batches: IH.after_stage(params, bcfg.model, tcfg, stage, val_batches),
    eval_parts=eval_parts,
    heads=lambda bcfg: bcfg.heads,
    has_translation=has_translation,
)
