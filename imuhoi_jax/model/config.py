"""What an IMU-HOI model is: its configuration (``ModelConfig``: sizes and switches, JSON round
trip), its random parameters (``init_params``) and the XLA:CPU options its programs compile with
(``compiler_options``). ``imuhoi_jax.model.pipeline``, which runs it, re-exports all of these.
"""

from __future__ import annotations

import dataclasses
import functools
import json

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax.model import stage1, stage2, stage3

HEADS = stage3.HEADS

# XLA:CPU options for the model's programs (``compiler_options``; measured, experiments/results/
# bench_model.md): dots through the YNNPACK library (faster recurrent matmuls) and the fast-compile
# pass preset (shorter first compile, same speed). Outputs move by < 1e-6.
XLA_CPU_OPTIONS = {
    "xla_cpu_experimental_ynn_fusion_type": "LIBRARY_FUSION_TYPE_DOT",
    "xla_cpu_opt_preset": "CPU_OPT_PRESET_FAST_COMPILE",
}


def compiler_options() -> dict:
    """``XLA_CPU_OPTIONS`` when JAX runs on the CPU, none elsewhere; pass to ``jax.jit(...,
    compiler_options=...)`` or ``.lower(...).compile(compiler_options=...)``."""
    return dict(XLA_CPU_OPTIONS) if jax.default_backend() == "cpu" else {}


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Sizes and switches. Defaults: DESIGN section 5 / the official code.

    acc_scale: accelerations are divided by this before entering any network (official: 30 m/s²,
    bringing them to the range of the 6D features). fps: the model's frame rate (Δt = 1 / fps).
    Switches (ablations): contact_moving_logit (the official third contact logit, supervisable
    with ``obj_moving``), use_stationarity_gate, use_temperature (T in params["stage1"]
    ["temperature"], 1 until fitted on validation), floor_constraint / floor_y, stance_foot_vel (the
    stance-foot velocity adds the legs SubPoser's world velocity of that foot, so a rolling or
    sliding stance foot is no longer read as standing still; stage2.translation_apply), learn_beta_tau (a
    flag for the trainer: β, τ always carry gradients, training updates them only when set).
    head: "fusion" | "fk_only" | "imu_only" (what ``obj_pos`` is). wrist_input: "root_relative"
    (default) | "world", the FK branches' wrist-position input. Performance only (same numbers):
    fuse_heads / fuse_heads_offline (in ``step`` / in ``run``: equal-size independent LSTMs of one
    stage as one vmapped, batched-matmul recurrence; measured faster for streaming, slower or
    equal offline, see docs/model.md), unroll (lax.scan unroll of every LSTM layer),
    hoist_lstm_input (in ``run``: each LSTM layer's input projection as one matmul over the whole
    sequence before its scan, True, fastest at B <= 8; False: all layers of an LSTM in one scan
    with one [x, h] matmul per layer and step, faster for large batches: ``jit_run`` uses it for
    the batches it splits over CPU devices; ``nn.lstm_scan``).
    """

    fps: float = 30.0
    acc_scale: float = 30.0
    # Stage I
    hand_vel_hidden: int = 128
    hand_vel_layers: int = 2
    obj_vel_hidden: int = 128
    obj_vel_layers: int = 2
    contact_hidden: int = 64
    contact_layers: int = 1
    contact_moving_logit: bool = True
    use_temperature: bool = True
    use_stationarity_gate: bool = True
    stationarity_window: int = 8  # frames
    stationarity_acc: float = 0.5  # m/s², initial a_0
    stationarity_gyro: float = 0.5  # rad/s, initial ω_0
    stationarity_sharpness: float = 8.0  # initial k
    # Stage II
    context_dim: int = 6
    global_hidden: int = 36
    global_layers: int = 1
    poser_hidden: int = 200
    poser_layers: int = 2
    foot_hidden: int = 64
    foot_layers: int = 2
    trunk_hidden: int = 128
    trunk_layers: int = 2
    floor_constraint: bool = True
    floor_y: float = 0.0
    # Stage II: the stance branch adds the stance foot's own predicted world velocity (stage2.translation_apply)
    stance_foot_vel: bool = False
    # Stage III
    fk_hidden: int = 128
    fk_layers: int = 2
    gate_hidden: int = 64
    gate_layers: int = 1
    beta: float = 5.0
    tau: float = 5.0
    learn_beta_tau: bool = False
    wrist_input: str = "root_relative"
    # Stage III: an FK branch's gate weight is at most its hand's contact probability (stage3.gate_weights)
    gate_contact_cap: bool = False
    # physics cues (``physics``; always computed and returned as ``phys_*``), used by the model when set:
    # the contact head and the gate read the rigid-body cues of both hands (10 more inputs each)
    phys_contact: bool = False
    # the FK offsets are the prior of the latched rigid-body lever arm (stage3.heads_apply)
    phys_fk_offset: bool = False
    # the root's horizontal mean velocity moves towards the inertial stride's by a learned λ
    # (stage2.inertial_blend)
    phys_root: bool = False
    head: str = "fusion"
    # performance
    fuse_heads: bool = True  # in step (streaming)
    fuse_heads_offline: bool = False  # in run
    unroll: int = 1
    hoist_lstm_input: bool = True  # in run; jit_run turns it off for the batches it splits over devices

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            want = {"int": int, "float": (int, float), "bool": bool, "str": str}[f.type]
            if not isinstance(v, want) or (f.type in ("int", "float") and isinstance(v, bool)):
                raise ValueError(f"ModelConfig.{f.name}: expected {f.type}, found {v!r}")
            if f.type == "int" and v < 1:
                raise ValueError(f"ModelConfig.{f.name}: expected an integer >= 1, found {v}")
        for name in ("fps", "acc_scale", "tau"):
            if getattr(self, name) <= 0:
                raise ValueError(f"ModelConfig.{name}: expected > 0, found {getattr(self, name)}")
        if self.head not in HEADS:
            raise ValueError(f"ModelConfig.head: expected one of {HEADS}, found {self.head!r}")
        if self.wrist_input not in ("root_relative", "world"):
            raise ValueError(f"ModelConfig.wrist_input: expected 'root_relative' or 'world', found {self.wrist_input!r}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        """Inverse of ``to_dict``; unknown keys are an error (ValueError naming them)."""
        names = {f.name: f.type for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ValueError(f"ModelConfig: unknown key(s) {unknown}; known: {sorted(names)}")
        kw = {k: float(v) if names[k] == "float" and isinstance(v, int) and not isinstance(v, bool) else v
              for k, v in d.items()}  # fmt: skip
        return cls(**kw)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "ModelConfig":
        d = json.loads(text)
        return cls.from_dict(d.get("model", d))


def _structure(key, cfg):
    k1, k2, k3 = jax.random.split(key, 3)
    return {"stage1": stage1.init_params(k1, cfg), "stage2": stage2.init_params(k2, cfg),
            "stage3": stage3.init_params(k3, cfg)}  # fmt: skip


def _init_bounds(tree):
    """The torch init bound of every random leaf; None for fixed leaves (β, τ, T, thresholds, bias)."""
    if isinstance(tree, dict):
        if set(tree) == {"w", "b"}:  # Linear: U(-1/sqrt(in), 1/sqrt(in))
            b = 1.0 / float(tree["w"].shape[1]) ** 0.5
            return {"w": b, "b": b}
        if set(tree) == {"w_ih", "w_hh", "b_ih", "b_hh"}:  # LSTM layer: U(-1/sqrt(H), 1/sqrt(H))
            return dict.fromkeys(tree, 1.0 / float(tree["w_hh"].shape[1]) ** 0.5)
        return {k: _init_bounds(v) for k, v in tree.items()}
    return None


@functools.partial(jax.jit, static_argnums=1)
def _uniform(key, n: int):
    return jax.random.uniform(key, (n,), jnp.float32, -1.0, 1.0)


def init_params(key, cfg: ModelConfig):
    """Random parameters. -> {"stage1": ..., "stage2": ..., "stage3": {..., "beta", "tau"}}, a dict
    pytree of float32 arrays (string keys only; orbax-friendly).

    The tree is the one the stages build with ``nn.rnn_init`` (torch layout); its random leaves
    take the same distributions (torch's U(-1/sqrt(fan), 1/sqrt(fan))) but are cut from ONE flat
    uniform draw, on the host: ``nn.rnn_init``'s ~300 separate draws took 10-50 s to compile or
    dispatch on 2 CPU cores, this takes well under a second. Deterministic in ``key``; also
    traceable (jit / eval_shape). Fixed leaves (β, τ, the contact temperature, the stationarity
    scalars, the stance bias) take their config values. The pose heads' output bias adds the
    identity 6D (the untrained poser outputs ~ the rest pose).
    """
    shapes = jax.eval_shape(lambda k: _structure(k, cfg), key)
    fixed = {"stage1": stage1.fixed_params(cfg), "stage2": stage2.fixed_params(cfg), "stage3": stage3.fixed_params(cfg)}
    paths_leaves, treedef = jax.tree_util.tree_flatten_with_path(shapes)
    bounds = treedef.flatten_up_to(_init_bounds(shapes))
    n = sum(int(np.prod(a.shape)) for (_, a), b in zip(paths_leaves, bounds) if b is not None)
    flat = _uniform(key, n)
    try:
        flat, xp = np.asarray(flat), np  # concrete key: cut on the host (no compilation per leaf)
    except jax.errors.TracerArrayConversionError:
        xp = jnp
    out, off = [], 0
    for (path, a), b in zip(paths_leaves, bounds):
        if b is None:
            v = fixed
            for k in path:
                v = v[k.key]
            out.append(v)
        else:
            size = int(np.prod(a.shape))
            out.append(jnp.asarray(flat[off : off + size].reshape(a.shape) * xp.float32(b)))
            off += size
    params = jax.tree.unflatten(treedef, out)
    # the pose heads start at the rest pose: their output bias is shifted by the identity 6D, so
    # an untrained poser outputs well-conditioned rotations (Gram-Schmidt of ~unit columns)
    for name, _, _, pj in stage2.PARTS:
        lin = params["stage2"][f"{name}_pose"]["linear2"]
        lin["b"] = lin["b"] + jnp.tile(jnp.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0], jnp.float32), len(pj))
    return params
