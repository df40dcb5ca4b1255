"""Throughput of the functional LSTM: the lax.scan path (B = 1 and 64) and the per-frame step.

Reproduces: the LSTM table of docs/results.md "Benchmarks".

    .venv/bin/python experiments/bench_lstm.py [--T 300] [--hidden 256] [--layers 2] [--input 72]

Prints compile time and frames/s (a frame = one time step of one sequence). A benchmark, not a test.
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax.model import nn


def timeit(fn, *args, repeats=5):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return compile_s, best


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--T", type=int, default=300)
    ap.add_argument("--input", type=int, default=72)
    ap.add_argument("--hidden", type=int, default=256)
    ap.add_argument("--layers", type=int, default=2)
    ap.add_argument("--unroll", type=int, default=1)
    a = ap.parse_args()
    p = nn.lstm_init(jax.random.PRNGKey(0), a.input, a.hidden, a.layers)
    print(f"LSTM in={a.input} H={a.hidden} L={a.layers} T={a.T} unroll={a.unroll} on {jax.devices()[0].platform}")
    scan = jax.jit(lambda p, xs, s: nn.lstm_scan(p, xs, s, unroll=a.unroll))
    for B in (1, 64):
        xs = jnp.asarray(np.random.default_rng(0).standard_normal((a.T, B, a.input)), jnp.float32)
        c, t = timeit(scan, p, xs, nn.lstm_zero_state(p, (B,)))
        print(f"scan  B={B:3d}: compile {c:6.2f} s, {a.T * B / t:10.0f} frames/s ({t * 1e3:.2f} ms / sequence batch)")
    step = jax.jit(nn.lstm_step)
    state = nn.lstm_zero_state(p, (1,))
    x = jnp.zeros((1, a.input), jnp.float32)
    t0 = time.perf_counter()
    jax.block_until_ready(step(p, x, state))
    c = time.perf_counter() - t0
    n = 500
    t0 = time.perf_counter()
    for _ in range(n):
        _, state = step(p, x, state)
    jax.block_until_ready(state)
    dt = (time.perf_counter() - t0) / n
    print(f"step  B=  1: compile {c:6.2f} s, {1 / dt:10.0f} frames/s ({dt * 1e3:.3f} ms / frame, Python loop over a jitted step)")


if __name__ == "__main__":
    main()
