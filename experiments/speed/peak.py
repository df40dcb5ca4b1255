import time, os, sys
import jax, jax.numpy as jnp, numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
from imuhoi_jax import model
for (m, k, n) in [(2048, 2048, 2048), (19200, 200, 800), (64, 200, 800), (64, 400, 800), (192, 200, 800)]:
    a = jnp.ones((m, k)); b = jnp.ones((k, n))
    for opts in ({}, model.compiler_options()):
        c = jax.jit(lambda a, b: a @ b).lower(a, b).compile(compiler_options=opts)
        c(a, b).block_until_ready(); ts = []
        reps = max(1, int(2e9 / (2 * m * k * n)))
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(reps): r = c(a, b)
            r.block_until_ready(); ts.append((time.perf_counter() - t0) / reps)
        print(f"{m}x{k}x{n} opts={bool(opts)}: {min(ts)*1e6:9.1f} us  {2*m*k*n/min(ts)/1e9:6.1f} GFLOP/s load {os.getloadavg()[0]:.2f}")
import torch
for th in (1, 2):
    torch.set_num_threads(th)
    for (m, k, n) in [(2048, 2048, 2048), (19200, 200, 800), (64, 200, 800)]:
        a = torch.ones(m, k); b = torch.ones(k, n); a @ b; ts = []
        reps = max(1, int(2e9 / (2 * m * k * n)))
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(reps): r = a @ b
            ts.append((time.perf_counter() - t0) / reps)
        print(f"torch{th} {m}x{k}x{n}: {min(ts)*1e6:9.1f} us  {2*m*k*n/min(ts)/1e9:6.1f} GFLOP/s")
