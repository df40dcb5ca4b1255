"""The training config: ``TrainConfig`` (saved as ``config.json`` of a run) and ``StageConfig``.

``DEFAULT_WEIGHTS``: the loss weights of IMU-HOI's terms (a family's own terms add
``family.ModelFamily.extra_weights``). ``TRAIN_ORDER``: every stage name a config may set
(IMU-HOI's ``STAGE_ORDER`` and the baselines' backbone, obj_head; a run trains its family's
``stages(cfg)`` in that family's order); ``STAGE_SEEDS`` their fixed seed offsets.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from imuhoi_jax.model import family as F

STAGE_ORDER = ("1", "2", "3", "joint")
TRAIN_ORDER = ("1", "backbone", "obj_head", "2", "3", "joint")
# per-stage offsets of the sampler and RNG seeds (a run's data order depends on them)
STAGE_SEEDS = {"1": 0, "2": 1, "3": 2, "joint": 3, "backbone": 10, "obj_head": 11}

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
        if self.baseline is not None:
            if not isinstance(self.baseline, dict) or "model" in self.baseline:
                raise ValueError("TrainConfig.baseline: expected a dict of baselines.BaselineConfig fields "
                                 "without 'model' (the model overrides go in TrainConfig.model)")  # fmt: skip
            self.network_config()  # validates the fields (ValueError naming the key)
        extra = self.model_family().extra_weights
        unknown = set(self.weights) - set(DEFAULT_WEIGHTS) - set(extra)
        if unknown:
            known = sorted(set(DEFAULT_WEIGHTS) | set(extra))
            raise ValueError(f"TrainConfig.weights: unknown loss names {sorted(unknown)}; known: {known}")
        object.__setattr__(self, "weights", {**DEFAULT_WEIGHTS, **self.weights})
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
        from imuhoi_jax.model.pipeline import ModelConfig

        return ModelConfig.from_dict({**ModelConfig().to_dict(), **self.model})

    def network_meta(self) -> dict:
        """What the run trains in the saved-config layout (``family``): ``{"model": the model
        config}``, plus ``"baseline"`` (the family of that name) when set."""
        meta = {"model": self.model_config().to_dict()}
        if self.baseline is not None:
            meta["baseline"] = dict(self.baseline)
        return meta

    def model_family(self):
        """The ``family.ModelFamily`` this run trains."""
        return F.family_of_meta(self.network_meta())

    def network_config(self):
        """What the run trains: ``model_config()``, or the ``baselines.BaselineConfig`` (with that
        model config inside) when ``baseline`` is set: the family's config object."""
        return self.model_family().config_from_meta(self.network_meta())
