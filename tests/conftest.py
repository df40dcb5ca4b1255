"""Settings shared by the whole test session (issue 16: the suite in half the time).

Compilation, not execution, is what the suite spends its time on (tiny models, short
sequences): XLA's backend optimisations are switched off for the tests
(``jax_disable_most_optimizations``, exported as ``JAX_DISABLE_MOST_OPTIMIZATIONS=1`` so that the
CLI tests' subprocesses get it too), which cuts the CPU time of a compile by about 40 % and
leaves the numbers equal to float32 rounding (every assertion keeps its tolerance); so are XLA:CPU's
fusion emitters (``TEST_XLA_FLAGS``, added to ``XLA_FLAGS``).
``IMUHOI_TEST_FULL_XLA=1`` runs the suite with the optimising compiler instead.

``make test`` spreads the test files over 2 processes (pytest-xdist, ``--dist loadfile``: the tests
of one file share a process, so its module-scoped fixtures and compiled programs are built once).
It deselects the tests marked ``slow`` (training runs); ``make test-all`` (CI) runs them too.

The session shares one persistent XLA compilation cache (a temporary folder, removed at the end,
handed to the xdist workers and every subprocess through ``JAX_COMPILATION_CACHE_DIR``): the CLI
tests' subprocesses and the distributed tests' workers compile many programs that another process
of the session already compiled. The cache stores executables, never results, so every test
still computes what it asserts. A cache you export yourself is used and kept;
``IMUHOI_TEST_NO_CACHE=1`` compiles everything afresh (and sets ``IMUHOI_NO_COMPILATION_CACHE=1``,
so that the ``imuhoi`` commands the tests run do not use the user's default cache either).
"""

from __future__ import annotations

import os
import shutil
import tempfile

# XLA:CPU's fusion emitters off too: the joint training step of the tiny config has ~2700
# fusions, and the older loop emitters generate their kernels faster (the four curriculum stages'
# XLA compilation: 52 s -> 34 s on the 2-core AMD EPYC)
TEST_XLA_FLAGS = ("--xla_cpu_use_fusion_emitters=false",)
if not os.environ.get("IMUHOI_TEST_FULL_XLA"):
    os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")
    _flags = os.environ.get("XLA_FLAGS", "").split()
    os.environ["XLA_FLAGS"] = " ".join(_flags + [f for f in TEST_XLA_FLAGS if f not in _flags])

# one cache for the whole session: the first process to get here (the xdist controller, or
# pytest itself without xdist) makes the folder; the workers and subprocesses inherit the variable
_OWN_CACHE = None
if os.environ.get("IMUHOI_TEST_NO_CACHE"):
    # and the `imuhoi` commands the tests run (in process or as subprocesses) must not fall back on
    # the user's own persistent cache (imuhoi_jax.jitcache, on by default)
    os.environ["IMUHOI_NO_COMPILATION_CACHE"] = "1"
elif not os.environ.get("JAX_COMPILATION_CACHE_DIR"):
    _OWN_CACHE = tempfile.mkdtemp(prefix="imuhoi-test-xla-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _OWN_CACHE
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.3")
    # a size bound makes jax lock the folder (filelock) around reads and writes: processes of the
    # session write and read the same entries concurrently
    os.environ.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(8 << 30))
    # an entry another process is writing reads as an error: jax warns and compiles instead. The
    # CLI tests' subprocesses must print only what a user (who has no such cache) would see
    os.environ["PYTHONWARNINGS"] = ",".join(filter(None, [os.environ.get("PYTHONWARNINGS", ""), *(
        f"ignore:Error {verb} persistent compilation cache entry" for verb in ("reading", "writing"))]))  # fmt: skip

import jax  # noqa: E402

jax.config.update("jax_disable_most_optimizations", os.environ.get("JAX_DISABLE_MOST_OPTIMIZATIONS") == "1")

# The longest files start first (the order of their summed --durations=0), so that with 2 processes
# no long file is left to run alone at the end (longest-processing-time-first); the order inside a
# file is unchanged.
LONGEST_FIRST = ("test_distributed.py", "test_train.py", "test_fast_paths.py", "test_model.py", "test_baselines.py",
                 "test_bvh.py", "test_calibration.py", "test_stream.py", "test_analysis.py", "test_geometry.py",
                 "test_sensors.py", "test_synth.py", "test_evaluate.py", "test_body_model.py")  # fmt: skip


def pytest_unconfigure(config):
    if _OWN_CACHE is not None and not hasattr(config, "workerinput"):  # the process that made it
        shutil.rmtree(_OWN_CACHE, ignore_errors=True)


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda it: rank.get(it.path.name, len(rank)))  # stable: keeps each file's order
