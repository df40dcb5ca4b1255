"""What every baseline shares: the config, the backbone interface, the "*" object-velocity head,
a masked (bidirectional) LSTM, and the reduced-pose -> body and root-integration tails.

The backbone interface (DESIGN section 8): every backbone module ``dip``, ``transpose``, ``tip``,
``globalpose`` defines

    init_params(key, bcfg) -> dict                      # the "backbone" subtree
    apply(p, bcfg, x: inputs.Inputs, init: inputs.InitState, offline: bool = False) -> dict

and ``apply`` returns (one sequence, T frames; vmap for a batch) what Stage II gives Stage III and
the metrics:

    pose (T, 24, 3, 3) local rotations; global_rot (T, 24, 3, 3) world; joints_rel (T, 24, 3) FK
    joints with the pelvis at 0 (world orientation); root (T, 3) world;
    reduced_pose_6d (T, 10, 6) root-relative 6D of ``stage2.POSE_JOINTS`` (the pose loss);

plus whatever its own losses need (``root_vel`` / ``root_vel_local`` (T, 3), ``foot_contact_logits``
(T, 2), ``leaf_joints`` (T, 5, 3), ``all_joints`` (T, 23, 3), ``gravity`` (T, 3)). ``offline``
only matters for DIP (its bidirectional LSTM over the whole sequence instead of sliding windows).

The reduced pose is assembled into the full body exactly as Stage II does (``stage2.assemble_pose``:
the sensor joints take the IMU orientations, the leaf joints copy their parent), so every backbone
is scored on the same joints and the same kinematic tree as the main model.

"*" head (``obj_head_*``): an ``rnn_with_init`` on [body IMU features (54, pelvis-normalised),
object IMU features (9)] -> object world velocity (3, m/s), init vector = [S0 object velocity (3),
S0 hand-object vectors p_O - p_H^s (6)], integrated from the ground-truth initial object position:
p_O(t) = p_O(0) + sum_{s<=t} v(s) Δt (the same convention as Stage III's IMU-only head).
"""

from __future__ import annotations

import dataclasses
import json
from collections import namedtuple
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax.model import body, nn, stage2
from imuhoi_jax import geometry
from imuhoi_jax.model.pipeline import ModelConfig

KINDS = ("dip", "transpose", "tip", "globalpose")
VARIANTS = ("star", "plugin")
LABELS = {"dip": "DIP", "transpose": "TransPose", "tip": "TIP", "globalpose": "GlobalPose"}
# curriculum stages of the baselines -> the top-level keys they train (optim.make_optimizer)
STAGES = {"backbone": ("backbone",), "obj_head": ("obj_head",)}
STAR_HEAD = "star"  # the evaluation head name of a "*" model's object estimate
POSE_JOINTS = stage2.POSE_JOINTS  # (1, 2, 3, 6, 9, 12, 13, 14, 16, 17)
N_POSE = len(POSE_JOINTS)


@dataclasses.dataclass(frozen=True)
class BaselineConfig:
    """A baseline: which backbone, "*" or plug-in, and its sizes (all small defaults; the
    published sizes are in docs/baselines.md). Frozen and hashable: a static jit argument.

    backbone: one of ``KINDS``. variant: ``"star"`` (backbone + object-velocity head; params
    {"backbone", "obj_head"}) or ``"plugin"`` (backbone + the main model's Stage I and Stage III
    fusion; params {"backbone", "stage1", "stage3"}). model: the ``ModelConfig`` of Stage I / III
    (plug-in) and of fps / acc_scale (all variants).

    DIP: dip_hidden / dip_layers of the stacked bidirectional LSTM; evaluated on sliding windows of
    dip_past past and dip_future future frames (latency dip_future / fps). TransPose (tp_*) and
    GlobalPose (gp_*): hidden sizes of the cascaded rnn stages (leaf joints, all joints, pose) and
    the translation branches (contact, velocity), each an ``nn.rnn`` with tp_layers / gp_layers
    LSTM layers. TIP: tip_window past frames attended per layer, model width tip_dim, tip_heads,
    tip_layers, MLP width tip_mlp. "*" head: obj_hidden, obj_layers.
    """

    family: ClassVar[str] = "baseline"  # its model family (``imuhoi_jax.model.family``), not a field

    backbone: str = "transpose"
    variant: str = "star"
    model: ModelConfig = ModelConfig()
    # DIP
    dip_hidden: int = 128
    dip_layers: int = 2
    dip_past: int = 20
    dip_future: int = 5
    # TransPose
    tp_leaf_hidden: int = 128
    tp_all_hidden: int = 64
    tp_pose_hidden: int = 128
    tp_foot_hidden: int = 64
    tp_vel_hidden: int = 128
    tp_layers: int = 2
    # TIP
    tip_window: int = 40
    tip_dim: int = 64
    tip_heads: int = 4
    tip_layers: int = 2
    tip_mlp: int = 128
    # GlobalPose
    gp_leaf_hidden: int = 160
    gp_all_hidden: int = 96
    gp_pose_hidden: int = 160
    gp_contact_hidden: int = 64
    gp_vel_hidden: int = 160
    gp_layers: int = 2
    # "*" object head
    obj_hidden: int = 128
    obj_layers: int = 2

    def __post_init__(self):
        if isinstance(self.model, dict):
            object.__setattr__(self, "model", ModelConfig.from_dict(self.model))
        if not isinstance(self.model, ModelConfig):
            raise ValueError(f"BaselineConfig.model: expected a ModelConfig, found {self.model!r}")
        if self.backbone not in KINDS:
            raise ValueError(f"BaselineConfig.backbone: expected one of {KINDS}, found {self.backbone!r}")
        if self.variant not in VARIANTS:
            raise ValueError(f"BaselineConfig.variant: expected one of {VARIANTS}, found {self.variant!r}")
        for f in dataclasses.fields(self):
            if f.type != "int":
                continue
            v = getattr(self, f.name)
            if not isinstance(v, int) or isinstance(v, bool):
                raise ValueError(f"BaselineConfig.{f.name}: expected int, found {v!r}")
            lo = 0 if f.name in ("dip_past", "dip_future") else 1
            if v < lo:
                raise ValueError(f"BaselineConfig.{f.name}: expected an integer >= {lo}, found {v}")
        if self.tip_dim % self.tip_heads:
            raise ValueError(f"BaselineConfig.tip_dim ({self.tip_dim}) must be a multiple of tip_heads ({self.tip_heads})")

    # the frame rate and acceleration scale of the inputs come from the model config
    @property
    def fps(self) -> float:
        return self.model.fps

    @property
    def acc_scale(self) -> float:
        return self.model.acc_scale

    @property
    def name(self) -> str:
        """"DIP*", "TransPose + Fusion", ..."""
        return LABELS[self.backbone] + ("*" if self.variant == "star" else " + Fusion")

    @property
    def heads(self) -> tuple:
        """The evaluation heads this model has: ("star",) or the main model's three."""
        return (STAR_HEAD,) if self.variant == "star" else ("fusion", "fk_only", "imu_only")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["model"] = self.model.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "BaselineConfig":
        """Inverse of ``to_dict``; unknown keys are an error (ValueError naming them)."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"BaselineConfig: unknown key(s) {unknown}; known: {sorted(names)}")
        d = dict(d)
        if "model" in d and isinstance(d["model"], dict):
            d["model"] = ModelConfig.from_dict({**ModelConfig().to_dict(), **d["model"]})
        return cls(**d)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)


def is_baseline(cfg) -> bool:
    return isinstance(cfg, BaselineConfig)


# ----------------------------------------------------------------------------------- LSTMs
def lstm_layer_scan(lp, xs, mask=None, reverse: bool = False):
    """One LSTM layer (``nn.lstm_init`` layout, torch gates i, f, g, o) over xs (T, ..., in) from a
    zero state. mask (T, ...) bool: where False the state is carried unchanged and the output is 0
    (a masked prefix = starting later, a masked suffix = stopping earlier). reverse: run from the
    last frame to the first (outputs stay in input order). -> (T, ..., H)."""
    H = lp["w_hh"].shape[1]
    x_proj = xs @ lp["w_ih"].T + (lp["b_ih"] + lp["b_hh"])
    w_hh_t = lp["w_hh"].T
    z = jnp.zeros(xs.shape[1:-1] + (H,), xs.dtype)
    m = jnp.ones(xs.shape[:-1], bool) if mask is None else mask

    def step(carry, inp):
        h, c = carry
        xp, mt = inp
        i, f, g, o = jnp.split(xp + h @ w_hh_t, 4, axis=-1)
        c2 = jax.nn.sigmoid(f) * c + jax.nn.sigmoid(i) * jnp.tanh(g)
        h2 = jax.nn.sigmoid(o) * jnp.tanh(c2)
        mt = mt[..., None]
        h2, c2 = jnp.where(mt, h2, h), jnp.where(mt, c2, c)
        return (h2, c2), jnp.where(mt, h2, 0.0)

    _, ys = jax.lax.scan(step, (z, z), (x_proj, m), reverse=reverse)
    return ys


def bilstm_scan(p, xs, mask=None):
    """Stacked bidirectional LSTM ({"l0_fwd", "l0_bwd", "l1_fwd", ...}, ``HostInit.bilstm``; layer
    l > 0 reads [forward, backward] outputs of layer l - 1). xs (T, ..., in) -> (T, ..., 2 H): the
    forward direction sees frames <= t, the backward one frames >= t (both within ``mask``)."""
    n_layers = len(p) // 2
    for layer in range(n_layers):
        f = lstm_layer_scan(p[f"l{layer}_fwd"], xs, mask)
        b = lstm_layer_scan(p[f"l{layer}_bwd"], xs, mask, reverse=True)
        xs = jnp.concatenate([f, b], -1)
    return xs


# ----------------------------------------------------------------------------------- body tails
def pelvis_rot(x):
    """R_0 (T, 3, 3): the pelvis IMU orientation, the frame the backbones work in."""
    return x.imu_ori[..., 0, :, :]


def to_pelvis(x, v):
    """World vectors v (T, ..., 3) -> pelvis-IMU frame R_0ᵀ v."""
    R0 = pelvis_rot(x)
    return jnp.einsum("tji,t...j->t...i", R0, v)


def to_world(x, v):
    """Pelvis-frame vectors v (T, ..., 3) -> world R_0 v."""
    R0 = pelvis_rot(x)
    return jnp.einsum("tij,t...j->t...i", R0, v)


def body_from_reduced(r6d, x, offsets, root_frame=None) -> dict:
    """Reduced pose -> full body, as Stage II does (``stage2.assemble_pose``; IK; differentiable FK).

    r6d (T, 10, 6) root-relative 6D of ``POSE_JOINTS``; x: ``Inputs``; offsets (24, 3);
    root_frame (T, 3, 3): the pelvis orientation that carries the root-relative body to world
    (default: the pelvis IMU's R_0; GlobalPose passes its gravity-corrected one).
    -> dict reduced_pose_6d, global_rot (T, 24, 3, 3), pose (T, 24, 3, 3), joints_rel (T, 24, 3).
    """
    R0 = pelvis_rot(x)
    sensor_rel = jnp.swapaxes(R0, -1, -2)[..., None, :, :] @ x.imu_ori
    rel = stage2.assemble_pose(geometry.r6d_to_matrix(r6d), sensor_rel)
    frame = R0 if root_frame is None else root_frame
    global_rot = frame[..., None, :, :] @ rel
    pose = body.inverse_kinematics(global_rot)
    _, joints_rel = body.forward_kinematics(offsets, pose, jnp.zeros(pose.shape[:-3] + (3,), jnp.float32))
    return {"reduced_pose_6d": r6d, "global_rot": global_rot, "pose": pose, "joints_rel": joints_rel}


IDENTITY_6D = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0], np.float32)


def shift_to_rest(lin, n_rot: int, start: int = 0):
    """Add the identity 6D to ``n_rot`` consecutive 6D outputs (from ``start``) of a Linear's bias,
    so an untrained pose head outputs ~ the rest pose (as ``model.init_params`` does)."""
    b = lin["b"]
    return dict(lin, b=b.at[start : start + 6 * n_rot].add(jnp.tile(jnp.asarray(IDENTITY_6D), n_rot)))


_RootCfg = namedtuple("_RootCfg", "fps floor_constraint floor_y")


def integrate_root(bcfg, init, root_vel, joints_rel, floor: bool):
    """r(t) = r(t-1) + v(t) Δt from the S0 root (``stage2.integrate_root``), with Stage II's floor
    constraint (lowest ankle / foot joint at or above ``model.floor_y``) when ``floor``.
    root_vel (T, 3) world m/s; joints_rel (T, 24, 3). -> (T, 3)."""
    rc = _RootCfg(bcfg.fps, bool(floor), bcfg.model.floor_y)
    return stage2.integrate_root(rc, init.root, root_vel, joints_rel)


def fd_velocity(joints_rel, fps: float):
    """Backward-difference velocities (J(t) - J(t-1)) fps, 0 at t = 0. (T, ..., 3) -> (T, ..., 3)."""
    prev = jnp.concatenate([joints_rel[:1], joints_rel[:-1]], 0)
    return (joints_rel - prev) * fps


def stance_velocity(joints_rel, foot_prob, fps: float):
    """TransPose's stance-foot root velocity: minus the FK velocity of the more likely contacting
    foot (joints 10 / 11). joints_rel (T, 24, 3); foot_prob (T, 2). -> (T, 3) world m/s."""
    d = fd_velocity(joints_rel[:, body.FOOT_JOINTS, :], fps)
    left = foot_prob[:, 0] >= foot_prob[:, 1]
    return -jnp.where(left[:, None], d[:, 0], d[:, 1])


def transpose_root_velocity(foot_logits, v_local, joints_rel, x, fps: float):
    """TransPose's two-branch fusion: v = lerp(R_0 v_local, v_stance, w), w = (clip(max p, 0.5,
    0.9) - 0.5) / 0.4 (``stage2.foot_weight``), m/s. -> (v (T, 3), v_net (T, 3), v_stance (T, 3))."""
    prob = jax.nn.sigmoid(foot_logits)
    w = stage2.foot_weight(prob)
    v_net = to_world(x, v_local)
    v_st = stance_velocity(joints_rel, prob, fps)
    return v_net + w[:, None] * (v_st - v_net), v_net, v_st


# ----------------------------------------------------------------------------------- "*" head
OBJ_HEAD_IN = 54 + 9
OBJ_HEAD_INIT = 9


def obj_head_init(key, bcfg):
    """The "*" object-velocity head: rnn_with_init 63 -> 3 (H ``obj_hidden``, ``obj_layers``)."""
    return HostInit(key).rnn(OBJ_HEAD_IN, 3, bcfg.obj_hidden, bcfg.obj_layers, n_init=OBJ_HEAD_INIT)


def obj_head_apply(p, bcfg, x, init) -> dict:
    """-> {"obj_vel_star" (T, 3) m/s, "obj_pos_star" (T, 3)}: the velocity integrated from S0's
    object position, p(t) = p_O(0) + Σ_{s<=t} v(s) Δt. Causal."""
    wrists = init.joints[np.asarray(body.HAND_JOINTS), :]
    vec = jnp.concatenate([init.obj_vel, (init.obj_pos[None, :] - wrists).reshape(6)])
    state = nn.rnn_initial_state(p, vec)
    v, _ = nn.rnn_scan(p, jnp.concatenate([x.body, x.obj], -1), state)
    pos = init.obj_pos + jnp.cumsum(v / bcfg.fps, 0)
    return {"obj_vel_star": v, "obj_pos_star": pos}


# ----------------------------------------------------------------------------------- host init
class HostInit:
    """Parameter initialisation on the host (numpy), in ``nn``'s layouts and torch's
    distributions (U(-1/sqrt(fan), 1/sqrt(fan))): no jax compilation per leaf (``nn.rnn_init``'s
    many small draws take seconds to compile on 2 CPU cores). Deterministic in ``key``; under a
    trace (``jax.eval_shape``) it returns zeros of the right shapes."""

    def __init__(self, key):
        try:
            seed = np.asarray(jax.random.key_data(key)).astype(np.uint32).tolist()
            self.rng = np.random.default_rng(seed)
        except jax.errors.TracerArrayConversionError:  # under jax.eval_shape / jit: shapes only
            self.rng = None

    def _u(self, shape, bound):
        if self.rng is None:
            return jnp.zeros(shape, jnp.float32)
        return jnp.asarray(self.rng.uniform(-bound, bound, shape).astype(np.float32))

    def linear(self, n_in, n_out):
        b = 1.0 / np.sqrt(n_in)
        return {"w": self._u((n_out, n_in), b), "b": self._u((n_out,), b)}

    def lstm_layer(self, n_in, n_hidden):
        b = 1.0 / np.sqrt(n_hidden)
        return {"w_ih": self._u((4 * n_hidden, n_in), b), "w_hh": self._u((4 * n_hidden, n_hidden), b),
                "b_ih": self._u((4 * n_hidden,), b), "b_hh": self._u((4 * n_hidden,), b)}  # fmt: skip

    def lstm(self, n_in, n_hidden, n_layers):
        return {f"l{i}": self.lstm_layer(n_in if i == 0 else n_hidden, n_hidden) for i in range(n_layers)}

    def rnn(self, n_in, n_out, n_hidden, n_layers, n_init=None):
        """The tree of ``nn.rnn_init`` (``rnn`` / ``rnn_with_init``)."""
        p = {"linear1": self.linear(n_in, n_hidden), "lstm": self.lstm(n_hidden, n_hidden, n_layers),
             "linear2": self.linear(n_hidden, n_out)}  # fmt: skip
        if n_init is not None:
            p["init_net"] = {"l0": self.linear(n_init, n_hidden), "l1": self.linear(n_hidden, 2 * n_layers * n_hidden)}
        return p

    def bilstm(self, n_in, n_hidden, n_layers):
        """The tree of ``bilstm_init``."""
        out = {}
        for i in range(n_layers):
            d = n_in if i == 0 else 2 * n_hidden
            out[f"l{i}_fwd"] = self.lstm_layer(d, n_hidden)
            out[f"l{i}_bwd"] = self.lstm_layer(d, n_hidden)
        return out
