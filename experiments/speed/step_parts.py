import sys, time, os
import jax, jax.numpy as jnp, numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
from imuhoi_jax import model, nn
T, H, B = 600, 200, int(sys.argv[1]) if len(sys.argv) > 1 else 64
opts = {} if os.environ.get("NOOPTS") else model.compiler_options()
rng = np.random.default_rng(0)
W = jnp.asarray(rng.standard_normal((H, 4 * H)) * 0.05, jnp.float32)
xp = jnp.asarray(rng.standard_normal((T, B, 4 * H)), jnp.float32)
h0 = jnp.zeros((B, H)); c0 = jnp.zeros((B, H))
def full(W, xp):
    def body(carry, x):
        h, c = carry
        h, c = nn._gates_to_state(x + h @ W, c)
        return (h, c), h
    return jax.lax.scan(body, (h0, c0), xp)[1]
def dotonly(W, xp):
    def body(carry, x):
        h, c = carry
        g = x + h @ W
        return (g[:, :H] * 0.01, c), h
    return jax.lax.scan(body, (h0, c0), xp)[1]
def gatesonly(W, xp):
    def body(carry, x):
        h, c = carry
        h, c = nn._gates_to_state(x + jnp.tile(h, (1, 4)) * 0.1, c)
        return (h, c), h
    return jax.lax.scan(body, (h0, c0), xp)[1]
def nothing(W, xp):
    def body(carry, x):
        h, c = carry
        return (x[:, :H] + h * 0.5, c), h
    return jax.lax.scan(body, (h0, c0), xp)[1]
for n, f in dict(full=full, dotonly=dotonly, gatesonly=gatesonly, nothing=nothing).items():
    c = jax.jit(f).lower(W, xp).compile(compiler_options=opts)
    c(W, xp).block_until_ready()
    ts = []
    for _ in range(5):
        t0 = time.perf_counter(); c(W, xp).block_until_ready(); ts.append(time.perf_counter() - t0)
    print(f"B={B} {n:10s} {min(ts)/T*1e6:8.1f} us/step  load {os.getloadavg()[0]:.2f}")
Wn = np.asarray(W); hn = np.asarray(rng.standard_normal((B, H)), np.float32)
t0 = time.perf_counter()
for _ in range(T): hn2 = hn @ Wn
print(f"numpy dot {(time.perf_counter()-t0)/T*1e6:.1f} us")
import torch
for th in (1, 2):
    torch.set_num_threads(th); Wt = torch.from_numpy(Wn); ht = torch.from_numpy(hn)
    for _ in range(50): ht @ Wt
    t0 = time.perf_counter()
    for _ in range(T): r = ht @ Wt
    print(f"torch{th} dot {(time.perf_counter()-t0)/T*1e6:.1f} us")
