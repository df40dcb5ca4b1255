"""Bounded soak of `imuhoi stream` (issue 14): N minutes of 30 fps frames (default 5 min = 9000
frames, a synthetic recording replayed in a loop with wrapping frame numbers) sent over loopback
UDP at full speed to a StreamServer with the shipped weights, and its JSON lines read back.

Reproduces: experiments/results/stream_soak.json, the soak figures of README.md and docs/sensors.md.

Full speed with flow control: at most ``--in-flight`` frames are outstanding (sent, output not
yet read), so the kernel's socket buffers never overflow and the server never idles. Prints
throughput, the server's per-frame latency (datagram received -> JSON line sent) and the
client's round trip (datagram sent -> line received) p50/p99, and the process RSS sampled every
500 frames (flat memory = no growth after warm-up). Loopback only; every loop is bounded.

    nice -n 19 python experiments/stream_soak.py --minutes 5 --json experiments/results/stream_soak.json
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", default=str(ROOT / "weights" / "imuhoi-synth-v1"))
    ap.add_argument("--minutes", type=float, default=5.0)
    ap.add_argument("--in-flight", type=int, default=4)
    ap.add_argument("--layout", choices=("binary", "binary-matrix", "json"), default="binary")
    ap.add_argument("--json", default=None, help="write the figures here")
    a = ap.parse_args()

    from imuhoi_jax.motion import dataset
    from imuhoi_jax import load_weights
    from imuhoi_jax.io import stream

    params, cfg = load_weights(a.weights)
    seq = dataset.make_sequence(21, 10.0)
    acc = np.concatenate([seq.imu_acc, seq.obj_imu_acc[:, None]], 1)
    ori = np.concatenate([seq.imu_ori, seq.obj_imu_ori[:, None]], 1)
    N = int(round(a.minutes * 60 * 30))
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    srv_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    srv_sock.bind(("127.0.0.1", 0))
    runner = stream.StreamRunner(params, cfg, obj_pos=seq.obj_pos[0].tolist())
    server = stream.StreamServer(runner, None, f"udp://127.0.0.1:{sink.getsockname()[1]}", idle_timeout_s=30.0,
                                 max_frames=N + 1, log=sys.stderr, sock=srv_sock)  # fmt: skip
    t_compile = time.perf_counter()
    runner.warmup()  # compile, outside the timed part
    t_compile = time.perf_counter() - t_compile
    out = {}
    th = threading.Thread(target=lambda: out.setdefault("summary", server.serve()), daemon=True)
    th.start()
    send = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    addr = srv_sock.getsockname()
    sink.settimeout(10.0)
    t_sent, rtt, rss = {}, [], [(0, rss_mb())]
    received = 0
    t0 = time.perf_counter()
    k = 0
    while received < N:
        while k < N and k - received < a.in_flight:
            i = k % seq.n_frames
            msg = (stream.encode_json(k, acc[i], ori[i]) if a.layout == "json"
                   else stream.encode_binary(k, acc[i], ori[i], quaternion=a.layout == "binary"))  # fmt: skip
            t_sent[k % 2**32] = time.perf_counter()
            send.sendto(msg, addr)
            k += 1
        try:
            rec = json.loads(sink.recv(1 << 20))
        except socket.timeout:
            print(f"no output for 10 s after {received} frames: stopping", file=sys.stderr)
            break
        rtt.append((time.perf_counter() - t_sent.pop(rec["frame"])) * 1e3)
        received += 1
        if received % 500 == 0:
            rss.append((received, rss_mb()))
    wall = time.perf_counter() - t0
    send.sendto(b'{"end": true}', addr)
    th.join(timeout=60)
    s = out.get("summary", {})
    lat = np.asarray(server.latencies)
    rtt = np.asarray(rtt)
    r = np.asarray(rss)
    warm = r[r[:, 0] >= 1000]
    fig = {
        "device": "CPU (shared 2-core machine, nice 19)", "weights": str(a.weights), "layout": a.layout,
        "frames": received, "recording_minutes": received / 30 / 60, "wall_s": round(wall, 2),
        "throughput_frames_per_s": round(received / wall, 1), "realtime_factor": round(received / wall / 30, 2),
        "compile_s": round(t_compile, 2),
        "server_latency_ms": {"p50": round(float(np.percentile(lat, 50)), 3), "p99": round(float(np.percentile(lat, 99)), 3)},
        "round_trip_ms": {"p50": round(float(np.percentile(rtt, 50)), 3), "p99": round(float(np.percentile(rtt, 99)), 3)},
        "rss_mb": {"start": round(float(r[0, 1]), 1), "after_1000": round(float(warm[0, 1]), 1) if len(warm) else None,
                   "end": round(float(r[-1, 1]), 1), "max": round(float(r[:, 1].max()), 1),
                   "growth_after_warmup_mb": round(float(warm[-1, 1] - warm[0, 1]), 1) if len(warm) else None},
        "server_summary": s,
    }  # fmt: skip
    print(json.dumps(fig, indent=2))
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(fig, indent=2) + "\n")


if __name__ == "__main__":
    main()
