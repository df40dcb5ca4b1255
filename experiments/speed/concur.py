import time, os, sys
import jax, jax.numpy as jnp, numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
from imuhoi_jax import model
B, H, T = 64, 200, 300
import json; EXTRA = json.loads(os.environ.get("EXTRA", "{}"))
rng = np.random.default_rng(0)
W = jnp.asarray((rng.standard_normal((H, 4 * H)) * 0.05).astype(np.float32))
h0 = jnp.asarray(rng.standard_normal((B, H)), jnp.float32)
def one(W, h0):
    def body(h, _):
        g = h @ W
        return jnp.tanh(g[:, :H] + g[:, H:2*H]), None
    return jax.lax.scan(body, h0, None, length=T)[0]
def two(W, h0):
    return one(W, h0[:32]), one(W * 1.01, h0[32:])
def two_full(W, h0):
    return one(W, h0), one(W * 1.01, h0 + 1)
for n, f in dict(one=one, two_halves=two, two_full=two_full).items():
    c = jax.jit(f).lower(W, h0).compile(compiler_options={**model.compiler_options(), **EXTRA})
    jax.block_until_ready(c(W, h0)); ts = []
    for _ in range(5):
        t0 = time.perf_counter(); jax.block_until_ready(c(W, h0)); ts.append(time.perf_counter() - t0)
    print(f"{n:10s} {min(ts)*1e3:7.1f} ms load {os.getloadavg()[0]:.2f}", flush=True)
