"""The functional LSTM and rnn blocks against torch.nn.LSTM / torch.nn.Linear with copied weights."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import torch

from imuhoi_jax.model import nn

TOL = 1e-5
T, B, N_IN, H, L = 25, 3, 7, 16, 2


def torch_lstm_from(p, n_in, n_hidden, n_layers):
    m = torch.nn.LSTM(n_in, n_hidden, n_layers)
    with torch.no_grad():
        for layer in range(n_layers):
            for name in ("w_ih", "w_hh", "b_ih", "b_hh"):
                tname = {"w_ih": "weight_ih", "w_hh": "weight_hh", "b_ih": "bias_ih", "b_hh": "bias_hh"}[name]
                getattr(m, f"{tname}_l{layer}").copy_(torch.from_numpy(np.array(p[f"l{layer}"][name])))
    return m


@pytest.fixture(scope="module")
def lstm_case():
    p = nn.lstm_init(jax.random.PRNGKey(0), N_IN, H, L)
    rng = np.random.default_rng(0)
    xs = rng.standard_normal((T, B, N_IN)).astype(np.float32)
    h0 = rng.standard_normal((L, B, H)).astype(np.float32)
    c0 = rng.standard_normal((L, B, H)).astype(np.float32)
    return p, xs, h0, c0


@pytest.fixture(scope="module")
def scan_jit():
    return jax.jit(nn.lstm_scan)


def test_lstm_matches_torch(lstm_case, scan_jit):
    p, xs, h0, c0 = lstm_case
    m = torch_lstm_from(p, N_IN, H, L)
    with torch.no_grad():
        ys_t, (h_t, c_t) = m(torch.from_numpy(xs), (torch.from_numpy(h0), torch.from_numpy(c0)))
    ys, (h, c) = scan_jit(p, xs, (h0, c0))
    np.testing.assert_allclose(ys, ys_t.numpy(), atol=TOL)
    np.testing.assert_allclose(h, h_t.numpy(), atol=TOL)
    np.testing.assert_allclose(c, c_t.numpy(), atol=TOL)


def test_init_distribution_like_torch():
    p = nn.lstm_init(jax.random.PRNGKey(1), N_IN, 64, 1)
    w = np.asarray(p["l0"]["w_hh"])
    bound = 1 / np.sqrt(64)
    assert w.shape == (256, 64) and np.abs(w).max() <= bound
    np.testing.assert_allclose(w.std(), bound / np.sqrt(3), rtol=0.05)  # U(-b, b) has std b/sqrt(3)


def test_scan_equals_repeated_step(lstm_case, scan_jit):
    p, xs, h0, c0 = lstm_case
    ys, (h, c) = scan_jit(p, xs, (h0, c0))
    step = jax.jit(nn.lstm_step)
    state = (h0, c0)
    outs = []
    for t in range(T):
        y, state = step(p, xs[t], state)
        outs.append(y)
    np.testing.assert_allclose(np.stack(outs), ys, atol=TOL)
    np.testing.assert_allclose(state[0], h, atol=TOL)


def test_rnn_block_matches_torch_modules():
    n_out, n_init = 5, 4
    p = nn.rnn_init(jax.random.PRNGKey(2), N_IN, n_out, H, L, n_init=n_init)
    rng = np.random.default_rng(1)
    xs = rng.standard_normal((T, B, N_IN)).astype(np.float32)
    init = rng.standard_normal((B, n_init)).astype(np.float32)

    def tlin(q):
        m = torch.nn.Linear(q["w"].shape[1], q["w"].shape[0])
        with torch.no_grad():
            m.weight.copy_(torch.from_numpy(np.array(q["w"])))
            m.bias.copy_(torch.from_numpy(np.array(q["b"])))
        return m

    lstm = torch_lstm_from(p["lstm"], H, H, L)
    with torch.no_grad():
        hc = tlin(p["init_net"]["l1"])(torch.relu(tlin(p["init_net"]["l0"])(torch.from_numpy(init))))
        hc = hc.view(B, 2, L, H).permute(1, 2, 0, 3)
        z = torch.relu(tlin(p["linear1"])(torch.from_numpy(xs)))
        z, _ = lstm(z, (hc[0].contiguous(), hc[1].contiguous()))
        ref = tlin(p["linear2"])(z).numpy()
    state = nn.rnn_initial_state(p, init, batch_shape=(B,))
    ys, _ = jax.jit(nn.rnn_scan)(p, xs, state)
    np.testing.assert_allclose(ys, ref, atol=TOL)
    # the single-step path shares the cell
    y0, _ = nn.rnn_step(p, xs[0], state)
    np.testing.assert_allclose(y0, ref[0], atol=TOL)


def test_rnn_without_init_starts_from_zeros():
    p = nn.rnn_init(jax.random.PRNGKey(3), N_IN, 2, 8, 1)
    h, c = nn.rnn_initial_state(p, batch_shape=(B,))
    assert h.shape == (1, B, 8) and not np.any(np.asarray(h))
    with pytest.raises(ValueError, match="init vector"):
        nn.rnn_initial_state(nn.rnn_init(jax.random.PRNGKey(3), N_IN, 2, 8, 1, n_init=3))


def test_scan_jit_twice_no_retrace(lstm_case):
    p, xs, h0, c0 = lstm_case
    traces = []

    def f(p, xs, s):
        traces.append(1)
        return nn.lstm_scan(p, xs, s)

    fj = jax.jit(f)
    fj(p, xs, (h0, c0))
    fj(jax.tree.map(lambda a: a * 0.5, p), xs + 1.0, (c0, h0))
    assert len(traces) == 1


def test_scan_gradient_finite(lstm_case):
    p, xs, h0, c0 = lstm_case
    loss = lambda p: jnp.sum(nn.lstm_scan(p, xs, (h0, c0))[0] ** 2)
    grads = jax.grad(loss)(p)
    leaves = jax.tree.leaves(grads)
    assert all(np.all(np.isfinite(x)) for x in leaves) and sum(float(jnp.abs(x).sum()) for x in leaves) > 0


GATE_TOL = 1e-6  # σ(x) = (1 + tanh(x / 2)) / 2 against jax.nn.sigmoid: float32 rounding


def test_gates_one_tanh_equal_textbook_form():
    rng = np.random.default_rng(3)
    gates = jnp.asarray(rng.normal(0, 4, (5, 4 * H)), jnp.float32)  # saturating and central values
    c = jnp.asarray(rng.normal(0, 2, (5, H)), jnp.float32)
    got, want = nn._gates_to_state(gates, c), nn._gates_to_state_ref(gates, c)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, atol=GATE_TOL)


def test_scan_without_hoisting_equals_hoisted(lstm_case, scan_jit):
    """lstm_scan(hoist=False): all layers in one scan, [x, h] @ [W_ih; W_hh]ᵀ per step."""
    p, xs, h0, c0 = lstm_case
    ys, (h, c) = scan_jit(p, xs, (h0, c0))
    ys2, (h2, c2) = jax.jit(lambda p, x, s: nn.lstm_scan(p, x, s, hoist=False))(p, xs, (h0, c0))
    for a, b in ((ys2, ys), (h2, h), (c2, c)):
        np.testing.assert_allclose(a, b, atol=TOL)


def test_gates_gradient_is_the_textbook_forms():
    rng = np.random.default_rng(4)
    gates = jnp.asarray(rng.normal(0, 2, (3, 4 * H)), jnp.float32)
    c = jnp.asarray(rng.normal(0, 1, (3, H)), jnp.float32)
    loss = lambda f: lambda g, c: jnp.sum(jnp.sin(f(g, c)[0]) + f(g, c)[1] ** 2)  # noqa: E731
    got = jax.grad(loss(nn._gates_to_state), argnums=(0, 1))(gates, c)
    want = jax.grad(loss(nn._gates_to_state_ref), argnums=(0, 1))(gates, c)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, atol=GATE_TOL)


GRAD_TOL = 1e-4  # float32 gradients through 25 recurrent steps, against torch's autograd


def _lstm_loss_weights(seed=5):
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((T, B, H)).astype(np.float32), rng.standard_normal((L, B, H)).astype(np.float32),
            rng.standard_normal((L, B, H)).astype(np.float32))  # fmt: skip


def test_lstm_gradient_matches_torch_autograd(lstm_case):
    """The hoisted scan's hand-written tangent (nn.lstm_recurrence), transposed by jax.grad, against
    torch.nn.LSTM's backward: weights, biases, inputs and initial state."""
    p, xs, h0, c0 = lstm_case
    ry, rh, rc = _lstm_loss_weights()

    def loss(p, xs, h0, c0):
        ys, (h, c) = nn.lstm_scan(p, xs, (h0, c0))
        return jnp.sum(ys * ry) + jnp.sum(h * rh) + jnp.sum(jnp.sin(c) * rc)

    g_p, g_x, g_h0, g_c0 = jax.jit(jax.grad(loss, argnums=(0, 1, 2, 3)))(p, xs, h0, c0)

    m = torch_lstm_from(p, N_IN, H, L)
    xt, h0t, c0t = (torch.tensor(a, requires_grad=True) for a in (xs, h0, c0))
    ys_t, (h_t, c_t) = m(xt, (h0t, c0t))
    (torch.sum(ys_t * torch.from_numpy(ry)) + torch.sum(h_t * torch.from_numpy(rh))
     + torch.sum(torch.sin(c_t) * torch.from_numpy(rc))).backward()  # fmt: skip
    for got, want in ((g_x, xt.grad), (g_h0, h0t.grad), (g_c0, c0t.grad)):
        np.testing.assert_allclose(got, want.numpy(), atol=GRAD_TOL)
    for layer in range(L):
        for name, tname in (("w_ih", "weight_ih"), ("w_hh", "weight_hh"), ("b_ih", "bias_ih"), ("b_hh", "bias_hh")):
            want = getattr(m, f"{tname}_l{layer}").grad.numpy()
            np.testing.assert_allclose(g_p[f"l{layer}"][name], want, atol=GRAD_TOL, err_msg=f"l{layer}.{name}")


def test_lstm_forward_mode_equals_autodiff_of_the_plain_scan(lstm_case):
    """jax.jvp through the hand-written tangent equals the jvp of the unhoisted scan (plain JAX
    autodiff of lax.scan), and <grad, v> equals the jvp along v (the tangent's transpose is exact)."""
    p, xs, h0, c0 = lstm_case
    v = jax.tree.map(lambda a: jnp.asarray(np.random.default_rng(a.size).standard_normal(a.shape), jnp.float32), p)
    f = lambda hoist: lambda p: nn.lstm_scan(p, xs, (h0, c0), hoist=hoist)[0]  # noqa: E731
    _, got = jax.jit(lambda p, v: jax.jvp(f(True), (p,), (v,)))(p, v)
    _, want = jax.jit(lambda p, v: jax.jvp(f(False), (p,), (v,)))(p, v)
    np.testing.assert_allclose(got, want, atol=GRAD_TOL)
    ry, _, _ = _lstm_loss_weights()
    g = jax.grad(lambda p: jnp.sum(f(True)(p) * ry))(p)
    inner = sum(float(jnp.vdot(a, b)) for a, b in zip(jax.tree.leaves(g), jax.tree.leaves(v)))
    np.testing.assert_allclose(inner, float(jnp.vdot(got, ry)), rtol=1e-4)
