import time, os, sys
import jax, jax.numpy as jnp, numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
from imuhoi_jax import model
B, H, T = int(sys.argv[1]) if len(sys.argv) > 1 else 64, 200, 300
rng = np.random.default_rng(0)
Wn = (rng.standard_normal((H, 4 * H)) * 0.05).astype(np.float32)
W = jnp.asarray(Wn); Wt = jnp.asarray(Wn.T.copy())
h0 = jnp.asarray(rng.standard_normal((B, H)), jnp.float32)
def loop(dot):
    def f(W, h0):
        def body(h, _):
            g = dot(h, W)
            return jnp.tanh(g[:, :H] + g[:, H:2*H]), None
        return jax.lax.scan(body, h0, None, length=T)[0]
    return f
V = {
  "h@W": (loop(lambda h, W: h @ W), W),
  "h@Wt.T": (loop(lambda h, W: h @ W.T), Wt),
  "(Wt@h.T).T": (loop(lambda h, W: (W @ h.T).T), Wt),
  "einsum_hi,oi": (loop(lambda h, W: jnp.einsum("bi,oi->bo", h, W)), Wt),
  "const h@W": (lambda _, h0: loop(lambda h, W: h @ jnp.asarray(Wn))(None, h0), W),
  "hi-prec": (loop(lambda h, W: jnp.dot(h, W, precision="highest")), W),
}
for opts in (model.compiler_options(), {}):
  for n, (f, w) in V.items():
    c = jax.jit(f).lower(w, h0).compile(compiler_options=opts)
    c(w, h0).block_until_ready(); ts = []
    for _ in range(5):
        t0 = time.perf_counter(); c(w, h0).block_until_ready(); ts.append(time.perf_counter() - t0)
    print(f"B={B} opts={bool(opts)} {n:14s} {min(ts)/T*1e6:7.1f} us/step load {os.getloadavg()[0]:.2f}", flush=True)
