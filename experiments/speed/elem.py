import sys, time, os
import jax, jax.numpy as jnp, numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
from imuhoi_jax import model, nn
T, H, B = 600, 200, int(sys.argv[1]) if len(sys.argv) > 1 else 64
opts = {} if os.environ.get("NOOPTS") else model.compiler_options()
rng = np.random.default_rng(0)
xp = jnp.asarray(rng.standard_normal((T, B, 4 * H)), jnp.float32)
h0 = jnp.zeros((B, 4*H))
def mk(fn):
    def f(xp):
        def body(h, x):
            h = fn(x + h * 0.1)
            return h, h[:, :8]
        return jax.lax.scan(body, h0, xp)[1]
    return f
def gates_tanh(g, c):
    # sigmoid(x) = 0.5 tanh(x/2) + 0.5; one tanh over the 4H gates
    scale = jnp.concatenate([jnp.full((H,), .5), jnp.full((H,), .5), jnp.ones((H,)), jnp.full((H,), .5)])
    t = jnp.tanh(g * scale)
    i, f, gg, o = jnp.split(t, 4, axis=-1)
    i, f, o = 0.5 * i + 0.5, 0.5 * f + 0.5, 0.5 * o + 0.5
    c = f * c + i * gg
    return o * jnp.tanh(c), c
def lstm_like(gf):
    def f(xp):
        def body(carry, x):
            h, c = carry
            h, c = gf(x + jnp.tile(h, (1, 4)) * 0.1, c)
            return (h, c), h[:, :8]
        return jax.lax.scan(body, (jnp.zeros((B, H)), jnp.zeros((B, H))), xp)[1]
    return f
F = dict(tanh=mk(jnp.tanh), sigmoid=mk(jax.nn.sigmoid), exp=mk(lambda x: jnp.exp(-jnp.abs(x))), add=mk(lambda x: x * 0.9),
         gates_ref=lstm_like(nn._gates_to_state), gates_tanh=lstm_like(gates_tanh))
ref = None
for n, f in F.items():
    c = jax.jit(f).lower(xp).compile(compiler_options=opts)
    y = c(xp).block_until_ready()
    ts = []
    for _ in range(5):
        t0 = time.perf_counter(); c(xp).block_until_ready(); ts.append(time.perf_counter() - t0)
    if n.startswith("gates"):
        ref = y if ref is None else ref
        print("diff", float(jnp.abs(y - ref).max()))
    print(f"B={B} {n:10s} {min(ts)/T*1e6:8.1f} us/step  load {os.getloadavg()[0]:.2f}")
