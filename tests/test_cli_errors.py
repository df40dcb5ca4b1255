"""Every `imuhoi` subcommand on bad input: one line on stderr, exit status 2, no traceback, and no
output left behind (issue 16).

Each process imports JAX (seconds on the 2-core machine), so the cases run in two subprocesses:
a driver that calls ``imuhoi_jax.cli.main`` (what the console script runs) once per case with
file descriptor 2 redirected to a file per case, and the console entry itself
(``python -m imuhoi_jax.cli``) on a truncated checkpoint, where orbax's orphaned reads used to
print ``RuntimeError: Event loop is closed`` tracebacks at interpreter exit.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from imuhoi_jax.io import data
from imuhoi_jax.motion import dataset

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "weights" / "imuhoi-synth-v1"

DRIVER = textwrap.dedent('''
    import json, os, sys
    from imuhoi_jax import cli

    cases = json.load(open(sys.argv[1]))
    results = []
    for i, argv in enumerate(cases):
        path = sys.argv[2] + f".{i}"
        sys.stderr.flush()
        saved = os.dup(2)
        with open(path, "w") as f:
            os.dup2(f.fileno(), 2)
            try:
                rc = cli.main(argv)
            except BaseException as e:  # a case that escapes main is a failure, recorded
                rc = f"escaped {type(e).__name__}: {e}"
            sys.stderr.flush()
            os.dup2(saved, 2)
        os.close(saved)
        results.append({"argv": argv, "rc": rc, "stderr": open(path).read()})
    json.dump(results, open(sys.argv[2], "w"))
''')


def _env():
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("IMUHOI_TRACEBACK", None)
    return env


def _corrupt_weights(dst: Path, how: str) -> Path:
    """A copy of the shipped weights with its array files truncated to half or removed."""
    shutil.copytree(SHIPPED, dst)
    for f in (dst / "params" / "ocdbt.process_0" / "d").iterdir():
        if how == "truncate":
            os.truncate(f, f.stat().st_size // 2)
        else:
            f.unlink()
    return dst


def _assert_clean_failure(res, must_not_exist=()):
    argv, err = res["argv"], res["stderr"]
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert res["rc"] == 2, (argv, res["rc"], err)
    assert "Traceback" not in err, (argv, err)
    assert len(lines) == 1, (argv, err)
    assert lines[0].startswith("imuhoi"), (argv, err)  # says which command failed
    for p in must_not_exist:
        assert not os.path.lexists(p), (argv, p)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli_errors")
    seq = dataset.make_sequence(3, 2.0, name="good")
    data.save_sequence(seq, d / "good.npz")
    raw = (d / "good.npz").read_bytes()
    (d / "truncated.npz").write_bytes(raw[: len(raw) // 3])
    arrays = data.sequence_to_arrays(seq)
    np.savez(d / "schema2.npz", **{**arrays, "schema": np.int64(2)})
    (d / "notjson.json").write_text("{not json")
    (d / "unknown_key.json").write_text(json.dumps({"no_such_setting": 1}))
    dataset.build_dataset(d / "ds", 0, 0, 1, 0, seed=0, progress=False)
    (d / "a_file").write_text("x")
    return d


@pytest.mark.skipif(not SHIPPED.is_dir(), reason="needs the shipped weights folder")
def test_every_subcommand_fails_cleanly(inputs, tmp_path):
    d, t = inputs, tmp_path
    bad_w = _corrupt_weights(t / "w_truncated", "truncate")
    good, trunc, schema2 = str(d / "good.npz"), str(d / "truncated.npz"), str(d / "schema2.npz")
    cases = [  # (argv, paths that must not exist afterwards)
        (["no-such-command"], []),
        (["eval"], []),  # required arguments missing: argparse, one line
        (["synth", "--out", f"{t}/s1/ds", "--n-train", "-1", "--n-val", "0", "--n-test", "0", "--n-long", "0"],
         [f"{t}/s1"]),
        (["synth", "--out", str(d / "ds"), "--n-train", "1", "--n-val", "0", "--n-test", "0", "--n-long", "0"], []),
        (["synth", "--out", str(d / "a_file"), "--n-train", "1", "--n-val", "0", "--n-test", "0", "--n-long", "0"],
         []),
        (["eval", "--weights", f"{t}/nowhere", "--data", str(d / "ds"), "--out", f"{t}/e1/e.json"], [f"{t}/e1"]),
        (["eval", "--weights", str(bad_w), "--data", str(d / "ds"), "--out", f"{t}/e2.json"], [f"{t}/e2.json"]),
        (["eval", "--weights", str(SHIPPED), "--data", f"{t}/nodata", "--out", f"{t}/e3.json"], [f"{t}/e3.json"]),
        (["eval", "--weights", str(SHIPPED), "--data", str(d / "ds"), "--out", f"{t}/e4.txt"], [f"{t}/e4.txt"]),
        (["infer", "--weights", str(SHIPPED), "--input", trunc, "--out", f"{t}/i1.npz"], [f"{t}/i1.npz"]),
        (["infer", "--weights", str(SHIPPED), "--input", schema2, "--out", f"{t}/i2.npz"], [f"{t}/i2.npz"]),
        (["infer", "--weights", str(bad_w), "--input", good, "--out", f"{t}/i3.npz"], [f"{t}/i3.npz"]),
        (["infer", "--weights", f"{t}/nowhere", "--input", good, "--out", f"{t}/i4.npz"], [f"{t}/i4.npz"]),
        (["analyze", "--weights", str(SHIPPED), "--input", f"{t}/none.npz", "--out", f"{t}/a1"], [f"{t}/a1"]),
        (["analyze", "--weights", str(bad_w), "--input", good, "--out", f"{t}/a2"], [f"{t}/a2"]),
        (["analyze", "--input", good, "--window", "0", "--out", f"{t}/a3"], [f"{t}/a3"]),
        (["render", "--input", f"{t}/none.npz", "--out", f"{t}/r1/r.gif"], [f"{t}/r1"]),
        (["render", "--input", trunc, "--out", f"{t}/r2.gif"], [f"{t}/r2.gif"]),
        (["render", "--input", good, "--out", f"{t}/r3.avi"], [f"{t}/r3.avi"]),
        (["train", "--config", f"{t}/none.json", "--workdir", f"{t}/tw1"], [f"{t}/tw1"]),
        (["train", "--config", str(d / "notjson.json"), "--workdir", f"{t}/tw2"], [f"{t}/tw2"]),
        (["train", "--config", str(d / "unknown_key.json"), "--workdir", f"{t}/tw3"], [f"{t}/tw3"]),
        (["convert", "omomo", "--root", f"{t}/no_omomo", "--out", f"{t}/c1", "--quiet"], [f"{t}/c1"]),
        (["convert", "behave", "--root", str(d), "--out", f"{t}/c2", "--quiet"], [f"{t}/c2"]),
        (["bench", "--config", f"{t}/none.json", "--json", f"{t}/b1.json"], [f"{t}/b1.json"]),
        (["bench", "--config", str(d / "notjson.json"), "--json", f"{t}/b2.json"], [f"{t}/b2.json"]),
        (["demo", "--out", f"{t}/demo1", "--n-test", "-1", "--no-progress"], [f"{t}/demo1"]),
    ]
    (t / "cases.json").write_text(json.dumps([c for c, _ in cases]))
    (t / "driver.py").write_text(DRIVER)
    p = subprocess.run([sys.executable, str(t / "driver.py"), str(t / "cases.json"), str(t / "results.json")],
                       env=_env(), capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    # nothing outside the cases either (e.g. orbax callbacks at interpreter exit)
    assert "Traceback" not in p.stderr, p.stderr[-3000:]
    results = json.loads((t / "results.json").read_text())
    assert len(results) == len(cases)
    failed = []
    for res, (_, gone) in zip(results, cases):
        try:
            _assert_clean_failure(res, gone)
        except AssertionError as e:
            failed.append(str(e))
    assert not failed, "\n".join(failed)
    # a dataset folder that existed before a failed command is left alone
    assert (d / "ds" / data.MANIFEST).is_file() and (d / "a_file").read_text() == "x"


@pytest.mark.skipif(not SHIPPED.is_dir(), reason="needs the shipped weights folder")
def test_truncated_checkpoint_console_entry(inputs, tmp_path):
    """The process itself (exit included) prints one line: no orbax 'Event loop is closed'."""
    bad_w = _corrupt_weights(tmp_path / "w_missing_arrays", "remove")
    out = tmp_path / "pred.npz"
    p = subprocess.run([sys.executable, "-m", "imuhoi_jax.cli", "infer", "--weights", str(bad_w),
                        "--input", str(inputs / "good.npz"), "--out", str(out)],
                       env=_env(), capture_output=True, text=True, timeout=300)
    _assert_clean_failure({"argv": "infer truncated", "rc": p.returncode, "stderr": p.stderr}, [out])
    assert "params" in p.stderr and str(bad_w) in p.stderr  # names the folder


# one command per process, as the console script runs: jax reads the cache settings when its
# first program compiles
CACHE_DRIVER = textwrap.dedent('''
    import sys

    import imuhoi_jax.commands.weights as weights
    from imuhoi_jax import cli

    def compile_one(args):  # a command that compiles one program
        import jax
        import jax.numpy as jnp

        jax.jit(lambda x: jnp.sin(x) @ x.T)(jnp.ones((8, 8))).block_until_ready()
        return 0

    weights.main = compile_one
    sys.exit(cli.main(sys.argv[1:]))
''')


@pytest.mark.parametrize("flag", [[], ["--no-compilation-cache"]], ids=["user-dir", "no-cache"])
def test_compilation_cache_keeps_a_users_dir_and_the_flag_turns_it_off(tmp_path, flag):
    """A ``JAX_COMPILATION_CACHE_DIR`` the user set receives the command's compiled program and the
    default folder (under XDG_CACHE_HOME) is not made; ``imuhoi --no-compilation-cache`` writes
    nothing, not even into the user's folder (imuhoi_jax/jitcache.py)."""
    user, xdg = tmp_path / "user-cache", tmp_path / "xdg"
    user.mkdir()
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("JAX_COMPILATION_CACHE", "JAX_PERSISTENT_CACHE", "IMUHOI_NO_COMPILATION_CACHE"))}
    env.update(JAX_PLATFORMS="cpu", JAX_COMPILATION_CACHE_DIR=str(user), XDG_CACHE_HOME=str(xdg),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0", JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0",
               PYTHONPATH=str(ROOT))  # fmt: skip
    r = subprocess.run([sys.executable, "-c", CACHE_DRIVER, *flag, "weights"], env=env, capture_output=True, text=True,
                       timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    written = [p.name for p in user.rglob("*") if p.is_file()]
    if flag:
        assert written == []
    else:
        assert any(n.startswith("jit_") for n in written), written
    assert not xdg.exists()
