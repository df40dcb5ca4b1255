import contextlib, dataclasses
import jax, jax.numpy as jnp, numpy as np
from imuhoi_jax import nn, model
_orig = nn._gates_to_state
def gates_tanh(gates, c):
    H = c.shape[-1]
    scale = np.concatenate([np.full(2 * H, 0.5, np.float32), np.ones(H, np.float32), np.full(H, 0.5, np.float32)])
    t = jnp.tanh(gates * scale)
    i, f, g, o = jnp.split(t, 4, axis=-1)
    c = (0.5 * f + 0.5) * c + (0.5 * i + 0.5) * g
    return (0.5 * o + 0.5) * jnp.tanh(c), c
@contextlib.contextmanager
def patch(mod, name, fn, cfg=None):
    old = getattr(mod, name); setattr(mod, name, fn)
    try: yield cfg
    finally: setattr(mod, name, old)
VARIANTS = {
    "ref": lambda: contextlib.nullcontext(None),
    "tanh": lambda: patch(nn, "_gates_to_state", gates_tanh),
    "fused": lambda: contextlib.nullcontext(dataclasses.replace(model.ModelConfig(), fuse_heads_offline=True)),
    "tanh_fused": lambda: patch(nn, "_gates_to_state", gates_tanh, dataclasses.replace(model.ModelConfig(), fuse_heads_offline=True)),
}
_orig_scan = nn.lstm_scan
def lstm_scan_cat(p, xs, state, unroll=1):
    h0, c0 = state
    nl = len(p)
    lp = [p[f"l{l}"] for l in range(nl)]
    b = [q["b_ih"] + q["b_hh"] for q in lp]
    wcat = [jnp.concatenate([q["w_ih"], q["w_hh"]], 1).T for q in lp]
    def body(carry, x):
        hs, cs = carry
        nh, nc = [], []
        for l in range(nl):
            g = jnp.concatenate([x, hs[l]], -1) @ wcat[l] + b[l]
            h, c = nn._gates_to_state(g, cs[l]); nh.append(h); nc.append(c); x = h
        return (nh, nc), x
    (hs, cs), ys = jax.lax.scan(body, ([h0[l] for l in range(nl)], [c0[l] for l in range(nl)]), xs, unroll=unroll)
    return ys, (jnp.stack(hs), jnp.stack(cs))
VARIANTS["cat"] = lambda: patch(nn, "lstm_scan", lstm_scan_cat)
def opts_patch(extra):
    base = model.compiler_options()
    return patch(model, "compiler_options", lambda: {**base, **extra})
VARIANTS["eigen_dots"] = lambda: opts_patch({"xla_cpu_experimental_ynn_fusion_type": ""})
VARIANTS["xnn_dots"] = lambda: opts_patch({"xla_cpu_experimental_ynn_fusion_type": "", "xla_cpu_experimental_xnn_fusion_type": "LIBRARY_FUSION_TYPE_DOT"})
VARIANTS["fast_runtime"] = lambda: opts_patch({"xla_cpu_opt_preset": "CPU_OPT_PRESET_FAST_RUNTIME"})
VARIANTS["cat_fast_runtime"] = lambda: contextlib.ExitStack() if False else _both()
import contextlib as _cl
@_cl.contextmanager
def _both():
    with patch(nn, "lstm_scan", lstm_scan_cat), opts_patch({"xla_cpu_opt_preset": "CPU_OPT_PRESET_FAST_RUNTIME"}):
        yield None
@_cl.contextmanager
def _hoist_true():
    orig = dataclasses.replace
    def rep(obj, **kw):
        kw.pop("hoist_lstm_input", None)
        return orig(obj, **kw)
    with patch(dataclasses, "replace", rep):
        yield None
VARIANTS["sharded_hoisted"] = _hoist_true
VARIANTS["unroll2"] = lambda: contextlib.nullcontext(dataclasses.replace(model.ModelConfig(), unroll=2))
VARIANTS["unroll4"] = lambda: contextlib.nullcontext(dataclasses.replace(model.ModelConfig(), unroll=4))
