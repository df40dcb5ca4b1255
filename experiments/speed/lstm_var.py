"""micro: 3 sibling H=200 2-layer LSTMs (like SubPosers), T=300, vmap over B."""
import sys, time, os
import jax, jax.numpy as jnp, numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
from imuhoi_jax import nn, model

T, H, L, G, IN = 300, 200, 2, 3, 60
keys = jax.random.split(jax.random.PRNGKey(0), G)
ps = [nn.lstm_init(k, IN, H, L) for k in keys]

def sep(ps, xs):
    outs = []
    for p, x in zip(ps, xs):
        y, st = nn.lstm_scan(p, x, nn.lstm_zero_state(p))
        outs.append(y)
    return jnp.stack(outs)

def fused(ps, xs):
    lstm = jax.tree.map(lambda *a: jnp.stack(a), *ps)
    st = jax.tree.map(lambda *a: jnp.stack(a), *[nn.lstm_zero_state(p) for p in ps])
    y, _ = jax.vmap(nn.lstm_scan)(lstm, jnp.stack(xs), st)
    return y

def _cell(gates, c):
    return nn._gates_to_state(gates, c)

def skew(p, xs, state):
    """L-layer LSTM in one scan, layer l at iteration k processes frame k-l."""
    h0, c0 = state
    nl = len(p)
    lp = [p[f"l{l}"] for l in range(nl)]
    xp0 = xs @ lp[0]["w_ih"].T + (lp[0]["b_ih"] + lp[0]["b_hh"])
    b = [q["b_ih"] + q["b_hh"] for q in lp]
    whh = [q["w_hh"].T for q in lp]
    wih = [q["w_ih"].T for q in lp]
    hs = [h0[l] for l in range(nl)]; cs = [c0[l] for l in range(nl)]
    # prologue: iterations k = 0..nl-2, layers 0..k
    for k in range(nl - 1):
        prev = list(hs)
        for l in range(k + 1):
            g = xp0[k] + prev[0] @ whh[0] if l == 0 else prev[l - 1] @ wih[l] + b[l] + prev[l] @ whh[l]
            hs[l], cs[l] = _cell(g, cs[l])
    def body(carry, xp):
        hs, cs = carry
        nh, nc = [], []
        for l in range(nl):
            g = xp + hs[0] @ whh[0] if l == 0 else hs[l - 1] @ wih[l] + b[l] + hs[l] @ whh[l]
            h, c = _cell(g, cs[l]); nh.append(h); nc.append(c)
        return (nh, nc), nh[-1]
    (hs, cs), ys = jax.lax.scan(body, (hs, cs), xp0[nl - 1:])
    tail = []
    # epilogue: layers l>=1 finish frames T-nl+l .. T-1
    for k in range(nl - 1):
        prev = list(hs)
        for l in range(k + 1, nl):
            g = prev[l - 1] @ wih[l] + b[l] + prev[l] @ whh[l]
            hs[l], cs[l] = _cell(g, cs[l])
        tail.append(hs[-1])
    ys = jnp.concatenate([ys] + [t[None] for t in tail], 0)
    return ys, (jnp.stack(hs), jnp.stack(cs))

def skew_sep(ps, xs):
    return jnp.stack([skew(p, x, nn.lstm_zero_state(p))[0] for p, x in zip(ps, xs)])

def skew_fused(ps, xs):
    lstm = jax.tree.map(lambda *a: jnp.stack(a), *ps)
    st = jax.tree.map(lambda *a: jnp.stack(a), *[nn.lstm_zero_state(p) for p in ps])
    y, _ = jax.vmap(skew)(lstm, jnp.stack(xs), st)
    return y


def stepscan_fn(cat=True, hoist0=False):
    def one(p, xs, state):
        nl = len(p)
        lp = [p[f"l{l}"] for l in range(nl)]
        b = [q["b_ih"] + q["b_hh"] for q in lp]
        wcat = [jnp.concatenate([q["w_ih"], q["w_hh"]], 1).T for q in lp]
        wih = [q["w_ih"].T for q in lp]; whh = [q["w_hh"].T for q in lp]
        if hoist0:
            xs = xs @ wih[0] + b[0]
        def body(carry, x):
            hs, cs = carry
            nh, nc = [], []
            for l in range(nl):
                if l == 0 and hoist0:
                    g = x + hs[0] @ whh[0]
                elif cat:
                    g = jnp.concatenate([x, hs[l]], -1) @ wcat[l] + b[l]
                else:
                    g = x @ wih[l] + hs[l] @ whh[l] + b[l]
                h, c = nn._gates_to_state(g, cs[l]); nh.append(h); nc.append(c); x = h
            return (nh, nc), x
        h0, c0 = state
        (hs, cs), ys = jax.lax.scan(body, ([h0[l] for l in range(nl)], [c0[l] for l in range(nl)]), xs)
        return ys, (jnp.stack(hs), jnp.stack(cs))
    return lambda ps, xs: jnp.stack([one(p, x, nn.lstm_zero_state(p))[0] for p, x in zip(ps, xs)])
VARS = dict(stepcat=stepscan_fn(True), stepnocat=stepscan_fn(False), stepcat_h0=stepscan_fn(True, True), sep=sep, fused=fused, skew_sep=skew_sep, skew_fused=skew_fused)
names = sys.argv[1].split(",") if len(sys.argv) > 1 else list(VARS)
Bs = [int(b) for b in sys.argv[2].split(",")] if len(sys.argv) > 2 else [1, 64]
opts = model.compiler_options() if os.environ.get("NOOPTS") is None else {}
rng = np.random.default_rng(0)
for B in Bs:
    xs = [jnp.asarray(rng.standard_normal((B, T, IN)), jnp.float32) for _ in range(G)]
    cs, ref = {}, None
    for n in names:
        f = jax.jit(jax.vmap(lambda ps, xs, n=n: VARS[n](ps, xs), in_axes=(None, 0)))
        t0 = time.perf_counter(); c = f.lower(ps, xs).compile(compiler_options=opts); ct = time.perf_counter() - t0
        y = np.asarray(c(ps, xs))
        if ref is None: ref = y
        cs[n] = (c, ct, float(np.abs(y - ref).max()))
    ts = {n: [] for n in names}
    for r in range(5):
        for n in names:
            t0 = time.perf_counter(); jax.block_until_ready(cs[n][0](ps, xs)); ts[n].append(time.perf_counter() - t0)
    for n in names:
        print(f"B={B:3d} {n:11s} compile {cs[n][1]:5.2f}s best {min(ts[n])*1e3:8.2f} ms  med {np.median(ts[n])*1e3:8.2f} ms  maxdiff {cs[n][2]:.1e}  {B*T/min(ts[n]):8.0f} fr/s  load {os.getloadavg()[0]:.2f}", flush=True)

if os.environ.get("TORCH"):
    import torch
    torch.set_num_threads(int(os.environ["TORCH"]))
    m = [torch.nn.LSTM(IN, H, L, batch_first=True) for _ in range(G)]
    for B in Bs:
        xs = [torch.randn(B, T, IN) for _ in range(G)]
        with torch.inference_mode():
            for mm, x in zip(m, xs): mm(x)
            ts = []
            for r in range(5):
                t0 = time.perf_counter()
                for mm, x in zip(m, xs): mm(x)
                ts.append(time.perf_counter() - t0)
        print(f"B={B:3d} torch{os.environ['TORCH']}      best {min(ts)*1e3:8.2f} ms med {np.median(ts)*1e3:8.2f} ms {B*T/min(ts):8.0f} fr/s load {os.getloadavg()[0]:.2f}", flush=True)
