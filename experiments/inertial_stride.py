"""The inertial stride branch alone, on every test set (issue 30, item 3): no model, no training.

Reproduces: experiments/results/inertial_stride.json, "The inertial stride alone" in docs/results.md
"v4".

    .venv/bin/python experiments/inertial_stride.py [--json experiments/results/inertial_stride.json]

For each set (``experiments/make_test_sets.py`` writes them) the root track that
``physics.phys_sequence``'s ``root_vel`` integrates to from the true frame-0 root, against the
true root: ``metrics.path_ratio`` (0.5 s hops, frame-weighted) and ``metrics.speed_ratio_bands``,
over all sequences and over the walks (sequences with at least half of their 0.5 s hops at
>= 0.3 m/s). Two starts: S0 with zero ankle velocities (what a calibration and
``init_from_ground_truth``'s default give the model) and with the true frame-0 ankle velocities.
The figures do not depend on who walks: the branch has no parameters to learn a gait with.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

sys.path.insert(0, str(ROOT / "experiments"))

from diagnose_fusion import pad_to_bucket  # noqa: E402

from imuhoi_jax.evaluation import metrics
from imuhoi_jax.model import physics  # noqa: E402
from imuhoi_jax.motion.dataset import load_split  # noqa: E402

SETS = ("synth-2026", "real-test", "real-test-b", "bandai-val", "synth-2026-grasp", "real-test-grasp",
        "real-test-b-grasp")  # fmt: skip
_track = jax.jit(lambda a, o, oa, oo, v0: physics.phys_sequence(30.0, a, o, oa, oo, physics.init_state(v0))[1]["root_vel"])


def inertial_root(seq, true_start: bool) -> np.ndarray:
    """The inertial root track (T, 3) of one sequence, from its true frame-0 root."""
    T = seq.imu_acc.shape[0]
    v0 = (seq.joints[1, 7:9] - seq.joints[0, 7:9]) * seq.fps if true_start else np.zeros((2, 3))
    arrays = pad_to_bucket([np.asarray(getattr(seq, k), np.float32)
                            for k in ("imu_acc", "imu_ori", "obj_imu_acc", "obj_imu_ori")], T)  # one compile a bucket
    rv = np.asarray(_track(*arrays, v0.astype(np.float32)))[:T]
    return seq.root[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(rv[1:] / seq.fps, 0)], 0)


def is_walk(root, fps=30.0) -> bool:
    """At least half of the sequence's 0.5 s hops at >= 0.3 m/s (``metrics.hop_speed``)."""
    speed, defined = (np.asarray(a) for a in metrics.hop_speed(root, fps=fps))
    return bool(defined.any()) and float(np.mean(speed[defined] >= 0.3)) >= 0.5


def report(seqs, true_start: bool) -> dict:
    out = {}
    tracks = [(inertial_root(s, true_start), np.asarray(s.root)) for s in seqs]
    for label, sel in (("all", tracks), ("walks", [t for t in tracks if is_walk(t[1])])):
        if not sel:
            out[label] = None
            continue
        num = den = 0.0
        for p, g in sel:
            s, c = (float(x) for x in metrics.path_ratio(p, g))
            num, den = num + s, den + c
        out[label] = {"n_sequences": len(sel), "path_ratio": num / den if den else None,
                      "speed_ratio_bands": metrics.pooled_speed_ratio_bands([p for p, _ in sel], [g for _, g in sel])}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", default=str(ROOT / "runs"), help="the folder the test sets are in")
    ap.add_argument("--json", default=None, help="write the figures here")
    a = ap.parse_args()
    res = {}
    for name in SETS:
        d = Path(a.runs) / name
        if not (d / "manifest.json").exists():
            print(f"{name}: not there (experiments/make_test_sets.py writes it)")
            continue
        split = "val" if name == "bandai-val" else "test"
        seqs = load_split(d, split)
        res[name] = {"zero_start": report(seqs, False), "true_start": report(seqs, True)}
        for start in ("zero_start", "true_start"):
            for label, r in res[name][start].items():
                if r is None:
                    continue
                bands = ", ".join(f"{k} {v['ratio']:.2f} ({v['frames']})" for k, v in r["speed_ratio_bands"].items()
                                  if v["ratio"] is not None)  # fmt: skip
                print(f"{name:18s} {start:10s} {label:5s} {r['n_sequences']:3d} seq  path ratio "
                      f"{r['path_ratio']:.3f}  speed ratio per band: {bands}")  # fmt: skip
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
