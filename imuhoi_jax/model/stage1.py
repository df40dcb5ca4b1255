"""Stage I: contact and object velocity (paper Sec. "Stage I"; DESIGN section 5).

Heads (``nn`` rnn blocks; H / layers from ``ModelConfig``):
- ``hand_vel``: rnn_with_init, world-frame body features (54) -> left/right wrist world velocity
  (2 x 3, m/s); init = frame-0 wrist velocities (6).
- ``obj_vel``: rnn_with_init, object IMU (9) + ΔR_O axis-angle (3) -> object world velocity (3,
  m/s); init = frame-0 object velocity (3).
- ``contact``: rnn_with_init, both forearm IMUs (18, world frame) + object IMU (9) + predicted
  hand velocities (6) + predicted (gated) object velocity (3) -> logits [p_L, p_R] (+ the official
  third "object moving" logit when ``cfg.contact_moving_logit``); init = frame-0 hand-to-object
  vectors p_O - p_H^s (6, world).

Object-stationarity gate (differentiable; ``cfg.use_stationarity_gate``). Per frame a stillness
score s_t = σ(-k (|a_O| / a_0 + |ω_O| / ω_0 - 1)) from the object IMU's free-acceleration
magnitude |a_O| (m/s²) and rotation rate |ω_O| = |ΔR_O| fps (rad/s); the object counts as still
only when the last W frames were all still: g_t = 1 - Π_{i<W} s_{t-i} (frames before the first
count as still), so a one-frame lull inside a motion does not close the gate. g scales the
predicted velocity, v̂_O = g · v_raw, and multiplies the contact odds, logit = raw / T + log(g +
1e-6): a still object pushes p_L, p_R towards 0 and Stage III towards the IMU branch, which holds
the object in place. a_0, ω_0, k are learnable scalars of ``params["stage1"]["stationarity"]``.

Temperature (``cfg.use_temperature``): p = σ(raw / T + log g) with T = params["stage1"]
["temperature"] (1 at init; fitted on the validation split after training, losses.fit_temperature).

Contact prior (paper Eq. 3): π = [p_L, p_R, 1 - max(p_L, p_R)].
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from imuhoi_jax.model import body, nn, physics
from imuhoi_jax import geometry
from imuhoi_jax.model.nn import rnn_apply, rnn_group

HAND_JOINTS = body.HAND_JOINTS  # (20, 21): left, right wrist
FOREARM_FEATS = slice(4 * 9, 6 * 9)  # IMUs 4, 5 (left, right forearm) in the 54-vector


# ------------------------------------------------------------------------------ parameters
def n_contact_logits(cfg) -> int:
    return 3 if cfg.contact_moving_logit else 2


def n_contact_inputs(cfg) -> int:
    """36, plus the rigid-body cues of both hands (``physics.contact_features``) with ``cfg.phys_contact``."""
    return 36 + (physics.N_CONTACT_FEATURES if cfg.phys_contact else 0)


def init_params(key, cfg):
    k1, k2, k3 = jax.random.split(key, 3)
    return {
        "hand_vel": nn.rnn_init(k1, 54, 6, cfg.hand_vel_hidden, cfg.hand_vel_layers, n_init=6),
        "obj_vel": nn.rnn_init(k2, 12, 3, cfg.obj_vel_hidden, cfg.obj_vel_layers, n_init=3),
        "contact": nn.rnn_init(k3, n_contact_inputs(cfg), n_contact_logits(cfg), cfg.contact_hidden, cfg.contact_layers,
                               n_init=6),
        **fixed_params(cfg),
    }


def fixed_params(cfg):
    """The non-random leaves: contact temperature T and the stationarity-gate scalars; with
    ``cfg.phys_contact`` the weights (κ_hold, κ_which) of the direct physics term of the contact
    logits (``physics_logits``; zero at init: the head's own logits)."""
    extra = {"phys_weight": jnp.zeros((2,), jnp.float32)} if cfg.phys_contact else {}
    return {
        **extra,
        "temperature": jnp.asarray(1.0, jnp.float32),
        "stationarity": {
            "acc_threshold": jnp.asarray(cfg.stationarity_acc, jnp.float32),
            "gyro_threshold": jnp.asarray(cfg.stationarity_gyro, jnp.float32),
            "sharpness": jnp.asarray(cfg.stationarity_sharpness, jnp.float32),
        },
    }


def init_vectors(init):
    """rnn_with_init init vectors from S0 (an unbatched ``InitState``)."""
    wrists = init.joints[HAND_JOINTS, :]
    return {
        "hand_vel": init.joint_vel[HAND_JOINTS, :].reshape(6),
        "obj_vel": init.obj_vel,
        "contact": (init.obj_pos[None, :] - wrists).reshape(6),
    }


def initial_states(p, init):
    v = init_vectors(init)
    return {k: nn.rnn_initial_state(p[k], v[k]) for k in ("hand_vel", "obj_vel", "contact")}


# ------------------------------------------------------------------------------ stationarity
def stillness(p, cfg, obj_acc, obj_drot):
    """Per-frame stillness score s in (0, 1). obj_acc (..., 3) m/s², obj_drot (..., 3) rad."""
    sp = p["stationarity"]
    a0 = jnp.abs(sp["acc_threshold"]) + 1e-3
    w0 = jnp.abs(sp["gyro_threshold"]) + 1e-3
    x = geometry.safe_norm(obj_acc) / a0 + geometry.safe_norm(obj_drot) * cfg.fps / w0 - 1.0
    return jax.nn.sigmoid(-sp["sharpness"] * x)


def stationarity_sequence(s, window: int):
    """Moving gate g_t = 1 - Π_{i<W} s_{t-i} (s_{<0} = 1). s: (T,) -> (T,)."""
    prod = s
    for i in range(1, window):
        prod = prod * jnp.concatenate([jnp.ones((i,), s.dtype), s[:-i]])[: s.shape[0]]
    return 1.0 - prod


def stationarity_step(s, hist):
    """Streaming twin of ``stationarity_sequence``. s: (), hist: (W-1,) the previous scores, newest
    first. -> (g (), hist)."""
    g = 1.0 - s * jnp.prod(hist)
    if hist.shape[0]:
        hist = jnp.concatenate([s[None], hist[:-1]])
    return g, hist


def physics_logits(w, hold):
    """The direct physics term of the contact logits: κ_hold h_s + κ_which (h_s - h_other) from the
    rigid-body hold scores h (..., 2) (``physics``: which forearm the object moves with, whatever
    the grasp or the mount); w (2,) = (κ_hold, κ_which). -> (..., 2)."""
    return w[0] * hold + w[1] * (hold - hold[..., ::-1])


def contact_prior(prob):
    """Paper Eq. (3): π = [p_L, p_R, 1 - max(p_L, p_R)]. prob (..., 2) -> (..., 3)."""
    return jnp.concatenate([prob, 1.0 - jnp.max(prob, -1, keepdims=True)], -1)


# ------------------------------------------------------------------------------ apply
def apply(p, cfg, x, states, step: bool, still_hist=None, phys=None):
    """Stage I on a sequence (x fields (T, ...), ``step=False``) or one frame (``step=True``,
    ``still_hist`` (W-1,) required). x: ``inputs.Inputs`` (or a frame's worth of its fields).
    phys: the ``physics`` cues of the same frames (needed with ``cfg.phys_contact``: the contact
    head reads ``physics.contact_features`` as 10 more inputs, and its logits get
    ``physics_logits`` of the hold scores).

    -> (out dict, states, still_hist). out: hand_vel (..., 2, 3), obj_vel_raw / obj_vel (..., 3),
    stillness / stationarity (...,), contact_logits_raw (..., 2), moving_logit (...,) (zero when
    the third logit is off), contact_logits (..., 2) (after temperature and gate),
    contact_prob (..., 2), contact_prior (..., 3).
    """
    fuse, unroll, hoist = (cfg.fuse_heads if step else cfg.fuse_heads_offline), cfg.unroll, cfg.hoist_lstm_input
    (hv, st_h), (ov, st_o) = rnn_group(
        [p["hand_vel"], p["obj_vel"]],
        [x.body_world, jnp.concatenate([x.obj, x.obj_drot], -1)],
        [states["hand_vel"], states["obj_vel"]], step, unroll, fuse, hoist,
    )  # fmt: skip
    s = stillness(p, cfg, x.obj_acc, x.obj_drot)
    if cfg.use_stationarity_gate:
        if step:
            g, still_hist = stationarity_step(s, still_hist)
        else:
            g = stationarity_sequence(s, cfg.stationarity_window)
    else:
        g = jnp.ones_like(s)
    obj_vel = ov * g[..., None]
    hand_vel = hv.reshape(*hv.shape[:-1], 2, 3)
    c_in = jnp.concatenate([x.body_world[..., FOREARM_FEATS], x.obj, hv, obj_vel], -1)
    if cfg.phys_contact:
        c_in = jnp.concatenate([c_in, physics.contact_features(phys)], -1)
    logits, st_c = rnn_apply(p["contact"], c_in, states["contact"], step, unroll, hoist)
    raw = logits[..., :2]
    if cfg.phys_contact:
        raw = raw + physics_logits(p["phys_weight"], phys["hold"])
    moving = logits[..., 2] if cfg.contact_moving_logit else jnp.zeros_like(raw[..., 0])
    eff = raw / jnp.maximum(p["temperature"], 1e-3) if cfg.use_temperature else raw
    if cfg.use_stationarity_gate:
        eff = eff + jnp.log(g + 1e-6)[..., None]
    prob = jax.nn.sigmoid(eff)
    out = {
        "hand_vel": hand_vel, "obj_vel_raw": ov, "obj_vel": obj_vel, "stillness": s, "stationarity": g,
        "contact_logits_raw": raw, "moving_logit": moving, "contact_logits": eff,
        "contact_prob": prob, "contact_prior": contact_prior(prob),
    }  # fmt: skip
    return out, {"hand_vel": st_h, "obj_vel": st_o, "contact": st_c}, still_hist
