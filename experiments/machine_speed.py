"""How fast this machine's CPU is right now: a figure to print beside any wall-time measurement.

Reproduces: the machine-speed figures printed beside wall times in docs/testing.md and
experiments/results/bench_model.md.

On a shared virtual machine the same work takes up to ~1.6x longer from one minute to the next
(the host's other guests), which moves wall and CPU times alike (docs/testing.md). One thread:

    python experiments/machine_speed.py     # e.g. "matmul 1.73 s, python loop 0.26 s" (lower = faster)
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402

import numpy as np  # noqa: E402


def main():
    a = np.random.default_rng(0).random((400, 400))
    t = time.process_time()
    for _ in range(200):
        a @ a
    mm = time.process_time() - t
    t = time.process_time()
    s = 0
    for i in range(3_000_000):
        s += i
    loop = time.process_time() - t
    print(f"matmul {mm:.2f} s, python loop {loop:.2f} s (CPU seconds, one thread; lower = faster)")


if __name__ == "__main__":
    main()
