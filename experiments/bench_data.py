"""Feeding training from a dataset larger than memory: windows/s, time the step waits, peak RSS.

Reproduces: docs/results.md "Several devices, hosts, GPUs, datasets larger than memory" and
docs/distributed.md (peak RSS with the bounded cache, windows/s fed).

    nice -n 19 imuhoi synth --out /tmp/synth10h --n-train 4800 --n-val 40 --n-test 0 --n-long 0   # ~10 h
    .venv/bin/python experiments/bench_data.py --data /tmp/synth10h [--model tiny|default]
        [--batch-size 16] [--window 120] [--cache-mb 256] [--steps 40] [--eager] [--json FILE]

1. index: ``load_split(..., lazy=True)`` reads the archives' headers only.
2. feed: ``WindowSampler.next_batch`` over the on-demand files (cache of ``--cache-mb`` MB), windows/s;
   then two epochs over a subset, first reads (validating) vs re-reads of checked files.
3. train: ``--steps`` Stage I training steps (the jitted step of ``imuhoi_jax.train.loop``) fed without
   and with the ``Prefetcher`` thread: time per step and the part of it spent waiting for data.
4. peak RSS of this process (everything above), and with ``--eager`` the peak RSS of a child that
   loads the whole split into memory the old way (``load_split(..., lazy=False)``) for comparison.

A benchmark, not a test: figures depend on the machine (and on its load: say so when quoting them).
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np

from imuhoi_jax.motion import dataset
from imuhoi_jax.train.loop import SAMPLER_KEYS, TrainConfig, _stage_fns, _strip

ROOT = Path(__file__).parent.parent


def rss_mb():
    """Current resident set size (MB), from /proc/self/statm."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def peak_rss_mb(who=resource.RUSAGE_SELF):
    return resource.getrusage(who).ru_maxrss / 1024  # KiB on Linux


def run_steps(step_fn, state, next_batch, steps):
    """-> (state, s per step, s per step waiting for data), the first (compiling) step excluded."""
    batch = next_batch()
    state, loss, _ = step_fn(state, batch)
    jax.block_until_ready(loss)
    wait = 0.0
    t0 = time.perf_counter()
    for _ in range(steps):
        t1 = time.perf_counter()
        batch = next_batch()
        wait += time.perf_counter() - t1
        state, loss, _ = step_fn(state, batch)
        jax.block_until_ready(loss)
    return state, (time.perf_counter() - t0) / steps, wait / steps


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="dataset folder (manifest.json + schema-1 files)")
    ap.add_argument("--model", choices=("tiny", "default"), default="tiny",
                    help="tiny (experiments/configs/tiny.json sizes: the step is cheap, the feed shows) or default")
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--window", type=int, default=120)
    ap.add_argument("--cache-mb", type=float, default=256.0)
    ap.add_argument("--feed-batches", type=int, default=100)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--reread-sequences", type=int, default=400, help="sequences of the two-epoch feed measurement")
    ap.add_argument("--eager", action="store_true", help="also measure loading the split into memory (child process)")
    ap.add_argument("--json", help="write the figures here")
    a = ap.parse_args()

    out = {"data": str(a.data), "batch_size": a.batch_size, "window": a.window, "cache_mb": a.cache_mb,
           "model": a.model, "platform": jax.devices()[0].platform}
    t0 = time.perf_counter()
    seqs = dataset.load_split(a.data, "train", lazy=True, cache_mb=a.cache_mb)
    out["index_s"] = time.perf_counter() - t0
    n_frames = sum(s.n_frames for s in seqs)
    out["n_sequences"], out["hours"] = len(seqs), n_frames / seqs[0].fps / 3600
    out["disk_mb"] = sum(s.path.stat().st_size for s in seqs) / 2**20
    print(f"{len(seqs)} train sequences, {out['hours']:.2f} h, {out['disk_mb']:.0f} MB on disk; "
          f"index (headers only) {out['index_s']:.1f} s; RSS {rss_mb():.0f} MB")

    sampler = dataset.WindowSampler(seqs, a.batch_size, a.window, seed=0, keys=SAMPLER_KEYS)
    sampler.next_batch()
    t0 = time.perf_counter()
    for _ in range(a.feed_batches):
        sampler.next_batch()
    dt = time.perf_counter() - t0
    out["feed_windows_per_s"] = a.feed_batches * a.batch_size / dt
    cache = seqs[0]._cache
    print(f"feed: {out['feed_windows_per_s']:.0f} windows/s ({a.feed_batches} batches of {a.batch_size}, "
          f"one thread; cache {cache.nbytes / 2**20:.0f} MB, {cache.hits} hits / {cache.misses} misses); "
          f"RSS {rss_mb():.0f} MB, peak {peak_rss_mb():.0f} MB")

    # epoch 1 validates every file it reads; later epochs read only the sampler's arrays of files
    # already checked: measured on the first --reread-sequences files with a cache smaller than them
    sub_cache = dataset.SequenceCache(64)
    sub = [dataset.SequenceFile(s.path, sub_cache) for s in seqs[: a.reread_sequences]]
    sub_sampler = dataset.WindowSampler(sub, a.batch_size, a.window, seed=0, keys=SAMPLER_KEYS)
    for epoch in (1, 2):
        n = sub_sampler.batches_per_epoch()
        t0 = time.perf_counter()
        for _ in range(n):
            sub_sampler.next_batch()
        out[f"feed_epoch{epoch}_windows_per_s"] = n * a.batch_size / (time.perf_counter() - t0)
    sub_sampler.next_batch()  # into epoch 3: the two epochs are complete
    print(f"feed over {len(sub)} sequences ({sum(x.n_frames for x in sub) / sub[0].fps / 3600:.2f} h), cache 64 MB "
          f"({sub_cache.hits} hits / {sub_cache.misses} misses): epoch 1 (validating reads) "
          f"{out['feed_epoch1_windows_per_s']:.0f} windows/s, epoch 2 (checked files, sampler keys only) "
          f"{out['feed_epoch2_windows_per_s']:.0f} windows/s")
    del sub, sub_sampler, sub_cache

    d = json.loads((ROOT / "experiments" / "configs" / "tiny.json").read_text())
    tcfg = TrainConfig(dataset=str(a.data), batch_size=a.batch_size, window=a.window,
                       model=d["model"] if a.model == "tiny" else {})
    mcfg = tcfg.network_config()
    tx, step_fn, _ = _stage_fns(mcfg, json.dumps(tcfg.to_dict(), sort_keys=True), "1")
    from imuhoi_jax.model.pipeline import init_params

    params = init_params(jax.random.PRNGKey(0), mcfg)
    state = {"params": params, "opt_state": tx.init(params), "step": np.int32(0),
             "rng": jax.random.key_data(jax.random.PRNGKey(0)), "best_params": params,
             "best_val": np.float32(np.inf)}  # fmt: skip
    state, step_s, wait_s = run_steps(step_fn, state, lambda: _strip(sampler.next_batch()), a.steps)
    out["no_prefetch"] = {"s_per_step": step_s, "wait_s_per_step": wait_s}
    print(f"train (stage I, {a.model} model), no prefetch: {step_s * 1e3:.0f} ms/step, waiting for data "
          f"{wait_s * 1e3:.0f} ms/step ({100 * wait_s / step_s:.0f} %); RSS {rss_mb():.0f} MB, peak {peak_rss_mb():.0f} MB")
    with dataset.Prefetcher(sampler, depth=2, transform=_strip) as feed:
        state, step_s, wait_s = run_steps(step_fn, state, lambda: feed.next()[0], a.steps)
    out["prefetch"] = {"s_per_step": step_s, "wait_s_per_step": wait_s}
    print(f"train (stage I, {a.model} model), prefetch thread: {step_s * 1e3:.0f} ms/step, waiting for data "
          f"{wait_s * 1e3:.0f} ms/step ({100 * wait_s / step_s:.0f} %); "
          f"{a.batch_size / step_s:.0f} windows/s trained; RSS {rss_mb():.0f} MB")
    out["peak_rss_mb"] = peak_rss_mb()
    print(f"peak RSS (index + feed + training, lazy reading): {out['peak_rss_mb']:.0f} MB")

    if a.eager:
        code = ("import resource, sys; from imuhoi_jax.motion import dataset; s = dataset.load_split(sys.argv[1], 'train'); "
                "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)")
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-c", code, str(a.data)], capture_output=True, text=True, check=True,
                           env={**os.environ, "PYTHONPATH": str(ROOT)})
        out["eager_load_s"] = time.perf_counter() - t0
        out["eager_peak_rss_mb"] = float(r.stdout.strip().splitlines()[-1])
        print(f"for comparison, the whole split in memory (load_split lazy=False): peak RSS "
              f"{out['eager_peak_rss_mb']:.0f} MB, {out['eager_load_s']:.0f} s to load")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
