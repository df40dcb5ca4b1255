"""Curriculum training (paper Sec. 3.5, DESIGN section 6): ``train(config, workdir)``.

Stages, each one optax loop over a jitted step with the other subtrees frozen bit-exactly
(``optim.make_optimizer``: ``optax.partition`` + ``set_to_zero``, rebuilt per stage):

1. Stage I alone: object velocity (Huber), hand velocity (Huber), contacts (focal), the
   "object moving" logit, integral consistency over k frames, the stationarity gate.
   Afterwards the contact temperature is fitted on the validation split.
2. Stage II with I frozen: joint velocities, reduced pose (6D), root velocity (local and world),
   root translation, wrist positions, foot contacts.
3. Stage III with I and II frozen: object translation, offset direction and length and the HOI
   offset on contact frames, velocity and acceleration consistency, gate and FK smoothness.
joint. II + III fine-tuned together at a reduced learning rate, I frozen.

Baselines (``TrainConfig.baseline`` set; ``imuhoi_jax.baselines``, docs/baselines.md) run through the
same loop with two more stages: ``backbone`` (the backbone's pose / root / contact losses, the Stage II
terms where the outputs agree plus its own) and ``obj_head`` (the "*" object head's HOI losses,
backbone frozen); a plug-in baseline trains stages ``1`` and ``3`` on the backbone's body instead
of Stage II's. ``TrainConfig.init_from`` loads top-level subtrees from existing weights first
(e.g. Stage I of the main model, the backbone of a "*" run), and their stages are skipped.

Model selection on the validation split (the official code selects on test): every
``val_every`` steps the stage's loss on fixed validation windows is computed and the best
parameters are kept; a stage ends with its best parameters.

``workdir`` layout: ``config.json``, ``data/`` (the synthetic dataset when the config names no
dataset), ``checkpoints/<stage>/<step>/`` (orbax: params, optimizer state, step, RNG, best params;
sampler position in the JSON meta), ``log.jsonl``, ``loss_<stage>.png``, ``weights/`` (the final
model: ``checkpoint.save_weights`` layout). ``resume=True`` continues every stage from its latest
checkpoint; a finished stage is not re-run.

Data parallel (``devices``, ``imuhoi train --devices N|all``; ``imuhoi_jax.distributed``,
docs/distributed.md): a 1-D mesh over the devices, the global batch (``batch_size``) sharded along
it, parameters and optimizer state replicated, one jitted step whose gradient all-reduce XLA
inserts. In a multi-process run (``jax.distributed``) each process reads its own rows of every
batch, every process takes part in the (orbax-coordinated) checkpoints, and process 0 alone writes
the logs, plots and JSON files. The training windows are read from the files on demand
(``load_split(..., lazy=True)``) and batches are made ahead in a background thread
(``dataset.Prefetcher``); neither changes a batch.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from . import distributed as D
from . import losses as L
from .body import forward_kinematics
from .checkpoint import CheckpointError, TrainCheckpointer, write_json_atomic
from .optim import STAGES, make_optimizer, stage_labels

STAGE_ORDER = ("1", "2", "3", "joint")
BASELINE_STAGES = ("backbone", "obj_head")
TRAIN_ORDER = ("1", "backbone", "obj_head", "2", "3", "joint")  # the order stages run in

DEFAULT_WEIGHTS = {
    # stage I (official weights 1; the paper-only terms small)
    "obj_vel": 1.0, "hand_vel": 1.0, "contact": 1.0, "moving": 0.2, "integral": 0.5, "stationarity": 0.1,
    # stage II (official)
    "joint_vel": 1.0, "reduced_pose": 10.0, "root_vel_local": 1.0, "root_vel_world": 1.0,
    "root_trans": 1.0, "wrist": 1.0, "foot_contact": 1.0,
    # stage III (official; obj_trans 0.1 with root, 1.0 without)
    "obj_trans": 0.1, "obj_trans_imu": 0.1, "offset_dir": 0.1, "offset_len": 0.1, "hoi_offset": 0.2,
    "vel_consistency": 0.1, "acc_consistency": 0.01, "gate_smooth": 0.01, "fk_smooth": 0.01,
    # the gate towards the branch contact says is right (``gate_branch_target``); off unless a config sets it
    "gate_branch": 0.0,
}  # fmt: skip
# loss terms only baselines have (kept out of DEFAULT_WEIGHTS so the main model's saved configs
# are unchanged); TrainConfig.weights may override them
BASELINE_WEIGHTS = {"leaf_joints": 1.0, "all_joints": 1.0, "gravity": 1.0}


def _weight(w, name):
    return w[name] if name in w else BASELINE_WEIGHTS[name]


def _stage_seed_index(stage):
    """The per-stage seed offset (unchanged for the main curriculum's stages)."""
    return STAGE_ORDER.index(stage) if stage in STAGE_ORDER else 10 + BASELINE_STAGES.index(stage)


@dataclasses.dataclass(frozen=True)
class StageConfig:
    """steps, lr, milestones (step decay x0.2); train_only: "top/key" paths (e.g.
    "stage2/inertial_weight"): when given, only these subtrees of the stage's trainable ones learn
    (a warm-started model's new parts alone), the rest stays frozen bit-exactly."""

    steps: int = 500
    lr: float = 2e-3
    milestones: tuple = ()
    train_only: tuple = ()

    @classmethod
    def from_dict(cls, d):
        d = dict(d)
        d["milestones"] = tuple(d.get("milestones", ()))
        d["train_only"] = tuple(d.get("train_only", ()))
        return cls(**d)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs; saved as ``config.json`` beside the checkpoints.

    dataset: a schema-1 dataset folder, or None to generate ``synth`` into ``<workdir>/data``
    (``synth``: n_train, n_val, n_test, n_long, seed, and optionally real_share, the share of
    real-motion HOI sequences (``realmotion.build_mixed_dataset``), compose, a
    ``compose.ComposeConfig`` dict, and libraries, the real-motion libraries by path
    (``realmotion.resolve_libraries``; default the shipped CMU one) with optional library_shares,
    and motion_augment, keyword arguments of ``realmotion.augment`` for the real training clips).
    model: overrides of ``model.ModelConfig`` fields. stages: {"1"|"2"|"3"|"joint": StageConfig}
    (a stage left out does not run).
    augment: ``imu.NoiseConfig`` fields of the training noise (applied inside the jitted step).
    switches of the paper-only Stage I items: use_focal, use_integral, fit_temperature
    (use_stationarity_gate lives in the model config).
    baseline: None (the main model) or ``baselines.BaselineConfig`` fields without ``model``
    (``{"backbone": "dip", "variant": "star", ...}``; the model overrides above configure its
    Stage I / III and fps). init_from: {top-level key: weights folder} subtrees loaded before
    training (shapes must match). Both are left out of ``to_dict`` while unset.
    """

    seed: int = 0
    dataset: str | None = None
    synth: dict = dataclasses.field(default_factory=lambda: {"n_train": 60, "n_val": 10, "n_test": 10, "n_long": 2, "seed": 0})
    model: dict = dataclasses.field(default_factory=dict)
    batch_size: int = 16
    window: int = 120
    stages: dict = dataclasses.field(default_factory=lambda: {s: StageConfig() for s in STAGE_ORDER})
    weights: dict = dataclasses.field(default_factory=lambda: dict(DEFAULT_WEIGHTS))
    augment: dict = dataclasses.field(default_factory=lambda: {"acc_sigma": 0.1})
    use_focal: bool = True
    focal_alpha: float = 0.25
    focal_gamma: float = 2.0
    use_integral: bool = True
    integral_k: int = 5
    fit_temperature: bool = True
    weight_decay: float = 1e-4
    clip_norm: float = 1.0
    log_every: int = 10
    ckpt_every: int = 100
    val_every: int = 100
    val_batches: int = 4
    # Stage III / joint: the fused recurrence of each training window starts from the true object
    # position plus N(0, this^2) per axis (m), as it does at run time once the estimate drifted
    fused_init_noise_m: float = 0.0
    baseline: dict | None = None
    init_from: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        stages = {}
        for k, v in dict(self.stages).items():
            if k not in TRAIN_ORDER:
                raise ValueError(f"TrainConfig.stages: unknown stage {k!r}, expected one of {TRAIN_ORDER}")
            stages[k] = v if isinstance(v, StageConfig) else StageConfig.from_dict(v)
        object.__setattr__(self, "stages", stages)
        unknown = set(self.weights) - set(DEFAULT_WEIGHTS) - set(BASELINE_WEIGHTS)
        if unknown:
            known = sorted(set(DEFAULT_WEIGHTS) | set(BASELINE_WEIGHTS))
            raise ValueError(f"TrainConfig.weights: unknown loss names {sorted(unknown)}; known: {known}")
        object.__setattr__(self, "weights", {**DEFAULT_WEIGHTS, **self.weights})
        if self.baseline is not None:
            if not isinstance(self.baseline, dict) or "model" in self.baseline:
                raise ValueError("TrainConfig.baseline: expected a dict of baselines.BaselineConfig fields "
                                 "without 'model' (the model overrides go in TrainConfig.model)")  # fmt: skip
            self.network_config()  # validates the fields (ValueError naming the key)
        if not isinstance(self.init_from, dict) or not all(isinstance(v, str) for v in self.init_from.values()):
            raise ValueError(f"TrainConfig.init_from: expected {{top-level key: weights folder}}, found {self.init_from!r}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["stages"] = {k: {**{f: g for f, g in dataclasses.asdict(v).items() if f != "train_only" or g},
                           "milestones": list(v.milestones)} for k, v in self.stages.items()}  # fmt: skip
        for k, v in self.stages.items():
            if v.train_only:
                d["stages"][k]["train_only"] = list(v.train_only)
        if self.baseline is None:
            d.pop("baseline")
        if not self.init_from:
            d.pop("init_from")
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"training config: unknown keys {sorted(unknown)}; known: {sorted(names)}")
        return cls(**d)

    @classmethod
    def load(cls, path) -> "TrainConfig":
        """A ``.json`` or ``.toml`` file."""
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"training config {path} does not exist")
        if path.suffix == ".toml":
            import tomllib

            d = tomllib.loads(path.read_text())
        else:
            d = json.loads(path.read_text())
        return cls.from_dict(d)

    def model_config(self):
        from .model import ModelConfig

        return ModelConfig.from_dict({**ModelConfig().to_dict(), **self.model})

    def network_config(self):
        """What the run trains: ``model_config()``, or the ``baselines.BaselineConfig`` (with that
        model config inside) when ``baseline`` is set."""
        if self.baseline is None:
            return self.model_config()
        from .baselines.common import BaselineConfig

        return BaselineConfig.from_dict({**self.baseline, "model": self.model_config().to_dict()})


# ------------------------------------------------------------------------------ batches
SAMPLER_KEYS = ("imu_acc", "imu_ori", "obj_imu_acc", "obj_imu_ori", "pose", "root", "joints", "offsets",
                "obj_pos", "obj_rot", "contact", "foot_contact", "obj_moving")  # fmt: skip


def window_model_inputs(mcfg, batch, key=None, noise=None):
    """A sampler batch (B, W, ...) -> (Inputs, InitState) batched for ``vmap``; S0 from frame 0 of
    each window (ground truth, zero velocities: what a calibration gives at run time). With ``key``
    and ``noise`` the IMU signals get the training augmentation first. jit-able."""
    from .imu import augment_imu_jax
    from .inputs import Frame, InitState, make_inputs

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


def _backward_vel(p, fps):
    """(B, T, ..., 3) -> backward-difference velocity, zero at t = 0."""
    return jnp.concatenate([jnp.zeros_like(p[:, :1]), jnp.diff(p, axis=1)], 1) * fps


# ------------------------------------------------------------------------------ stage losses
def stage1_terms(s1, mcfg, tcfg, batch, mask, vmask) -> dict:
    """Stage I loss terms (unweighted) of Stage I's outputs (batched)."""
    fps = mcfg.fps
    terms = {}
    terms["obj_vel"] = L.huber(s1["obj_vel"], _backward_vel(batch["obj_pos"], fps), vmask)
    terms["hand_vel"] = L.huber(s1["hand_vel"], _backward_vel(batch["joints"][:, :, 20:22], fps), vmask)
    contact = batch["contact"].astype(jnp.float32)
    if tcfg.use_focal:
        terms["contact"] = L.focal_loss(s1["contact_logits"], contact, mask, tcfg.focal_alpha, tcfg.focal_gamma)
    else:
        terms["contact"] = L.bce_with_logits(s1["contact_logits"], contact, mask)
    if mcfg.contact_moving_logit:
        terms["moving"] = L.bce_with_logits(s1["moving_logit"], batch["obj_moving"].astype(jnp.float32), mask)
    if tcfg.use_integral:
        terms["integral"] = L.integral_consistency(s1["obj_vel"], batch["obj_pos"], fps, tcfg.integral_k, mask)
    if mcfg.use_stationarity_gate:
        g = jnp.clip(s1["stationarity"], 1e-4, 1 - 1e-4)
        y = batch["obj_moving"].astype(jnp.float32)
        terms["stationarity"] = L.masked_mean(-(y * jnp.log(g) + (1 - y) * jnp.log(1 - g)), mask)
    return terms


def stage2_terms(s2, root, batch, mask, vmask, fps) -> dict:
    """Stage II loss terms (unweighted) of a body trajectory (batched): the Stage II outputs, or
    a baseline backbone's (a term is computed when its output is present: joint_vel,
    root_vel_local, root_vel, foot_contact_logits; reduced_pose_6d, joints_rel and root always)."""
    from . import stage2 as S2

    terms = {}
    pelvis = batch["imu_ori"][:, :, 0]  # the frame the poser works in (clean signal)
    if "joint_vel" in s2:
        vt = jax.vmap(lambda j, r: S2.velocity_targets(j, r, fps))(batch["joints"], pelvis)
        terms["joint_vel"] = L.mse(s2["joint_vel"], vt, vmask)
    gt_global = jax.vmap(lambda o, p, r: forward_kinematics(o, p, r)[0])(batch["offsets"], batch["pose"], batch["root"])
    terms["reduced_pose"] = L.mse(s2["reduced_pose_6d"], S2.reduced_pose_targets(gt_global), mask)
    rv_world, rv_local = jax.vmap(lambda r, R: S2.root_velocity_targets(r, R, fps))(batch["root"], pelvis)
    if "root_vel_local" in s2:
        terms["root_vel_local"] = L.mse(s2["root_vel_local"], rv_local, vmask)
    if "root_vel" in s2:
        terms["root_vel_world"] = L.mse(s2["root_vel"], rv_world, vmask)
    terms["root_trans"] = L.l2_dist(root, batch["root"], mask)
    wrists = s2["joints_rel"][:, :, 20:22] + root[:, :, None]
    terms["wrist"] = L.l2_dist(wrists, batch["joints"][:, :, 20:22], mask[..., None])
    if "foot_contact_logits" in s2:
        terms["foot_contact"] = L.bce_with_logits(s2["foot_contact_logits"], batch["foot_contact"].astype(jnp.float32), mask)
    return terms


def stage3_terms(s3, joints_rel, root, batch, mask, vmask, fps) -> dict:
    """Stage III loss terms (unweighted) of Stage III's outputs on a body (joints_rel, root; batched)."""
    gt = batch["obj_pos"]
    contact = batch["contact"]
    terms = {}
    terms["obj_trans"] = L.l2_dist(s3["obj_pos"], gt, mask)
    terms["obj_trans_imu"] = L.l2_dist(s3["obj_pos_imu"], gt, mask)
    wrists = joints_rel[:, :, 20:22] + root[:, :, None]
    R_O = batch["obj_imu_ori"]
    d_gt = jnp.einsum("btji,btsj->btsi", R_O, gt[:, :, None] - batch["joints"][:, :, 20:22])  # paper Eq. (4)
    len_gt = jnp.sqrt(jnp.sum(d_gt**2, -1) + 1e-12)
    cmask = jnp.logical_and(contact, mask[..., None])  # (B, T, 2)
    terms["offset_dir"] = L.masked_mean(1.0 - jnp.sum(s3["offset_dir"] * d_gt / len_gt[..., None], -1), cmask)
    terms["offset_len"] = L.masked_mean(jnp.abs(s3["offset_len"] - len_gt), cmask)
    fk = jnp.stack([s3["obj_pos_fk_left"], s3["obj_pos_fk_right"]], 2)
    hoi_pred = jnp.einsum("btji,btsj->btsi", R_O, fk - wrists)
    terms["hoi_offset"] = L.masked_mean(jnp.sqrt(jnp.sum((hoi_pred - d_gt) ** 2, -1) + 1e-12), cmask)
    v_pred = _backward_vel(s3["obj_pos"], fps)
    terms["vel_consistency"] = L.l2_dist(v_pred, _backward_vel(gt, fps), vmask)
    a_pred = _backward_vel(v_pred, fps)
    amask = vmask.at[:, 1].set(False)
    terms["acc_consistency"] = L.l2_dist(a_pred, _backward_vel(_backward_vel(gt, fps), fps), amask)
    terms["gate_smooth"] = L.temporal_smoothness(s3["gate_weights"], mask)
    terms["fk_smooth"] = L.temporal_smoothness(fk.reshape(*fk.shape[:2], 6), mask)
    target = gate_branch_target(contact)
    terms["gate_branch"] = L.masked_mean(-jnp.sum(target * jnp.log(s3["gate_weights"] + 1e-8), -1), mask)
    return terms


def gate_branch_target(contact):
    """What the gate should weigh, from the ground-truth contact: a holding hand's FK branch (both
    halves in a two-hand hold: the object is rigid in either hand), the IMU branch when no hand
    holds (the object rests or flies: nothing but its IMU follows it). An error-based target
    (softmax of the branches' errors) was tried first and taught the gate to follow a nearby hand
    it was not holding (docs/model.md). contact (..., 2) bool -> (..., 3) over (L, R, IMU)."""
    c = contact.astype(jnp.float32)
    none = 1.0 - jnp.max(c, -1, keepdims=True)
    t = jnp.concatenate([c, none], -1)
    return t / jnp.sum(t, -1, keepdims=True)


def stage_losses(params, mcfg, tcfg: TrainConfig, stage: str, batch, key):
    """All loss terms of ``stage`` on one batch. mcfg: ``model.ModelConfig`` or a
    ``baselines.BaselineConfig``. -> (total, dict of unweighted terms)."""
    from . import model as M
    from .imu import NoiseConfig

    baseline = not isinstance(mcfg, M.ModelConfig)
    mc = mcfg.model if baseline else mcfg  # Stage I / III (and fps, acc_scale)
    noise = NoiseConfig.from_dict(tcfg.augment) if key is not None else None
    x, init = window_model_inputs(mc, batch, key, noise)
    mask = batch["mask"]
    fps = mc.fps
    vmask = mask.at[:, 0].set(False)  # no velocity target at a window's first frame
    w = tcfg.weights
    terms = {}

    run1 = jax.vmap(lambda x, i: M.run_stage1(params, mc, x, i))

    if baseline:
        from .baselines import pipeline as BP

        if stage not in BP.stages_for(mcfg):
            raise ValueError(f"stage {stage!r} does not apply to a {mcfg.variant} baseline (stages: {BP.stages_for(mcfg)})")
        offline = stage == "backbone"  # DIP trains bidirectionally on whole windows
        body = jax.vmap(lambda x, i: BP.backbone_apply(params["backbone"], mcfg, x, i, offline))(x, init)
        if stage == "backbone":
            if BP.has_translation(mcfg):
                terms.update(stage2_terms(body, body["root"], batch, mask, vmask, fps))
            else:  # DIP: no learned root; its pose is scored on the ground-truth root (root_trans = 0)
                body_pose = {k: v for k, v in body.items() if k not in ("root_vel", "root_vel_local")}
                terms.update(stage2_terms(body_pose, batch["root"], batch, mask, vmask, fps))
                terms.pop("root_trans")
            terms.update(BP.extra_backbone_terms(body, batch, mask))
        else:
            body = jax.tree.map(jax.lax.stop_gradient, body)
        if stage == "obj_head":
            o = jax.vmap(lambda x, i: BP.C.obj_head_apply(params["obj_head"], mcfg, x, i))(x, init)
            terms.update(BP.star_terms(o, body["joints_rel"][:, :, 20:22] + body["root"][:, :, None], batch, mask,
                                       vmask, fps, tcfg.integral_k))  # fmt: skip
        if stage == "1":
            terms.update(stage1_terms(run1(x, init), mc, tcfg, batch, mask, vmask))
        if stage == "3":
            s1 = jax.tree.map(jax.lax.stop_gradient, run1(x, init))
            s3 = jax.vmap(lambda x, i, a, j, r: M.run_stage3(params, mc, x, i, a, j, r))(
                x, init, s1, body["joints_rel"], body["root"])  # fmt: skip
            terms.update(stage3_terms(s3, body["joints_rel"], body["root"], batch, mask, vmask, fps))
        return sum(_weight(w, k) * v for k, v in terms.items()), terms

    groups = _main_terms(params, mcfg, tcfg, STAGE_GROUPS[stage], x, init, batch, mask, vmask, key)
    terms = {k: v for g in groups.values() for k, v in g.items()}
    total = sum(w[k] * v for k, v in terms.items())
    return total, terms


# the loss-term groups ("1": Stage I terms, "2": Stage II, "3": Stage III) each stage trains on
STAGE_GROUPS = {"1": ("1",), "2": ("2",), "3": ("3",), "joint": ("2", "3")}


def _main_terms(params, mcfg, tcfg, groups, x, init, batch, mask, vmask, key=None) -> dict:
    """The main model's loss terms of ``groups`` (a subset of "1", "2", "3"). -> {group: {term: value}}.

    Stage III always sees Stage I without gradient; it sees Stage II with gradient only when
    group "2" is trained with it (the joint stage). With ``key``, the fused recurrence starts from
    a perturbed object position (``tcfg.fused_init_noise_m``)."""
    from . import model as M

    fps = mcfg.fps
    out = {}
    s1 = jax.vmap(lambda x, i: M.run_stage1(params, mcfg, x, i))(x, init) if {"1", "3"} & set(groups) else None
    if "1" in groups:
        out["1"] = stage1_terms(s1, mcfg, tcfg, batch, mask, vmask)
    if {"2", "3"} & set(groups):
        s2, root = jax.vmap(lambda x, i, q: M.run_stage2(params, mcfg, x, i, q))(x, init, s1["phys"]) if s1 is not None \
            else jax.vmap(lambda x, i: M.run_stage2(params, mcfg, x, i))(x, init)
    if "2" in groups:
        out["2"] = stage2_terms(s2, root, batch, mask, vmask, fps)
    if "3" in groups:
        if "2" not in groups:
            s2, root = jax.tree.map(jax.lax.stop_gradient, (s2, root))
        p0 = init.obj_pos
        if key is not None and tcfg.fused_init_noise_m > 0:
            p0 = p0 + tcfg.fused_init_noise_m * jax.random.normal(jax.random.fold_in(key, 3), p0.shape)
        s3 = jax.vmap(lambda x, i, a, j, r, q: M.run_stage3(params, mcfg, x, i, a, j, r, fused_init=q))(
            x, init, jax.tree.map(jax.lax.stop_gradient, s1), s2["joints_rel"], root, p0)  # fmt: skip
        out["3"] = stage3_terms(s3, s2["joints_rel"], root, batch, mask, vmask, fps)
    return out


def validation_terms(params, mcfg, tcfg: TrainConfig, batch) -> dict:
    """Every loss-term group of the main model on one batch, without augmentation (the validation
    of all four stages, from one program). -> {"1" | "2" | "3": {term: value}}."""
    x, init = window_model_inputs(mcfg, batch)
    mask = batch["mask"]
    return _main_terms(params, mcfg, tcfg, ("1", "2", "3"), x, init, batch, mask, mask.at[:, 0].set(False))


# ------------------------------------------------------------------------------ the loop
def _stage_steps(tcfg, stage):
    return tcfg.stages.get(stage, StageConfig(steps=0)).steps


def _strip(batch):
    """A sampler batch without its bookkeeping keys (``seq_index``, ``start``)."""
    return {k: v for k, v in batch.items() if k not in ("seq_index", "start")}


def _log(workdir, record):
    with open(Path(workdir) / "log.jsonl", "a") as f:
        f.write(json.dumps(record) + "\n")


def _trim_log(workdir, stage, step):
    """Drop log lines of ``stage`` after ``step`` (they were written after the restored checkpoint)."""
    p = Path(workdir) / "log.jsonl"
    if not p.exists():
        return
    keep = [ln for ln in p.read_text().splitlines() if ln.strip() and not (
        json.loads(ln).get("stage") == stage and json.loads(ln).get("step", 0) > step)]  # fmt: skip
    p.write_text("".join(ln + "\n" for ln in keep))


def plot_losses(workdir, stage):
    """``loss_<stage>.png`` from ``log.jsonl``: training total and terms, validation total."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = Path(workdir) / "log.jsonl"
    recs = [json.loads(ln) for ln in p.read_text().splitlines() if ln.strip()]
    tr = [r for r in recs if r.get("stage") == stage and r.get("kind") == "train"]
    va = [r for r in recs if r.get("stage") == stage and r.get("kind") == "val"]
    if not tr:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    steps = [r["step"] for r in tr]
    axes[0].plot(steps, [r["loss"] for r in tr], label="train (weighted total)", c="k")
    if va:
        axes[0].plot([r["step"] for r in va], [r["loss"] for r in va], "o-", label="validation", c="tab:red")
    axes[0].set_yscale("log")
    axes[0].set_xlabel("step")
    axes[0].set_title(f"stage {stage}: total loss")
    axes[0].legend()
    for k in tr[0]["terms"]:
        axes[1].plot(steps, [r["terms"][k] for r in tr], label=k)
    axes[1].set_yscale("log")
    axes[1].set_xlabel("step")
    axes[1].set_title(f"stage {stage}: unweighted terms")
    axes[1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    out = Path(workdir) / f"loss_{stage}.png"
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def _load_data(tcfg: TrainConfig, workdir: Path, progress: bool, cache_mb: float = 256.0):
    """-> (dataset folder, train split, val split), both as ``SequenceFile`` handles read on
    demand (``cache_mb`` MB of decoded sequences each). The synthetic set is generated by process 0."""
    from .data import load_manifest
    from .dataset import build_dataset, load_split
    from .imu import NoiseConfig

    if tcfg.dataset is not None:
        ddir = Path(tcfg.dataset)
        if not (ddir / "manifest.json").exists():
            raise FileNotFoundError(f"dataset {ddir}: no manifest.json (make one with `imuhoi synth` or `imuhoi convert`)")
    else:
        ddir = workdir / "data"
        if D.is_primary() and not (ddir / "manifest.json").exists():
            s = dict(tcfg.synth)
            # val / test / long get the realistic test-time sensor noise; train stays clean (the
            # training step adds its own augmentation)
            if s.get("real_share", 0.0) > 0:  # procedural + real-motion HOI (imuhoi_jax.realmotion)
                from .compose import ComposeConfig
                from .realmotion import build_mixed_dataset

                build_mixed_dataset(ddir, s["n_train"], s["n_val"], s["n_test"], s.get("n_long", 0), s["seed"],
                                    real_share=s["real_share"], noise=NoiseConfig.default(), progress=progress,
                                    compose_config=ComposeConfig.from_dict(s.get("compose", {})),
                                    libraries=s.get("libraries"), library_shares=s.get("library_shares"),
                                    motion_augment=s.get("motion_augment"))
            else:
                build_dataset(ddir, s["n_train"], s["n_val"], s["n_test"], s.get("n_long", 0), s["seed"],
                              noise=NoiseConfig.default(), progress=progress)
        D.barrier("imuhoi-synth-data")
    load_manifest(ddir)
    return ddir, load_split(ddir, "train", lazy=True, cache_mb=cache_mb), load_split(ddir, "val", lazy=True, cache_mb=cache_mb)


@functools.lru_cache(maxsize=16)
def _stage_fns(mcfg, tcfg_json: str, stage: str, mesh=None, val_sharded: bool = False):
    """(tx, jitted train step, validation loss ``val_fn(params, batch) -> float``) of one stage,
    cached so that a process that trains the same config twice (resume after a kill, tests)
    compiles each stage once; the main model's stages share one validation program.

    mesh: None (plain jit) or the data mesh: the state is replicated, the batch sharded along the
    mesh (the validation batch too when ``val_sharded``, else replicated)."""
    import optax

    from . import model as M
    from .baselines.common import STAGES as BASELINE_TRAINABLE

    tcfg = TrainConfig.from_dict(json.loads(tcfg_json))
    sc = tcfg.stages[stage]
    trainable = {**STAGES, **BASELINE_TRAINABLE}[stage]
    learn_beta_tau = getattr(getattr(mcfg, "model", mcfg), "learn_beta_tau", True)

    def labels(params):
        lab = stage_labels(params, trainable)
        if sc.train_only:
            lab = _train_only(lab, sc.train_only)
        if not learn_beta_tau and "stage3" in lab:  # beta, tau fixed unless the model config says otherwise
            lab["stage3"] = {**lab["stage3"], **{k: "frozen" for k in ("beta", "tau") if k in lab["stage3"]}}
        return lab

    tx = make_optimizer(None, trainable, sc.lr, tcfg.weight_decay, sc.milestones, clip_norm=tcfg.clip_norm, labels=labels)

    def step(state, batch):
        key, sub = jax.random.split(jax.random.wrap_key_data(state["rng"]))
        (loss, terms), grads = jax.value_and_grad(
            lambda p: stage_losses(p, mcfg, tcfg, stage, batch, sub), has_aux=True)(state["params"])  # fmt: skip
        updates, opt_state = tx.update(grads, state["opt_state"], state["params"])
        params = optax.apply_updates(state["params"], updates)
        new = dict(state, params=params, opt_state=opt_state, step=state["step"] + 1, rng=jax.random.key_data(key))
        return new, loss, terms

    # model.compiler_options() measured slower for this step (experiments/speed/train_step_options.py,
    # experiments/results/bench_model.md), so it keeps XLA's defaults
    step_fn = _jit_sharded(step, mesh, True)
    if isinstance(mcfg, M.ModelConfig):  # one validation program for all four stages
        terms_fn = _validation_program(mcfg, tcfg_json, mesh, val_sharded)
        w = tcfg.weights

        def val_fn(params, batch):
            groups = terms_fn(params, batch)
            return float(sum(w[k] * float(D.to_host(v)) for g in STAGE_GROUPS[stage] for k, v in groups[g].items()))
    else:
        val = lambda params, batch: stage_losses(params, mcfg, tcfg, stage, batch, None)[0]  # noqa: E731
        val_jit = _jit_sharded(val, mesh, val_sharded)
        val_fn = lambda params, batch: float(D.to_host(val_jit(params, batch)))  # noqa: E731
    return tx, step_fn, val_fn


def _jit_sharded(f, mesh, batch_sharded: bool):
    """jit of ``f(params, batch)``: plain, or with replicated params and a sharded (or replicated) batch."""
    if mesh is None:
        return jax.jit(f)
    repl, data = D.replicated(mesh), D.batch_sharding(mesh)
    return jax.jit(f, in_shardings=(repl, data if batch_sharded else repl), out_shardings=repl)


@functools.lru_cache(maxsize=8)
def _validation_program(mcfg, tcfg_json: str, mesh=None, val_sharded: bool = False):
    """Jitted ``validation_terms`` of one training config, shared by the four stages."""
    tcfg = TrainConfig.from_dict(json.loads(tcfg_json))
    return _jit_sharded(lambda p, b: validation_terms(p, mcfg, tcfg, b), mesh, val_sharded)


@functools.lru_cache(maxsize=8)
def _stage1_program(mcfg):
    """Jitted batched Stage I on sampler windows, compiled once per model config (not per stage
    or per ``train`` call)."""
    from . import model as M

    return jax.jit(lambda p, b: jax.vmap(lambda x, i: M.run_stage1(p, mcfg, x, i))(*window_model_inputs(mcfg, b)))


def _fit_contact_temperature(params, mcfg, tcfg, val_batches):
    mcfg = getattr(mcfg, "model", mcfg)  # a baseline's Stage I config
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


def _train_only(labels, paths):
    """Labels with every leaf "frozen" except those under the "top/key/..." ``paths`` (which keep
    their stage's label). A path that names no subtree is a ValueError."""
    out = jax.tree.map(lambda _: "frozen", labels)
    for path in paths:
        keys = path.split("/")
        src, dst = labels, out
        for k in keys[:-1]:
            if not isinstance(src, dict) or k not in src:
                raise ValueError(f"StageConfig.train_only: {path!r} names no parameter subtree")
            src, dst = src[k], dst[k]
        if not isinstance(src, dict) or keys[-1] not in src:
            raise ValueError(f"StageConfig.train_only: {path!r} names no parameter subtree")
        dst[keys[-1]] = src[keys[-1]]
    return out


# leaves a warm start may lack (new fixed parameters of a switch; they keep their initial values)
WARM_START_NEW_LEAVES = ("inertial_weight", "phys_weight")


def _warm_start(target, src, where: str):
    """``src`` in the structure of ``target``: equal shapes are copied; a Linear weight (out, in)
    whose source has fewer inputs gets them as its first columns and zeros for the new ones (the
    new inputs then change nothing at step 0); a ``WARM_START_NEW_LEAVES`` leaf the source lacks
    keeps the target's value. Anything else is a ValueError naming the path."""
    if isinstance(target, dict):
        if not isinstance(src, dict):
            raise ValueError(f"{where}: expected a subtree, found an array")
        extra = sorted(set(src) - set(target))
        if extra:
            raise ValueError(f"{where}: the source has leaves this model lacks: {extra}")
        out = {}
        for k, v in target.items():
            if k not in src:
                if k not in WARM_START_NEW_LEAVES:
                    raise ValueError(f"{where}/{k}: missing in the source")
                out[k] = v
            else:
                out[k] = _warm_start(v, src[k], f"{where}/{k}")
        return out
    a = np.asarray(src)
    want = tuple(target.shape)
    if a.shape == want and a.dtype == target.dtype:
        return jnp.asarray(a)
    if a.ndim == 2 and len(want) == 2 and a.shape[0] == want[0] and a.shape[1] < want[1] and where.endswith("w"):
        return jnp.asarray(np.concatenate([a, np.zeros((want[0], want[1] - a.shape[1]), a.dtype)], 1))
    raise ValueError(f"{where}: shape {a.shape} ({a.dtype}) in the source, {want} ({target.dtype}) in this model")


def _init_from(params, init_from: dict):
    """Replace top-level subtrees of ``params`` by those of existing weights folders (main-model or
    baseline weights), warm-started where this model has more (``_warm_start``: new input columns
    zero, new switch leaves kept). A missing key or another tree / shape is a ValueError."""
    from .baselines.pipeline import load_any_weights

    params = dict(params)
    for key, folder in sorted(init_from.items()):
        if key not in params:
            raise ValueError(f"init_from: {key!r} is not a parameter subtree of this model (keys: {sorted(params)})")
        src, _ = load_any_weights(folder)
        if key not in src:
            raise ValueError(f"init_from: the weights in {folder} have no {key!r} subtree (keys: {sorted(src)})")
        try:
            params[key] = _warm_start(params[key], src[key], key)
        except ValueError as e:
            raise ValueError(f"init_from: {key!r} in {folder} has another structure or shapes than this model's "
                             f"({e})") from None
    return params


def train(config: TrainConfig, workdir, stages=None, resume: bool = False, progress: bool = True,
          stop_after: int | None = None, devices=None, cache_mb: float = 256.0):
    """Run the curriculum ``stages`` (in ``TRAIN_ORDER``) and write ``<workdir>/weights``. -> final params.

    stages: None = ``STAGE_ORDER`` for the main model; for a baseline config (and for
    ``STAGE_ORDER``, what ``imuhoi train --stage all`` passes) ``baselines.default_stages``.
    stop_after: stop (as if killed) after this many optimisation steps in total (tests of resume).
    devices: None (one device, or every device of a multi-process run), N or "all": data parallel
    over a mesh of that many devices (``distributed.make_mesh``); ``batch_size`` stays the global
    batch and must be divisible by the device count. The params are then returned as numpy.
    cache_mb: bound of the decoded-sequence cache of each split (the files are read on demand).
    """
    from tqdm.auto import tqdm

    from .checkpoint import save_weights
    from .dataset import Prefetcher, WindowSampler
    from .model import init_params

    mesh = D.make_mesh(devices)
    primary = D.is_primary()
    progress = progress and primary
    host = D.to_host if mesh is not None else np.asarray
    log = _log if primary else (lambda *a: None)
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    cfg_path = workdir / "config.json"
    if resume and cfg_path.exists():
        saved = json.loads(cfg_path.read_text())
        if saved != json.loads(json.dumps(config.to_dict())):
            raise CheckpointError(f"{cfg_path}: --resume with a different training config than the one the run started with")
    if primary:
        write_json_atomic(cfg_path, config.to_dict())
    mcfg = config.network_config()
    baseline = config.baseline is not None
    if baseline:
        from .baselines import pipeline as BP

        if stages is None or tuple(stages) == STAGE_ORDER:
            stages = BP.default_stages(mcfg, config.init_from)
        bad = [s for s in stages if s not in BP.stages_for(mcfg)]
        if bad:
            raise ValueError(f"stages {bad} do not apply to a {mcfg.variant} baseline (stages: {BP.stages_for(mcfg)})")
    elif stages is None:
        stages = STAGE_ORDER
    ddir, train_seqs, val_seqs = _load_data(config, workdir, progress, cache_mb)
    val_sampler = WindowSampler(val_seqs, min(config.batch_size, 8), config.window, seed=config.seed + 1,
                                keys=SAMPLER_KEYS, shuffle=False)  # fmt: skip
    n_val = min(config.val_batches, val_sampler.batches_per_epoch())
    val_batches = [_strip(val_sampler.next_batch()) for _ in range(n_val)]
    val_input, val_sharded = val_batches, False  # what val_fn reads
    if mesh is not None:
        D.check_batch(mesh, config.batch_size)
        vb = val_sampler.batch_size
        val_sharded = vb % mesh.devices.size == 0
        if val_sharded:
            lo, hi = D.local_rows(mesh, vb)
            val_input = [D.shard_batch(mesh, {k: v[lo:hi] for k, v in b.items()}, vb) for b in val_batches]
        else:
            val_input = [D.replicate(mesh, b) for b in val_batches]

    if baseline:
        params = BP.init_params(jax.random.PRNGKey(config.seed), mcfg)
    else:
        params = init_params(jax.random.PRNGKey(config.seed), mcfg)
    if config.init_from:
        params = _init_from(params, config.init_from)
    total_steps = 0
    done_stages = []
    for stage in TRAIN_ORDER:
        if stage not in stages or stage not in config.stages:  # a stage the config leaves out does not run
            continue
        n_steps = _stage_steps(config, stage)
        tx, step_fn, val_fn = _stage_fns(mcfg, json.dumps(config.to_dict(), sort_keys=True), stage, mesh, val_sharded)
        state = {"params": params, "opt_state": tx.init(params), "step": jnp.array(0, jnp.int32),
                 "rng": jax.random.key_data(jax.random.PRNGKey(config.seed * 1000 + _stage_seed_index(stage))),
                 "best_params": params, "best_val": jnp.array(np.inf, jnp.float32)}  # fmt: skip
        rows = None if mesh is None else D.local_rows(mesh, config.batch_size)
        sampler = WindowSampler(train_seqs, config.batch_size, config.window, seed=config.seed * 7919 + _stage_seed_index(stage),
                                keys=SAMPLER_KEYS, rows=rows)  # fmt: skip
        ck = TrainCheckpointer(workdir / "checkpoints" / stage)
        meta = {"done": False}
        if resume:
            abstract = jax.eval_shape(lambda: state)
            if mesh is not None:
                abstract = jax.tree.map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=D.replicated(mesh)), abstract)
            restored = ck.restore(abstract)
            if restored is not None:
                state, meta = restored
                sampler.load_state_dict(meta["sampler"])
                if primary:
                    _trim_log(workdir, stage, int(host(state["step"])))
        elif ck.latest_step() is not None:
            raise CheckpointError(f"{ck.directory} already holds checkpoints; pass resume=True (--resume) or use a new workdir")
        if mesh is not None:
            state = D.replicate(mesh, host(state))
            to_device = lambda b: D.shard_batch(mesh, _strip(b), config.batch_size)  # noqa: E731
        else:
            to_device = _strip
        start = int(host(state["step"]))
        if not meta.get("done", False) and start < n_steps:
            bar = tqdm(total=n_steps, initial=start, desc=f"stage {stage}", disable=not progress, dynamic_ncols=True)
            t0 = time.time()
            feed = Prefetcher(sampler, depth=2, transform=to_device)
            try:
                for i in range(start, n_steps):
                    batch, sampler_state = feed.next()
                    state, loss, terms = step_fn(state, batch)
                    total_steps += 1
                    bar.update(1)
                    s = i + 1
                    if s % config.log_every == 0 or s == n_steps:
                        loss_v = float(host(loss))
                        log(workdir, {"kind": "train", "stage": stage, "step": s, "loss": loss_v,
                                      "terms": {k: float(host(v)) for k, v in terms.items()},
                                      "time_s": round(time.time() - t0, 2)})  # fmt: skip
                        bar.set_postfix(loss=f"{loss_v:.4g}")
                    if s % config.val_every == 0 or s == n_steps:
                        vl = float(np.mean([val_fn(state["params"], b) for b in val_input]))
                        log(workdir, {"kind": "val", "stage": stage, "step": s, "loss": vl})
                        if vl < float(host(state["best_val"])):
                            best_val = jnp.array(vl, jnp.float32) if mesh is None else D.replicate(mesh, np.float32(vl))
                            state = dict(state, best_params=state["params"], best_val=best_val)
                    last = s == n_steps
                    if s % config.ckpt_every == 0 or last:
                        ck.save(s, state, {"sampler": sampler_state, "done": last, "stage": stage})
                    if stop_after is not None and total_steps >= stop_after:
                        bar.close()
                        ck.close()
                        return state["params"] if mesh is None else host(state["params"])
            finally:
                feed.close()
            bar.close()
            if primary:
                plot_losses(workdir, stage)
        ck.close()
        params = state["best_params"] if np.isfinite(float(host(state["best_val"]))) else state["params"]
        if mesh is not None:
            params = host(params)
        if stage == "1" and config.fit_temperature and getattr(mcfg, "model", mcfg).use_temperature and val_batches:
            params, t = _fit_contact_temperature(params, mcfg, config, val_batches)
            log(workdir, {"kind": "temperature", "stage": "1", "temperature": t})
        done_stages.append(stage)

    meta = {"model": (mcfg.model if baseline else mcfg).to_dict(), "train": config.to_dict(), "stages": done_stages,
            "dataset": str(ddir)}  # fmt: skip
    if baseline:
        meta["baseline"] = {k: v for k, v in mcfg.to_dict().items() if k != "model"}
    save_weights(workdir / "weights", params, meta)  # every process: orbax coordinates the save
    D.barrier("imuhoi-weights")
    return params
