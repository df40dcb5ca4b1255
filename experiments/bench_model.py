"""Throughput of the IMU-HOI model under the performance switches (a benchmark, not a test).

Reproduces: experiments/results/bench_variants.md / .json and bench_profile.md (``--profile``), the
variant tables of experiments/results/bench_model.md and docs/model.md.

    .venv/bin/python experiments/bench_model.py [--out experiments/results/bench_variants] [--quick] [--flags]
    .venv/bin/python experiments/bench_model.py --profile [--out experiments/results/bench_profile]

Variants (same numbers, different XLA programs; default model sizes, random weights, T = 300):
  default             the shipped defaults: separate heads offline, fused heads streaming, compiled
                      with model.compiler_options() (YNNPACK dots, fast-compile preset)
  no_xla_options      the same with XLA's default options
  fused               fuse_heads_offline=True as well (equal-size independent LSTMs of a stage as
                      one vmapped, batched-matmul recurrence in run), with the options
  separate            fuse_heads=False (streaming with separate heads too), with the options
  with --flags, in their own processes (XLA_FLAGS are read when jax starts; no options):
  fused_onednn        fused, XLA_FLAGS=--xla_cpu_experimental_onednn_fusion_type=dot
  fused_1thread_dots  fused, XLA_FLAGS=--xla_cpu_multi_thread_eigen=false

--profile: where the time goes (B = 1 and 64): each stage alone (I, II pose, II, FK+IK, III heads
and fusion, the fusion scan, the root integration), and from the compiled program's HLO the
number of while loops and of instructions per loop body (what one scan step executes).
Every variant hoists each LSTM layer's input projection out of its scan (``nn.lstm_scan``).

The machine is shared (2 cores, other jobs running): the config variants are compiled in one
process and timed *interleaved* (round-robin, best of the rounds), so load changes hit them alike;
the XLA_FLAGS variants need their own process (flags are read when jax starts) and time the
"fused" config there (without the XLA options). Writes <out>.json and <out>.md. The side-by-side
comparison with PyTorch is `imuhoi bench --compare-torch` (summary: experiments/results/bench_model.md).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

CONFIG_VARIANTS = {  # name: (ModelConfig overrides, compile with model.compiler_options())
    "default": ({}, True),
    "no_xla_options": ({}, False),
    "fused": (dict(fuse_heads=True, fuse_heads_offline=True), True),
    "separate": (dict(fuse_heads=False, fuse_heads_offline=False), True),
}
FLAG_VARIANTS = {
    "fused_onednn": "--xla_cpu_experimental_onednn_fusion_type=dot",
    "fused_1thread_dots": "--xla_cpu_multi_thread_eigen=false",
}


def bench_interleaved(names, rounds, stream_frames, batch_sizes):
    import dataclasses

    from imuhoi_jax.model import pipeline as model
    from imuhoi_jax.commands.bench import Bench, _loadavg

    load0 = _loadavg()
    benches = {}
    for n in names:
        print(f"compiling {n} ...", file=sys.stderr, flush=True)
        over, opts = CONFIG_VARIANTS.get(n, (dict(fuse_heads_offline=True), False))
        benches[n] = Bench(dataclasses.replace(model.ModelConfig(), **over), batch_sizes, 300, stream_frames, opts)
    loads = []
    for r in range(rounds):
        order = names if r % 2 == 0 else names[::-1]
        for n in order:
            for B in batch_sizes:
                benches[n].time_offline(B)
            benches[n].time_stream()
        loads.append(_loadavg())
        print(f"round {r + 1}/{rounds} done (load {loads[-1]})", file=sys.stderr, flush=True)
    return {n: {**b.result(), "load_avg_before": load0, "load_avg_during": loads} for n, b in benches.items()}


def _hlo_loops(compiled):
    """-> [(instructions in the body, of which dots, fusions)] for every while loop of a compiled program."""
    import re

    txt = compiled.as_text()
    comps, name, body = {}, None, []
    for line in txt.splitlines():
        m = re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{$", line)
        if m:
            name, body = m.group(1), []
        elif line.startswith("}") and name:
            comps[name] = body
            name = None
        elif name and "=" in line:
            body.append(line)
    loops = []
    for m in re.finditer(r"while\(.*?body=%?([\w.\-]+)", txt):
        ins = comps.get(m.group(1), [])
        ops = [re.search(r"=\s*\S+\s+([\w\-]+)\(", l) for l in ins]
        ops = [o.group(1) for o in ops if o]
        real = [o for o in ops if o not in ("parameter", "get-tuple-element", "tuple", "constant", "bitcast")]
        loops.append((len(real), ops.count("dot"), ops.count("fusion")))
    return loops


def profile(out_stem: str) -> int:
    """Time each stage alone (B = 1, 64; T = 300) and count the ops of every scan step."""
    import time

    import jax
    import jax.numpy as jnp

    from imuhoi_jax.model import body, inputs, pipeline as model, stage2, stage3
    from imuhoi_jax.commands.bench import _loadavg, random_sequence

    cfg = model.ModelConfig()
    params = model.init_params(jax.random.PRNGKey(0), cfg)
    seq = random_sequence(300)
    init = inputs.init_from_ground_truth(seq)
    x = inputs.prepare_inputs(seq, cfg, init)
    opts = model.compiler_options()
    V = lambda f: jax.vmap(f, in_axes=(None, 0, 0))  # noqa: E731

    def pose_only(p, x, i):
        return stage2.pose_apply(p["stage2"], cfg, x, i.offsets, stage2.initial_states(p["stage2"], i), step=False)[0]

    def fk_ik(p, x, i):  # the geometry of Stage II on (T, 24) rotations: assemble, IK, FK
        g = x.imu_ori[:, :1] @ jnp.broadcast_to(x.imu_ori[:, 1:2], (x.n_frames, 24, 3, 3))
        return body.forward_kinematics(i.offsets, body.inverse_kinematics(g), jnp.zeros((x.n_frames, 3)))

    rows, loops_md = [], []
    for B in (1, 64):
        xb, ib = inputs.stack_trees([x] * B), inputs.stack_trees([init] * B)
        s1 = jax.jit(V(lambda p, x, i: model.run_stage1(p, cfg, x, i)))(params, xb, ib)
        s2, root = jax.jit(V(lambda p, x, i: model.run_stage2(p, cfg, x, i)))(params, xb, ib)
        parts = {
            "whole run": (V(lambda p, x, i: model.run(p, cfg, x, i)), (params, xb, ib)),
            "Stage I": (V(lambda p, x, i: model.run_stage1(p, cfg, x, i)), (params, xb, ib)),
            "Stage II (pose + translation + root)": (V(lambda p, x, i: model.run_stage2(p, cfg, x, i)), (params, xb, ib)),
            "Stage II pose (SubPosers, IK, FK)": (V(pose_only), (params, xb, ib)),
            "FK + IK alone": (V(fk_ik), (params, xb, ib)),
            "Stage III (FK branches, gate, fusion)": (
                jax.vmap(lambda p, x, i, a, j, r: model.run_stage3(p, cfg, x, i, a, j, r), in_axes=(None, 0, 0, 0, 0, 0)),
                (params, xb, ib, s1, s2["joints_rel"], root)),
            "fusion scan alone": (jax.vmap(lambda w, a, b, v: stage3.fuse_sequence(jnp.zeros(3), w, a, b, v, 1 / 30)),
                                  (s1["contact_prior"], root, root, root)),
            "root integration scan alone": (jax.vmap(lambda v, j: stage2.integrate_root(cfg, jnp.zeros(3), v, j)),
                                            (root, s2["joints_rel"])),
        }  # fmt: skip
        for name, (f, a) in parts.items():
            t0 = time.perf_counter()
            c = jax.jit(f).lower(*a).compile(compiler_options=opts)
            tc = time.perf_counter() - t0
            jax.block_until_ready(c(*a))
            ts = []
            for _ in range(3):
                t = time.perf_counter()
                jax.block_until_ready(c(*a))
                ts.append(time.perf_counter() - t)
            loops = _hlo_loops(c)
            rows.append((B, name, min(ts) * 1e3, tc, len(loops), _loadavg()))
            print(rows[-1], file=sys.stderr, flush=True)
            if name == "whole run":
                sizes = sorted(loops, reverse=True)
                loops_md.append(f"B = {B}: {len(loops)} while loops; instructions per body (dots, fusions): "
                                + ", ".join(f"{n} ({d}, {fu})" for n, d, fu in sizes))  # fmt: skip
    lines = ["| B | part | best of 3 (ms) | share of the run | compile (s) | while loops | load avg |",
             "|---|---|---|---|---|---|---|"]
    for B, name, ms, tc, nl, la in rows:
        whole = next(r[2] for r in rows if r[0] == B and r[1] == "whole run")
        lines.append(f"| {B} | {name} | {ms:.1f} | {ms / whole:.0%} | {tc:.1f} | {nl} | {la} |")
    text = "\n".join(lines + [""] + loops_md) + "\n"
    Path(out_stem).with_suffix(".md").write_text(text)
    print(text)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="experiments/results/bench_variants")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--quick", action="store_true", help="B = 1, 64 only, 2 rounds, 60 stream frames")
    ap.add_argument("--flags", action="store_true", help="also the XLA_FLAGS variants (own processes)")
    ap.add_argument("--profile", action="store_true", help="per-stage times and per-scan-step op counts")
    ap.add_argument("--child", nargs=2, metavar=("VARIANT", "JSON"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    bs = (1, 64) if args.quick else (1, 8, 64)
    rounds, sf = (2, 60) if args.quick else (args.rounds, 100)
    if args.child:
        res = bench_interleaved([args.child[0]], rounds, sf, bs)[args.child[0]]
        res["xla_flags"] = os.environ.get("XLA_FLAGS", "")
        Path(args.child[1]).write_text(json.dumps(res))
        return 0

    if args.profile:
        return profile(args.out if args.out != ap.get_default("out") else "experiments/results/bench_profile")
    results = bench_interleaved(list(CONFIG_VARIANTS), rounds, sf, bs)
    if args.flags:
        for name, flags in FLAG_VARIANTS.items():
            with tempfile.TemporaryDirectory() as d:
                path = os.path.join(d, "r.json")
                cmd = [sys.executable, __file__, "--child", name, path] + (["--quick"] if args.quick else [])
                subprocess.run(cmd, env={**os.environ, "XLA_FLAGS": flags}, check=True)
                results[name] = json.loads(Path(path).read_text())
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(results, indent=2))
    first = results["default"]
    lines = [
        f"# bench_model: IMU-HOI throughput ({first['device']}, {first['cpu_count']} cores, jax {first['jax']}, T = 300)",
        "",
        f"FLOPs per frame: {first['flop_per_frame'] / 1e6:.2f} M ({first['flop_source']}); analytic matmul "
        f"count {first['flop_per_frame_analytic'] / 1e6:.2f} M. Offline: best of {first['offline_repeats']} "
        "interleaved rounds; stream: median ms per frame (each frame waits for its outputs).",
        "",
        "| variant | XLA_FLAGS | " + " | ".join(f"offline B={b} (frames/s)" for b in bs)
        + " | stream B=1 (ms/frame) | compile run (s) | compile step (s) | load avg |",
        "|---|---|" + "---|" * (len(bs) + 4),
    ]  # fmt: skip
    for name, r in results.items():
        fps = " | ".join(f"{r['offline_frames_per_s'][str(b)]:.0f}" for b in bs)
        lines.append(f"| {name} | {r.get('xla_flags') or '-'} | {fps} | {r['stream_ms_per_frame']:.3f} | "
                     f"{r['compile_s']:.1f} | {r['step_compile_s']:.1f} | {r['load_avg_before']} -> "
                     f"{r['load_avg_during'][-1]} |")  # fmt: skip
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
