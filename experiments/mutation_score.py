"""Mutation score of the modules issue 31 names (a benchmark, not a CI gate; docs/testing.md).

For each module: a copy of the repository at a commit (default HEAD, `git archive`) under
``--work`` (default ``imuhoi-mutmut/<module>`` in the system's temporary folder), a ``setup.cfg`` ``[mutmut]`` section written
there only (the checkout's pyproject.toml and setup.cfg are never touched), ``mutmut run`` on the
named functions with only that module's fast tests (JAX on the CPU), then the score per function
from mutmut's own records:

    score = killed / (killed + survived + no tests + timeout + suspicious)

(a mutant no selected test reaches counts as a survivor). Survivors are listed with the line
they change (``--show`` prints mutmut's diff of each). Runs stop at ``--budget-s`` per module and
report what was decided by then.

    .venv/bin/python experiments/mutation_score.py                      # all three modules
    .venv/bin/python experiments/mutation_score.py stage3 --max-children 2 --budget-s 900
    .venv/bin/python experiments/mutation_score.py rest_pose --rev HEAD --show
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MUTMUT = Path(sys.executable).with_name("mutmut")

# module -> (file, functions scored (None: every function of the file), test files, pytest -k or "")
MODULES = {
    "stage3": ("imuhoi_jax/model/stage3.py", ("gate_logits", "gate_weights", "fuse_update", "fuse_sequence"),
               ("tests/test_model.py",),
               "(fk_branch or imu_branch or gate_follows or one_frame_and or gate_contact_cap or gate_branch_target)"
               " and not reaches"),
    "rest_pose": ("imuhoi_jax/motion/rest_pose.py", None,
                  ("tests/test_rest_pose.py", "tests/test_mutation_kills.py", "tests/test_bvh.py"),
                  "rest or bandai or tpose or cmu or sparse or hand or zero"),
    "bvh_translation": ("imuhoi_jax/io/bvh_translation.py", None,
                        ("tests/test_bvh.py", "tests/test_mutation_kills.py"),
                        "translation or additive or bandai or sparse or round_trip or mixed"),
    "retarget": ("imuhoi_jax/motion/retarget.py", None,
                 ("tests/test_bvh.py", "tests/test_mutation_kills.py", "tests/test_rest_pose.py"),
                 "not shared and not parser_never_crashes and not cli"),
}  # fmt: skip

STATUS = {1: "killed", 3: "killed", 0: "survived", 5: "no tests", 33: "no tests", 34: "skipped", 36: "timeout",
          37: "killed", -24: "timeout", 24: "timeout", 152: "timeout", 255: "timeout", None: "not checked"}  # fmt: skip


def _copy(rev: str, dest: Path):
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=tar, check=True)


def _config(dest: Path, path: str, tests, k: str):
    lines = ["[mutmut]", "source_paths = imuhoi_jax", f"only_mutate = {path}",
             "pytest_add_cli_args_test_selection =", *(f"    {t}" for t in tests),
             "pytest_add_cli_args =", "    -p", "    no:cacheprovider", "    -x"]  # fmt: skip
    if k:
        lines += ["    -k", f"    {k}"]
    # a fresh interpreter per mutant: a forked child would reuse the parent's jit traces of the
    # unmutated code
    lines += ["process_isolation = spawn"]
    (dest / "setup.cfg").write_text("\n".join(lines) + "\n")


def _records(dest: Path, path: str) -> dict:
    meta = dest / "mutants" / (path + ".meta")
    return json.loads(meta.read_text()) if meta.exists() else {"exit_code_by_key": {}}


def score(module: str, rev: str, work: Path, max_children: int, budget_s: float, show: bool) -> dict:
    path, functions, tests, k = MODULES[module]
    dest = work / module
    _copy(rev, dest)
    _config(dest, path, tests, k)
    mod = path[:-3].replace("/", ".")
    # mutmut's names: x_ + the function's (methods: xǁClassǁmethod)
    names = [f"{mod}.x_{f}__mutmut_*" for f in functions] if functions else [f"{mod}.*"]
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH="")
    t0 = time.time()
    proc = subprocess.Popen([str(MUTMUT), "run", "--max-children", str(max_children), *names], cwd=dest, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip
    try:
        _, err = proc.communicate(timeout=budget_s)
        finished = proc.returncode == 0
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGTERM)
        _, err = proc.communicate()
        finished = False
    codes = _records(dest, path)["exit_code_by_key"]
    per = {}
    for key, code in codes.items():
        fn = key.split(".")[-1].split("__mutmut_")[0][2:]  # x_gate_weights__mutmut_3 -> gate_weights
        if functions and fn not in functions:
            continue
        per.setdefault(fn, {}).setdefault(STATUS.get(code, "suspicious"), []).append(key)
    rows = {}
    for fn in functions or sorted(per):
        st = per.get(fn, {})
        decided = sum(len(v) for s, v in st.items() if s not in ("not checked", "skipped"))
        killed = len(st.get("killed", []))
        rows[fn] = {"killed": killed, "decided": decided, "not_checked": len(st.get("not checked", [])),
                    "survivors": sorted(st.get("survived", []) + st.get("no tests", []) + st.get("timeout", [])
                                        + st.get("suspicious", []))}  # fmt: skip
    killed = sum(r["killed"] for r in rows.values())
    decided = sum(r["decided"] for r in rows.values())
    out = {"module": module, "file": path, "rev": rev, "finished": finished, "wall_s": round(time.time() - t0, 1),
           "killed": killed, "decided": decided, "score": round(killed / decided, 3) if decided else None,
           "functions": rows}  # fmt: skip
    if not finished and err:
        out["stderr_tail"] = err[-2000:]
    if show:
        for r in rows.values():
            for name in r["survivors"]:
                d = subprocess.run([str(MUTMUT), "show", name], cwd=dest, env=env, capture_output=True, text=True)
                print(d.stdout)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("modules", nargs="*", default=list(MODULES), choices=list(MODULES))
    ap.add_argument("--rev", default="HEAD", help="the commit to score (git archive; default HEAD)")
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "imuhoi-mutmut")
    ap.add_argument("--max-children", type=int, default=2)
    ap.add_argument("--budget-s", type=float, default=1800.0, help="per module")
    ap.add_argument("--show", action="store_true", help="print each survivor's diff")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    results = []
    for m in args.modules:
        r = score(m, args.rev, args.work, args.max_children, args.budget_s, args.show)
        results.append(r)
        pct = "n/a" if r["score"] is None else f"{100 * r['score']:.1f} %"
        print(f"{m:10s} {pct:>8s}  ({r['killed']} of {r['decided']} mutants killed, "
              f"{'finished' if r['finished'] else 'stopped at the budget'}, {r['wall_s']:.0f} s)")  # fmt: skip
        for fn, row in r["functions"].items():
            print(f"    {fn:22s} {row['killed']:3d} / {row['decided']:3d}"
                  + (f"  ({row['not_checked']} not run)" if row["not_checked"] else ""))  # fmt: skip
            for s in row["survivors"]:
                print(f"        survived: {s}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
