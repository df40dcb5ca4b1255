"""Data parallel and multi-process training (imuhoi_jax.train.distributed, issue 15) and on-demand reading.

The sharded runs happen in subprocesses: ``--xla_force_host_platform_device_count`` must be set
before JAX starts, and ``jax.distributed`` joins a process for its lifetime. References: the same
training on one device (the code path every other test uses), compared leaf by leaf.

- 2 devices, global batch = the config's, gives the 1-device parameters (<= 1e-5);
- a 2-device run killed inside stage 1 and resumed is bit-identical to the uninterrupted one;
- two processes on 127.0.0.1 (jax.distributed, one CPU device each) give the 1-device parameters;
- windows read on demand through a small cache, per-process row shares and the prefetching thread
  give exactly the in-memory sampler's batches and states.
"""

import json
import os
import socket
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np
import pytest

from imuhoi_jax.io import data
from imuhoi_jax.motion import dataset
from imuhoi_jax.train.loop import SAMPLER_KEYS, TrainConfig

ROOT = Path(__file__).parent.parent
TINY = ROOT / "experiments" / "configs" / "tiny.json"
# stage 1 trains with stages 2 and 3 frozen (the partitioned optimizer under sharding), then every
# process fits the contact temperature; the smallest stage program (docs/testing.md)
STAGE = "1"
TIMEOUT_S = 900

# runs in a fresh interpreter: argv[1] = JSON {"config", "stages", "out", "dist" (optional: coordinator,
# num_processes, process_id), "jobs": [[name, workdir, train kwargs (+ "config": overrides)], ...]}
WORKER = textwrap.dedent("""
    import json, sys
    import numpy as np
    a = json.loads(sys.argv[1])
    from imuhoi_jax.train import distributed
    if a.get("dist"):
        distributed.initialize(*a["dist"])
    import jax
    from imuhoi_jax.train.loop import TrainConfig, train
    out = {}
    for name, workdir, kw in a["jobs"]:
        c = TrainConfig.from_dict({**a["config"], **kw.pop("config", {})})
        try:
            p = train(c, workdir, stages=tuple(a["stages"]), progress=False, **kw)
        except ValueError as e:
            out[name + "/error"] = np.array(str(e))
            continue
        for path, leaf in jax.tree_util.tree_flatten_with_path(p)[0]:
            out[name + "/" + jax.tree_util.keystr(path)] = distributed.to_host(leaf)
    out["n_devices"] = np.array(jax.device_count())
    if distributed.is_primary():
        np.savez(a["out"], **out)
""")


def _run_workers(args_list, env_extra):
    """Run one WORKER process per args dict (concurrently) and wait for all of them."""
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "XLA_FLAGS": _xla_flags(), **env_extra}
    if any(a.get("dist") for a in args_list):
        # the session's compilation cache (tests/conftest.py) is of no use to jax.distributed
        # workers: their programs have other cache keys than any single-process one (measured: no
        # hits), so it would only add writes. jax's sharing of one process's binaries with the
        # other (JAX_SHARE_BINARY_BETWEEN_HOSTS, which needs the cache) broke the CPU collectives:
        # "Gloo context initialization failed: DEADLINE_EXCEEDED" (jax 0.10.2)
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
    # output to files, not pipes: a worker blocked on a full pipe that nobody reads yet would stall
    # the others inside a collective
    logs = [tempfile.TemporaryFile(mode="w+") for _ in args_list]
    procs = [subprocess.Popen([sys.executable, "-c", WORKER, json.dumps(a)], env=env, cwd=ROOT, stdout=log,
                              stderr=subprocess.STDOUT, text=True) for a, log in zip(args_list, logs)]  # fmt: skip
    try:
        for p in procs:
            p.wait(timeout=TIMEOUT_S)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    for p, log in zip(procs, logs):
        log.seek(0)
        assert p.returncode == 0, f"worker failed (rc {p.returncode}):\n{log.read()[-4000:]}"
        log.close()


def _xla_flags(*extra):
    """The session's XLA flags (tests/conftest.py) less any host device count, plus ``extra``."""
    kept = [f for f in os.environ.get("XLA_FLAGS", "").split() if not f.startswith("--xla_force_host_platform_device_count")]
    return " ".join(kept + list(extra))


def _load(path):
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _params(res, name):
    return {k.split("/", 1)[1]: v for k, v in res.items() if k.startswith(name + "/")}


def _max_diff(a, b):
    assert a.keys() == b.keys() and a
    return max(float(np.max(np.abs(a[k].astype(np.float64) - b[k].astype(np.float64)))) for k in a)


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny config with 3 steps of stage 1 (stages 2 and 3 frozen), on a tiny dataset built once."""
    root = tmp_path_factory.mktemp("dist")
    d = json.loads(TINY.read_text())
    s = d["synth"]
    dataset.build_dataset(root / "data", s["n_train"], s["n_val"], 0, 0, s["seed"], progress=False)
    d.update(dataset=str(root / "data"), stages={STAGE: {"steps": 3, "lr": 1e-3}})
    return TrainConfig.from_dict(d).to_dict(), root


@pytest.fixture(scope="module")
def two_devices(tiny):
    """One process with 2 host devices: 1 device, 2 devices, 2 devices killed at step 2 + resumed."""
    cfg, root = tiny
    w = root / "two_devices"
    jobs = [["bad", str(w / "bad"), {"devices": 2, "config": {"batch_size": 3}}],  # not divisible over 2 devices
            ["one", str(w / "one"), {}], ["two", str(w / "two"), {"devices": 2}],
            ["killed", str(w / "resumed"), {"devices": "all", "stop_after": 2}],
            ["resumed", str(w / "resumed"), {"devices": 2, "resume": True}]]
    args = {"config": cfg, "stages": [STAGE], "out": str(w / "out.npz"), "jobs": jobs}
    _run_workers([args], {"XLA_FLAGS": _xla_flags("--xla_force_host_platform_device_count=2")})
    return _load(w / "out.npz"), w


@pytest.mark.slow
def test_two_devices_match_one_device(two_devices):
    res, w = two_devices
    assert int(res["n_devices"]) == 2
    one, two = _params(res, "one"), _params(res, "two")
    assert _max_diff(one, two) <= 1e-5
    assert _max_diff(two, _params(_load_npz_weights(w / "two" / "weights"), "w")) == 0.0  # saved = returned
    assert not all(np.array_equal(one[k], v) for k, v in _params(res, "killed").items())


def _load_npz_weights(folder):
    import jax

    from imuhoi_jax.io.checkpoint import load_weights

    p, _ = load_weights(folder)
    return {"w/" + jax.tree_util.keystr(k): np.asarray(v) for k, v in jax.tree_util.tree_flatten_with_path(p)[0]}


@pytest.mark.slow
def test_two_devices_killed_and_resumed_is_bit_identical(two_devices):
    res, w = two_devices
    two, resumed = _params(res, "two"), _params(res, "resumed")
    assert two.keys() == resumed.keys()
    assert all(np.array_equal(two[k], resumed[k]) for k in two)
    recs = [json.loads(x) for x in (w / "resumed" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in recs if r["kind"] == "train" and r["stage"] == STAGE] == [1, 2, 3]  # no duplicate lines


@pytest.mark.slow
def test_batch_not_divisible_by_devices_is_an_error(two_devices):
    res, _ = two_devices
    msg = str(res["bad/error"])
    assert "batch_size 3" in msg and "2 devices" in msg


@pytest.mark.slow
def test_two_processes_match_one_process(tiny, two_devices):
    cfg, root = tiny
    w = root / "two_processes"
    port = _free_port()
    args = [{"config": cfg, "stages": [STAGE], "out": str(w / "out.npz"), "dist": [f"127.0.0.1:{port}", 2, i],
             "jobs": [["multi", str(w / "run"), {}]]} for i in range(2)]
    _run_workers(args, {"JAX_PLATFORMS": "cpu"})
    res = _load(w / "out.npz")
    assert int(res["n_devices"]) == 2
    one = _params(two_devices[0], "one")
    multi = _params(res, "multi")
    assert _max_diff(one, multi) <= 1e-5
    assert _max_diff(multi, _params(_load_npz_weights(w / "run" / "weights"), "w")) == 0.0
    # logs from process 0 only: one line per step, not two
    recs = [json.loads(x) for x in (w / "run" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in recs if r["kind"] == "train" and r["stage"] == STAGE] == [1, 2, 3]
    assert [r["kind"] for r in recs].count("temperature") == 1  # fitted after stage 1, logged once


# ------------------------------------------------------------------ on-demand reading (in process)
@pytest.fixture(scope="module")
def small_set(tiny):
    _, root = tiny
    return root / "data"


def _same_batches(a, b):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        assert a[k].dtype == b[k].dtype, k


def test_lazy_sampler_gives_the_in_memory_batches(small_set):
    eager = dataset.load_split(small_set, "train")
    lazy = dataset.load_split(small_set, "train", lazy=True, cache_mb=0.3)  # about one sequence
    assert [s.n_frames for s in lazy] == [s.n_frames for s in eager]
    assert all(s.fps == e.fps and s.name == e.name for s, e in zip(lazy, eager))
    a = dataset.WindowSampler(eager, 2, 60, seed=3, keys=SAMPLER_KEYS)
    b = dataset.WindowSampler(lazy, 2, 60, seed=3, keys=SAMPLER_KEYS)
    for _ in range(12):  # several epochs
        _same_batches(a.next_batch(), b.next_batch())
    cache = lazy[0]._cache
    assert cache.misses > len(lazy) and cache.nbytes <= max(cache.max_bytes, max(
        sum(x.nbytes for x in s.arrays().values()) for s in eager))  # evicted, bounded


def test_lazy_rereads_keep_the_schema_dtypes(small_set, tmp_path):
    """A file stored as float64 / uint8 (castable, valid) reads as float32 / bool on every read."""
    import shutil

    d = tmp_path / "wide"
    shutil.copytree(small_set, d)
    for name in data.load_manifest(d)["splits"]["train"]:
        arrays = dict(np.load(d / f"{name}.npz"))
        arrays.update(imu_acc=arrays["imu_acc"].astype(np.float64), contact=arrays["contact"].astype(np.uint8))
        data.write_npz(d / f"{name}.npz", arrays)
    a = dataset.WindowSampler(dataset.load_split(d, "train"), 2, 60, seed=2, keys=SAMPLER_KEYS)
    lazy = dataset.load_split(d, "train", lazy=True, cache_mb=0.3)
    b = dataset.WindowSampler(lazy, 2, 60, seed=2, keys=SAMPLER_KEYS)
    for _ in range(12):
        _same_batches(a.next_batch(), b.next_batch())
    assert lazy[0]._cache.misses > len(lazy)


def test_sampler_rows_are_the_process_share(small_set):
    seqs = dataset.load_split(small_set, "train", lazy=True)
    full = dataset.WindowSampler(seqs, 4, 60, seed=1, keys=SAMPLER_KEYS)
    parts = [dataset.WindowSampler(seqs, 4, 60, seed=1, keys=SAMPLER_KEYS, rows=r) for r in ((0, 2), (2, 4))]
    for _ in range(5):
        b = full.next_batch()
        p = [s.next_batch() for s in parts]
        _same_batches(b, {k: np.concatenate([p[0][k], p[1][k]]) for k in b})
        assert parts[0].state_dict() == full.state_dict()
    with pytest.raises(ValueError, match="rows"):
        dataset.WindowSampler(seqs, 4, 60, rows=(2, 6))


def test_prefetcher_yields_the_sampler_batches_and_states(small_set):
    seqs = dataset.load_split(small_set, "train", lazy=True)
    ref = dataset.WindowSampler(seqs, 2, 60, seed=5)
    feed_src = dataset.WindowSampler(seqs, 2, 60, seed=5)
    with dataset.Prefetcher(feed_src, depth=3) as feed:
        for _ in range(8):
            b, state = feed.next()
            _same_batches(ref.next_batch(), b)
            assert state == ref.state_dict()
    resumed = dataset.WindowSampler(seqs, 2, 60, seed=5)
    resumed.load_state_dict(state)  # the state handed out with a batch resumes right after it
    _same_batches(ref.next_batch(), resumed.next_batch())


def test_prefetcher_raises_the_thread_error(small_set, tmp_path):
    seqs = dataset.load_split(small_set, "train", lazy=True)
    sampler = dataset.WindowSampler(seqs, 2, 60, seed=0)

    def boom(b):
        raise RuntimeError("transform failed")

    feed = dataset.Prefetcher(sampler, transform=boom)
    with pytest.raises(RuntimeError, match="transform failed"):
        feed.next()
    feed.close()


def test_lazy_bad_header_names_file_and_key(small_set, tmp_path):
    import shutil

    d = tmp_path / "bad"
    shutil.copytree(small_set, d)
    name = data.load_manifest(d)["splits"]["train"][1]
    arrays = dict(np.load(d / f"{name}.npz"))
    arrays["imu_acc"] = arrays["imu_acc"][:, :5]
    data.write_npz(d / f"{name}.npz", arrays)
    with pytest.raises(ValueError, match=rf"{name}\.npz: key 'imu_acc' has shape .*expected \(T, 6, 3\)"):
        dataset.load_split(d, "train", lazy=True)
    arrays["imu_acc"] = np.zeros((3, 6, 3), np.float32)  # T differs from the other keys
    data.write_npz(d / f"{name}.npz", arrays)
    with pytest.raises(ValueError, match=rf"{name}\.npz: key '.*' has \d+ frames, expected T = 3"):
        dataset.load_split(d, "train", lazy=True)


# ------------------------------------------------------------------ CLI errors
@pytest.mark.parametrize("flags, msg", [
    (["--devices", "3"], "devices: asked for 3, but JAX sees 1"),
    (["--coordinator", "localhost"], "expected HOST:PORT"),
    (["--coordinator", "127.0.0.1:1", "--num-processes", "2", "--process-id", "2"], "process_id is 2"),
])  # fmt: skip
def test_cli_errors_are_one_line_exit_2(tmp_path, flags, msg):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    env.pop("XLA_FLAGS", None)
    r = subprocess.run([sys.executable, "-m", "imuhoi_jax.cli", "train", "--config", str(TINY), "--workdir",
                        str(tmp_path / "w"), *flags], env=env, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("imuhoi train: ") and msg in lines[0], r.stderr
    assert not (tmp_path / "w").exists()  # nothing written
