import os, sys, time
import jax, jax.numpy as jnp, numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
from imuhoi_jax import model
cfg = model.ModelConfig(); params = model.init_params(jax.random.PRNGKey(0), cfg)
mats = [l for path, l in jax.tree_util.tree_flatten_with_path(params)[0] if l.ndim == 2 and "init_net" not in jax.tree_util.keystr(path)]
nbytes = sum(m.size * 4 for m in mats); print(f"per-frame weight matrices: {len(mats)}, {nbytes/1e6:.1f} MB")
xs = [jnp.ones((1, m.shape[1])) for m in mats]
f = jax.jit(lambda ms, xs: [x @ m.T for m, x in zip(ms, xs)])  # every matrix once, as a matvec, independent
g = jax.jit(lambda ms: sum(jnp.sum(m) for m in ms))  # one read of every weight
for n, fn, a in (("matvecs", f, (mats, xs)), ("read-all", g, (mats,))):
    c = fn.lower(*a).compile(compiler_options=model.compiler_options()); jax.block_until_ready(c(*a)); ts = []
    for _ in range(200):
        t0 = time.perf_counter(); jax.block_until_ready(c(*a)); ts.append(time.perf_counter() - t0)
    print(f"{n}: median {np.median(ts)*1e3:.3f} ms p10 {np.percentile(ts, 10)*1e3:.3f} ms load {os.getloadavg()[0]:.2f}")
