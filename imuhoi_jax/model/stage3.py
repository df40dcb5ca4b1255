"""Stage III: object translation by contact-gated FK-IMU fusion (paper Sec. "Stage III"; DESIGN 5).

- FK branch per hand s in {L, R} (rnn_with_init, init = the frame-0 hand-object offset
  d_s = R_O(0)ᵀ (p_O(0) - p_H^s(0)) in the object frame, paper Eq. 4): in = object 6D (6) +
  wrist position (3) + p_s (1) + object IMU (9) + that forearm IMU (9, world frame) + object
  velocity (3) + ΔR_O axis-angle (3) = 34 -> 4; u = normalise(out[:3]) (object frame),
  l = softplus(out[3]) + 1e-4, p_FK_s = p_H^s + R_O u l (paper Eq. 6). The wrist input is
  root-relative (p_H^s - p_root, world orientation) by default (``cfg.wrist_input``), so the
  network does not see absolute world positions; p_H^s in Eq. 6 is always the world wrist.
  R_O is the object IMU's orientation (the object frame is the IMU's frame).
- IMU branch (paper Eq. 7): p_IMU(t) = p̂_O(t-1) + v̂_O(t) Δt, on the *fused* output; p̂_O(-1) =
  p_O(0) of S0.
- gate (rnn_with_init, init = [d_L, d_R] (6)): in = contact probabilities (2) + object velocity
  (3) + object IMU (9) -> z (3); w = softmax((z + β log(π + 1e-6)) / τ) (paper Eq. 8, with
  1e-6 keeping log finite at π = 0); with ``cfg.gate_contact_cap`` each FK weight is then scaled
  by its hand's contact probability and the IMU branch takes the rest.
- fusion (paper Eq. 2 / 9): p̂_O(t) = Σ_k w_k p_k, k in (L, R, IMU), as one ``lax.scan`` whose
  carry is p̂_O(t-1).

Heads (``cfg.head``): ``"fusion"`` as above; ``"fk_only"``: the IMU branch is removed and the
gate renormalised over the two FK branches, w = [softmax(ℓ_L, ℓ_R), 0] with ℓ the logits of
Eq. 8; ``"imu_only"``: w = [0, 0, 1], i.e. the separate recurrence p(t) = p(t-1) + v̂_O(t) Δt
from p_O(0). Both alternatives are also always returned as ``obj_pos_fk_only`` and
``obj_pos_imu_only``, so one run serves all three evaluation heads.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from imuhoi_jax.model import body, nn, physics
from imuhoi_jax import geometry
from imuhoi_jax.model.nn import rnn_apply, rnn_group

HEADS = ("fusion", "fk_only", "imu_only")
BRANCHES = ("fk_left", "fk_right")


def init_params(key, cfg):
    k1, k2, k3 = jax.random.split(key, 3)
    return {
        "fk_left": nn.rnn_init(k1, 34, 4, cfg.fk_hidden, cfg.fk_layers, n_init=3),
        "fk_right": nn.rnn_init(k2, 34, 4, cfg.fk_hidden, cfg.fk_layers, n_init=3),
        "gate": nn.rnn_init(k3, 14 + (physics.N_CONTACT_FEATURES if cfg.phys_contact else 0), 3, cfg.gate_hidden,
                            cfg.gate_layers, n_init=6),
        **fixed_params(cfg),
    }


def fixed_params(cfg):
    """The non-random leaves: the gate's prior weight β and temperature τ (paper Eq. 8)."""
    return {"beta": jnp.asarray(cfg.beta, jnp.float32), "tau": jnp.asarray(cfg.tau, jnp.float32)}


def hand_object_offsets(init):
    """Paper Eq. (4) at frame 0: d_s = R_O(0)ᵀ (p_O(0) - p_H^s(0)). -> (2, 3) object frame."""
    wrists = init.joints[body.HAND_JOINTS, :]
    return (init.obj_pos[None, :] - wrists) @ init.obj_rot  # rows R_Oᵀ (p_O - p_H)


def initial_states(p, init):
    d = hand_object_offsets(init)
    return {
        "fk_left": nn.rnn_initial_state(p["fk_left"], d[0]),
        "fk_right": nn.rnn_initial_state(p["fk_right"], d[1]),
        "gate": nn.rnn_initial_state(p["gate"], d.reshape(6)),
    }


# ------------------------------------------------------------------------------ paper formulas
def fk_offset(out):
    """Network output (..., 4) -> (u (..., 3) unit, object frame; l (...,) > 0)."""
    return geometry.safe_normalize(out[..., :3]), jax.nn.softplus(out[..., 3]) + 1e-4


def fk_position(wrist, obj_rot, u, length):
    """Paper Eq. (6): p_FK = p_H + R_O u l. wrist (..., 3), obj_rot (..., 3, 3), u (..., 3),
    length (...,) -> (..., 3)."""
    return wrist + jnp.einsum("...ij,...j->...i", obj_rot, u * length[..., None])


def gate_logits(z, prior, beta, tau):
    """The logits of paper Eq. (8): (z + β log(π + 1e-6)) / τ. z, prior (..., 3) -> (..., 3)."""
    return (z + beta * jnp.log(prior + 1e-6)) / jnp.maximum(tau, 1e-3)


def gate_weights(z, prior, beta, tau, head: str = "fusion", cap=None):
    """Paper Eq. (8) with the head switch. cap (..., 2) or None: each FK branch's weight is at most
    its hand's contact probability (``cfg.gate_contact_cap``: w_s <- w_s p_s, the IMU branch takes
    the rest), so that a hand that holds nothing cannot pull the object. -> w (..., 3) over
    (L, R, IMU)."""
    logits = gate_logits(z, prior, beta, tau)
    if head == "fusion":
        w = jax.nn.softmax(logits, -1)
        if cap is None:
            return w
        fk = w[..., :2] * cap
        return jnp.concatenate([fk, 1.0 - jnp.sum(fk, -1, keepdims=True)], -1)
    if head == "fk_only":
        w2 = jax.nn.softmax(logits[..., :2], -1)
        return jnp.concatenate([w2, jnp.zeros_like(w2[..., :1])], -1)
    if head == "imu_only":
        return jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0], logits.dtype), logits.shape)
    raise ValueError(f"head: expected one of {HEADS}, found {head!r}")


def fuse_update(p_prev, w, p_left, p_right, obj_vel, dt: float):
    """One frame of the fusion: paper Eq. (7) then Eq. (9). p_prev (..., 3) = p̂_O(t-1);
    w (..., 3). -> (p̂_O(t), p_IMU(t))."""
    p_imu = p_prev + obj_vel * dt
    p = w[..., 0:1] * p_left + w[..., 1:2] * p_right + w[..., 2:3] * p_imu
    return p, p_imu


def fuse_sequence(p0, w, p_left, p_right, obj_vel, dt: float):
    """The fused recurrence over a sequence: one ``lax.scan`` with carry p̂_O(t-1).
    p0 (3,); w (T, 3); p_left, p_right, obj_vel (T, 3). -> (p̂_O (T, 3), p_IMU (T, 3))."""

    def body_fn(p_prev, xs):
        p, p_imu = fuse_update(p_prev, *xs, dt)
        return p, (p, p_imu)

    _, (p, p_imu) = jax.lax.scan(body_fn, p0, (w, p_left, p_right, obj_vel))
    return p, p_imu


# ------------------------------------------------------------------------------ apply
def heads_apply(p, cfg, x, s1, wrist_rel, wrist_world, states, step: bool, head: str, phys=None):
    """Everything of Stage III that does not depend on the fused output: the two FK branches
    and the gate. x: ``Inputs`` fields (sequence or frame); s1: the Stage I out dict;
    wrist_rel / wrist_world (..., 2, 3); phys: the ``physics`` cues (needed with
    ``cfg.phys_contact``: the gate reads ``physics.contact_features``; and ``cfg.phys_fk_offset``:
    each FK offset u l is the prior of the latched rigid-body lever arm, ``physics.lever_posterior``,
    so an observed hold places the object where the IMUs say and an unobserved one where the
    branch learned).

    -> (out, states): offset_dir (..., 2, 3), offset_len (..., 2), obj_pos_fk_left/right (..., 3),
    gate_logits (..., 3) (z, before the prior), gate_weights (..., 3), obj_pos_fk_only (..., 3).
    """
    wrist_in = wrist_rel if cfg.wrist_input == "root_relative" else wrist_world
    prob = s1["contact_prob"]
    ins = []
    for s in range(2):
        fa = x.body_world[..., 9 * (4 + s) : 9 * (5 + s)]
        ins.append(jnp.concatenate([x.obj[..., 3:9], wrist_in[..., s, :], prob[..., s : s + 1], x.obj, fa,
                                    s1["obj_vel"], x.obj_drot], -1))  # fmt: skip
    res = rnn_group([p[b] for b in BRANCHES], ins, [states[b] for b in BRANCHES], step, cfg.unroll,
                    cfg.fuse_heads if step else cfg.fuse_heads_offline, cfg.hoist_lstm_input)
    new = {b: r[1] for b, r in zip(BRANCHES, res)}
    us, ls, pos = [], [], []
    for s, (out, _) in enumerate(res):
        u, length = fk_offset(out)
        if cfg.phys_fk_offset:
            r = physics.lever_posterior(phys["lever_info"][..., s, :, :], phys["lever_arm"][..., s, :],
                                        u * length[..., None])
            length = geometry.safe_norm(r) + 1e-4
            u = r / length[..., None]
        us.append(u)
        ls.append(length)
        pos.append(fk_position(wrist_world[..., s, :], x.obj_ori, u, length))
    g_in = jnp.concatenate([prob, s1["obj_vel"], x.obj], -1)
    if cfg.phys_contact:
        g_in = jnp.concatenate([g_in, physics.contact_features(phys)], -1)
    z, new["gate"] = rnn_apply(p["gate"], g_in, states["gate"], step, cfg.unroll, cfg.hoist_lstm_input)
    w = gate_weights(z, s1["contact_prior"], p["beta"], p["tau"], head, prob if cfg.gate_contact_cap else None)
    w_fk = gate_weights(z, s1["contact_prior"], p["beta"], p["tau"], "fk_only")
    out = {
        "offset_dir": jnp.stack(us, -2), "offset_len": jnp.stack(ls, -1),
        "obj_pos_fk_left": pos[0], "obj_pos_fk_right": pos[1], "gate_logits": z, "gate_weights": w,
        "obj_pos_fk_only": w_fk[..., 0:1] * pos[0] + w_fk[..., 1:2] * pos[1],
    }  # fmt: skip
    return out, new
