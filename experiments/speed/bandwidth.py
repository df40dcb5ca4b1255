"""Memory bandwidth of this machine, the floor of streaming: every frame reads all 21.5 MB of
per-frame weights (floor.py), so ms/frame >= 21.5 MB / bandwidth. torch, 1 and all cores' threads:
a 256 MB sum (streaming read) and one 21.5 MB matrix times a vector."""
import os, time
import torch
x = torch.ones(64 * 1024 * 1024)  # 256 MB
w = torch.ones(5376, 1000)  # 21.5 MB, the size of the model's per-frame weights
v = torch.ones(1000)
for th in sorted({1, os.cpu_count() or 1}):
    torch.set_num_threads(th)
    x.sum(); ts = []
    for _ in range(5):
        t = time.perf_counter(); x.sum(); ts.append(time.perf_counter() - t)
    bw = x.numel() * 4 / min(ts) / 1e9
    w @ v; ms = []
    for _ in range(50):
        t = time.perf_counter(); w @ v; ms.append(time.perf_counter() - t)
    print(f"{th} thread(s): sum of 256 MB {bw:.1f} GB/s (21.5 MB at that rate: {21.5e-3 / bw * 1e3:.2f} ms); "
          f"21.5 MB matvec best {min(ms) * 1e3:.2f} ms, median {sorted(ms)[25] * 1e3:.2f} ms; load {os.getloadavg()[0]:.2f}")
