"""Pure-functional layers: Linear, a stacked LSTM in torch's layout and gate order (i, f, g, o),
and the two recurrent blocks of DESIGN section 5:

- ``rnn``: Linear(in -> H) -> ReLU -> LSTM(H, H, L) -> Linear(H -> out)
- ``rnn_with_init``: the same, with (h0, c0) of every layer predicted from an init vector by
  Linear(n_init -> H) -> ReLU -> Linear(H -> 2 L H).

Parameters are plain dicts of arrays, weights stored like torch (``w: (out, in)``) so they can be
copied to and from ``torch.nn.LSTM`` / ``torch.nn.Linear`` one to one. Every apply function
broadcasts over leading batch axes. A sequence is time-major: ``xs: (T, ..., in)``.

The scan runs layer by layer: layer l's input projection ``x @ w_ih.T + b`` is computed for all
T frames at once (one big matmul outside the scan) and only ``h @ w_hh.T`` stays inside. A stacked
causal LSTM computed layer-wise equals the frame-wise interleaving exactly, so ``lstm_scan`` and a
loop over ``lstm_step`` agree to float tolerance.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np


# ----------------------------------------------------------------------------------- Linear
def linear_init(key, n_in: int, n_out: int):
    """torch.nn.Linear init: U(-1/sqrt(n_in), 1/sqrt(n_in)). -> {"w": (out, in), "b": (out,)}."""
    kw, kb = jax.random.split(key)
    bound = 1.0 / jnp.sqrt(n_in)
    return {
        "w": jax.random.uniform(kw, (n_out, n_in), jnp.float32, -bound, bound),
        "b": jax.random.uniform(kb, (n_out,), jnp.float32, -bound, bound),
    }


def linear(p, x):
    """x: (..., in) -> (..., out)."""
    return x @ p["w"].T + p["b"]


def mlp_init(key, sizes):
    keys = jax.random.split(key, len(sizes) - 1)
    return {f"l{i}": linear_init(k, a, b) for i, (k, a, b) in enumerate(zip(keys, sizes[:-1], sizes[1:]))}


def mlp(p, x):
    """ReLU between layers, none after the last."""
    n = len(p)
    for i in range(n):
        x = linear(p[f"l{i}"], x)
        if i < n - 1:
            x = jax.nn.relu(x)
    return x


# ------------------------------------------------------------------------------------- LSTM
def lstm_init(key, n_in: int, n_hidden: int, n_layers: int):
    """torch.nn.LSTM init, all four tensors per layer ~ U(-1/sqrt(H), 1/sqrt(H)).

    -> {"l0": {"w_ih": (4H, in), "w_hh": (4H, H), "b_ih": (4H,), "b_hh": (4H,)}, "l1": ...}
    """
    bound = 1.0 / jnp.sqrt(n_hidden)
    out = {}
    for layer, k in enumerate(jax.random.split(key, n_layers)):
        k1, k2, k3, k4 = jax.random.split(k, 4)
        d = n_in if layer == 0 else n_hidden
        u = lambda kk, shape: jax.random.uniform(kk, shape, jnp.float32, -bound, bound)
        out[f"l{layer}"] = {
            "w_ih": u(k1, (4 * n_hidden, d)),
            "w_hh": u(k2, (4 * n_hidden, n_hidden)),
            "b_ih": u(k3, (4 * n_hidden,)),
            "b_hh": u(k4, (4 * n_hidden,)),
        }
    return out


def lstm_sizes(p):
    """(n_layers, n_hidden) of an LSTM parameter dict."""
    return len(p), p["l0"]["w_hh"].shape[1]


def lstm_zero_state(p, batch_shape=()):
    """(h, c), each (L, *batch_shape, H) of zeros."""
    n_layers, n_hidden = lstm_sizes(p)
    z = jnp.zeros((n_layers, *batch_shape, n_hidden), jnp.float32)
    return z, z


def _gate_scale(n_hidden: int):
    """(4H,) 1/2 for the sigmoid gates i, f, o and 1 for the cell input g (a host constant)."""
    half = np.full(n_hidden, 0.5, np.float32)
    return np.concatenate([half, half, np.ones(n_hidden, np.float32), half])


@jax.custom_jvp
def _gates_to_state(gates, c):
    """gates (..., 4H) in torch order (i, f, g, o), c (..., H) -> (h, c).

    σ(x) = (1 + tanh(x / 2)) / 2, so all four gates are ONE tanh over the contiguous 4H vector
    (and one more for the cell): XLA:CPU ran the four separate sigmoid / tanh slices 2.5x slower
    per step (experiments/results/bench_model.md). Equal to ``_gates_to_state_ref`` to ~1e-7.
    Differentiated (training), it is ``_gates_to_state_ref`` (its jvp): that backward pass
    measured faster than the one-tanh form's.
    """
    h, c, _, _ = _one_tanh_cell(gates, c)
    return h, c


def _one_tanh_cell(gates, c):
    """``_gates_to_state`` with its intermediates: -> (h, c, the gate tanh values t (..., 4H), tanh(c))."""
    t = jnp.tanh(gates * _gate_scale(c.shape[-1]))
    i, f, g, o = jnp.split(t, 4, axis=-1)
    c = (0.5 * f + 0.5) * c + (0.5 * i + 0.5) * g
    tc = jnp.tanh(c)
    return (0.5 * o + 0.5) * tc, c, t, tc


def _gates_to_state_ref(gates, c):
    """The textbook form of ``_gates_to_state`` (the reference in tests/test_nn.py)."""
    i, f, g, o = jnp.split(gates, 4, axis=-1)  # torch order
    c = jax.nn.sigmoid(f) * c + jax.nn.sigmoid(i) * jnp.tanh(g)
    h = jax.nn.sigmoid(o) * jnp.tanh(c)
    return h, c


@_gates_to_state.defjvp
def _gates_to_state_jvp(primals, tangents):
    return jax.jvp(_gates_to_state_ref, primals, tangents)


def lstm_cell(layer_p, x, h, c):
    """One LSTM cell step. x: (..., in), h, c: (..., H) -> (h, c)."""
    gates = x @ layer_p["w_ih"].T + layer_p["b_ih"] + h @ layer_p["w_hh"].T + layer_p["b_hh"]
    return _gates_to_state(gates, c)


def lstm_step(p, x, state):
    """One frame through all layers. x: (..., in); state (h, c) each (L, ..., H) -> (y (..., H), state)."""
    h0, c0 = state
    hs, cs = [], []
    for layer in range(len(p)):
        h, c = lstm_cell(p[f"l{layer}"], x, h0[layer], c0[layer])
        hs.append(h)
        cs.append(c)
        x = h
    return x, (jnp.stack(hs), jnp.stack(cs))


def _recurrence_scan(x_proj, w_hh_t, h0, c0, unroll: int, save: bool):
    """The forward recurrence of ``lstm_recurrence``. -> ((h(T-1), c(T-1)), hs (T, ..., H)) and,
    with ``save`` (for its tangent), cs (T, ..., H), the gate tanh values ts (T, ..., 4H) and
    tanh(cs) (T, ..., H)."""

    def body(carry, xp):
        h, c, t, tc = _one_tanh_cell(xp + carry[0] @ w_hh_t, carry[1])
        return (h, c), (h, c, t, tc) if save else (h,)

    last, out = jax.lax.scan(body, (h0, c0), x_proj, unroll=unroll)
    return last, *out


@functools.partial(jax.custom_jvp, nondiff_argnums=(4,))
def lstm_recurrence(x_proj, w_hh_t, h0, c0, unroll: int = 1):
    """One LSTM layer's recurrence over a sequence, its input projection already applied:
    gates(t) = x_proj(t) + h(t-1) @ w_hh_t. x_proj (T, ..., 4H), w_hh_t (H, 4H), h0, c0 (..., H)
    -> (hs (T, ..., H), h(T-1), c(T-1)).

    Its tangent (``_lstm_recurrence_jvp``) takes the weight's term h(t-1) @ dW out of the scan,
    as one matmul over all T frames: reverse mode then computes the weight gradient as one
    (H, T B) x (T B, 4H) matmul instead of T rank-B updates inside the backward scan.
    """
    (h, c), hs = _recurrence_scan(x_proj, w_hh_t, h0, c0, unroll, save=False)
    return hs, h, c


@lstm_recurrence.defjvp
def _lstm_recurrence_jvp(unroll, primals, tangents):
    x_proj, w_hh_t, h0, c0 = primals
    dx, dw, dh0, dc0 = tangents
    (h, c), hs, cs, ts, tcs = _recurrence_scan(x_proj, w_hh_t, h0, c0, unroll, save=True)
    h_prev = jnp.concatenate([h0[None], hs[:-1]], 0)
    c_prev = jnp.concatenate([c0[None], cs[:-1]], 0)
    dx = dx + h_prev @ dw
    ti, tf, tg, to = jnp.split(ts, 4, axis=-1)
    i, f, o = 0.5 * ti + 0.5, 0.5 * tf + 0.5, 0.5 * to + 0.5
    # d(gate)/d(pre-activation) times the factor it enters the cell with: sigmoid' = 0.25 (1 - t²)
    # for i, f, o (σ(x) = (1 + tanh(x / 2)) / 2), tanh' = 1 - t² for g
    coef = jnp.concatenate([0.25 * (1 - ti * ti) * tg, 0.25 * (1 - tf * tf) * c_prev, (1 - tg * tg) * i,
                            0.25 * (1 - to * to) * tcs], -1)  # fmt: skip
    dh_dc = o * (1 - tcs * tcs)

    def body(carry, xs):
        dh, dc = carry
        dx_t, coef_t, f_t, dh_dc_t = xs
        a_i, a_f, a_g, a_o = jnp.split((dx_t + dh @ w_hh_t) * coef_t, 4, axis=-1)
        dc = f_t * dc + a_i + a_f + a_g
        dh = a_o + dh_dc_t * dc
        return (dh, dc), dh

    (dh, dc), dhs = jax.lax.scan(body, (dh0, dc0), (dx, coef, f, dh_dc), unroll=unroll)
    return (hs, h, c), (dhs, dh, dc)


def lstm_scan(p, xs, state, unroll: int = 1, hoist: bool = True):
    """A whole sequence. xs: (T, ..., in); state (h, c) each (L, ..., H) -> (ys (T, ..., H), state).

    hoist (default): one scan per layer, its input projection one matmul over all T frames before
    the scan. ``hoist=False``: ONE scan over all layers, each layer one matmul per step,
    [x, h] @ [W_ih; W_hh]ᵀ (in + H, 4H): faster for large batches (the hoisted (T B, 4H)
    projections are written to and re-read from memory), slower at B = 1. Same numbers to ~1e-7.
    """
    if not hoist:
        return _lstm_scan_fused_layers(p, xs, state, unroll)
    h0, c0 = state
    hs, cs = [], []
    for layer in range(len(p)):
        lp = p[f"l{layer}"]
        x_proj = xs @ lp["w_ih"].T + (lp["b_ih"] + lp["b_hh"])  # hoisted out of the scan
        xs, h, c = lstm_recurrence(x_proj, lp["w_hh"].T, h0[layer], c0[layer], unroll)
        hs.append(h)
        cs.append(c)
    return xs, (jnp.stack(hs), jnp.stack(cs))


def _lstm_scan_fused_layers(p, xs, state, unroll: int = 1):
    """``lstm_scan(..., hoist=False)``: all layers in one scan, one (in + H, 4H) matmul per layer
    and step (the weight concatenation is outside the scan)."""
    h0, c0 = state
    n_layers = len(p)
    w = [jnp.concatenate([p[f"l{i}"]["w_ih"], p[f"l{i}"]["w_hh"]], 1).T for i in range(n_layers)]
    b = [p[f"l{i}"]["b_ih"] + p[f"l{i}"]["b_hh"] for i in range(n_layers)]

    def body(carry, x):
        hs, cs = [], []
        for i, (h, c) in enumerate(zip(*carry)):
            h, c = _gates_to_state(jnp.concatenate([x, h], -1) @ w[i] + b[i], c)
            hs.append(h)
            cs.append(c)
            x = h
        return (hs, cs), x

    carry = ([h0[i] for i in range(n_layers)], [c0[i] for i in range(n_layers)])
    (hs, cs), ys = jax.lax.scan(body, carry, xs, unroll=unroll)
    return ys, (jnp.stack(hs), jnp.stack(cs))


# ------------------------------------------------------------------------- rnn blocks (DESIGN 5)
def rnn_init(key, n_in: int, n_out: int, n_hidden: int, n_layers: int, n_init: int | None = None):
    """Parameters of ``rnn`` (n_init None) or ``rnn_with_init`` (n_init = size of the init vector)."""
    k1, k2, k3, k4 = jax.random.split(key, 4)
    p = {
        "linear1": linear_init(k1, n_in, n_hidden),
        "lstm": lstm_init(k2, n_hidden, n_hidden, n_layers),
        "linear2": linear_init(k3, n_hidden, n_out),
    }
    if n_init is not None:
        p["init_net"] = mlp_init(k4, (n_init, n_hidden, 2 * n_layers * n_hidden))
    return p


def rnn_initial_state(p, init=None, batch_shape=()):
    """(h0, c0) each (L, *batch, H): zeros for ``rnn``, ``init_net(init)`` for ``rnn_with_init``.

    init: (*batch, n_init) or None.
    """
    n_layers, n_hidden = lstm_sizes(p["lstm"])
    if "init_net" not in p:
        return lstm_zero_state(p["lstm"], batch_shape)
    if init is None:
        raise ValueError("rnn_with_init needs an init vector")
    hc = mlp(p["init_net"], init)  # (*batch, 2 L H)
    hc = hc.reshape(*hc.shape[:-1], 2, n_layers, n_hidden)
    hc = jnp.moveaxis(hc, (-3, -2), (0, 1))  # (2, L, *batch, H)
    return hc[0], hc[1]


def rnn_scan(p, xs, state, unroll: int = 1, hoist: bool = True):
    """xs: (T, ..., in) -> (ys (T, ..., out), state). hoist: see ``lstm_scan``."""
    z = jax.nn.relu(linear(p["linear1"], xs))
    z, state = lstm_scan(p["lstm"], z, state, unroll=unroll, hoist=hoist)
    return linear(p["linear2"], z), state


def rnn_step(p, x, state):
    """x: (..., in) -> (y (..., out), state)."""
    z = jax.nn.relu(linear(p["linear1"], x))
    z, state = lstm_step(p["lstm"], z, state)
    return linear(p["linear2"], z), state


# ------------------------------------------------------- rnn blocks over a sequence or one frame (all stages)
def rnn_apply(p, x, state, step: bool, unroll: int = 1, hoist: bool = True):
    """One rnn block over a sequence (``step=False``: x (T, ..., in), ``rnn_scan``) or one
    frame (``step=True``: x (..., in), ``rnn_step``). -> (y, state)."""
    if step:
        return rnn_step(p, x, state)
    return rnn_scan(p, x, state, unroll=unroll, hoist=hoist)


def _same_lstm(ps):
    shapes = [jax.tree.map(jnp.shape, p["lstm"]) for p in ps]
    return all(s == shapes[0] for s in shapes[1:])


def rnn_group(ps, xs, states, step: bool, unroll: int = 1, fuse: bool = True, hoist: bool = True):
    """Several independent rnn blocks. With ``fuse`` and equal LSTM sizes the LSTMs run as one
    vmapped (batched-matmul) recurrence; the input / output linears stay per block (their sizes
    differ). Same numbers as separate ``rnn_apply`` calls. -> list of (y, state)."""
    if not fuse or len(ps) < 2 or not _same_lstm(ps):
        return [rnn_apply(p, x, s, step, unroll, hoist) for p, x, s in zip(ps, xs, states)]
    z = jnp.stack([jax.nn.relu(linear(p["linear1"], x)) for p, x in zip(ps, xs)])
    lstm = jax.tree.map(lambda *a: jnp.stack(a), *[p["lstm"] for p in ps])
    st = jax.tree.map(lambda *a: jnp.stack(a), *states)
    if step:
        z, st = jax.vmap(lstm_step)(lstm, z, st)
    else:
        z, st = jax.vmap(lambda p, x, s: lstm_scan(p, x, s, unroll=unroll, hoist=hoist))(lstm, z, st)
    return [(linear(p["linear2"], z[i]), jax.tree.map(lambda a: a[i], st)) for i, p in enumerate(ps)]


def shift_prev(x):
    """x[t-1] along the leading (time) axis, x[0] at t = 0. (T, ...) -> (T, ...)."""
    return jnp.concatenate([x[:1], x[:-1]], 0)
