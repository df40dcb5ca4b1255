"""TIP* backbone (Jiang et al. 2022, "Transformer Inertial Poser"): a small causal transformer.

Structure: Linear(54 -> d) embedding, ``tip_layers`` pre-LayerNorm transformer blocks (multi-head
self-attention with ``tip_heads`` heads, MLP d -> ``tip_mlp`` -> d, GELU, residuals), a final
LayerNorm and Linear(d -> 10 x 6D + 3): the root-relative rotations of ``stage2.POSE_JOINTS``
(assembled as Stage II does) and the root velocity in the pelvis-IMU frame (m/s), rotated to world
with R_0 and integrated from S0 (no floor constraint).

Attention is causal and windowed: frame t attends to frames t - W + 1 .. t (W = ``tip_window``,
TIP's 40-frame window), with a learned per-head relative-position bias b_h[t - s] as the only
position signal. Approximations: TIP runs each 40-frame window as an independent sequence and
feeds back its previous outputs; here the blocks are stacked over the whole sequence with the same
window in every layer, so the receptive field is tip_layers x (W - 1) past frames (78 by
default); TIP's stationary-point (foot) outputs, its terrain estimation and its
optimisation-based post-processing are omitted.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax.model import nn
from imuhoi_jax.model.baselines import common as C

HAS_TRANSLATION = True  # learns its root translation


def _ln_init(d):
    return {"g": jnp.ones((d,), jnp.float32), "b": jnp.zeros((d,), jnp.float32)}


def layer_norm(p, x, eps=1e-5):
    mu = jnp.mean(x, -1, keepdims=True)
    var = jnp.mean((x - mu) ** 2, -1, keepdims=True)
    return (x - mu) * jax.lax.rsqrt(var + eps) * p["g"] + p["b"]


def init_params(key, bcfg):
    h = C.HostInit(key)
    d, m = bcfg.tip_dim, bcfg.tip_mlp
    out = h.linear(d, 6 * C.N_POSE + 3)
    out = C.shift_to_rest(out, C.N_POSE)
    return {
        "embed": h.linear(54, d),
        "rel_bias": jnp.zeros((bcfg.tip_heads, bcfg.tip_window), jnp.float32),
        "blocks": {f"b{i}": {"ln1": _ln_init(d), "qkv": h.linear(d, 3 * d), "proj": h.linear(d, d),
                             "ln2": _ln_init(d), "fc1": h.linear(d, m), "fc2": h.linear(m, d)}
                   for i in range(bcfg.tip_layers)},
        "ln_f": _ln_init(d),
        "out": out,
    }  # fmt: skip


def windowed_attention(q, k, v, bias, window: int):
    """Causal sliding-window attention. q, k, v (T, nh, dh); bias (nh, W) learned relative bias.
    Frame t attends to s = t - i, i = 0 .. W - 1, s >= 0. -> (T, nh, dh)."""
    T = q.shape[0]
    idx = np.arange(T)[:, None] - np.arange(window)[None, :]  # (T, W)
    valid = jnp.asarray(idx >= 0)
    idx = np.maximum(idx, 0)
    kw, vw = k[idx], v[idx]  # (T, W, nh, dh)
    s = jnp.einsum("thd,twhd->thw", q, kw) / np.sqrt(q.shape[-1]) + bias[None]
    s = jnp.where(valid[:, None, :], s, -1e9)
    a = jax.nn.softmax(s, -1)
    return jnp.einsum("thw,twhd->thd", a, vw)


def apply(p, bcfg, x, init, offline: bool = False) -> dict:
    """x: ``inputs.Inputs`` (T frames); init: ``InitState``. -> the backbone dict (common)."""
    T = x.body.shape[0]
    d, nh = bcfg.tip_dim, bcfg.tip_heads
    h = nn.linear(p["embed"], x.body)
    for i in range(bcfg.tip_layers):
        b = p["blocks"][f"b{i}"]
        q, k, v = jnp.split(nn.linear(b["qkv"], layer_norm(b["ln1"], h)), 3, -1)
        sh = lambda a: a.reshape(T, nh, d // nh)  # noqa: E731
        att = windowed_attention(sh(q), sh(k), sh(v), p["rel_bias"], bcfg.tip_window).reshape(T, d)
        h = h + nn.linear(b["proj"], att)
        h = h + nn.linear(b["fc2"], jax.nn.gelu(nn.linear(b["fc1"], layer_norm(b["ln2"], h))))
    o = nn.linear(p["out"], layer_norm(p["ln_f"], h))
    r6d, v_local = o[:, : 6 * C.N_POSE].reshape(T, C.N_POSE, 6), o[:, 6 * C.N_POSE :]
    out = C.body_from_reduced(r6d, x, init.offsets)
    vw = C.to_world(x, v_local)
    out.update(root_vel_local=v_local, root_vel=vw, root=C.integrate_root(bcfg, init, vw, out["joints_rel"], floor=False))
    return out
