"""v3 beside v4 and the physics ablations on every test set, standard and grasp-randomised (issue 30).

Reproduces: experiments/results/physics_report/ (README.md and one JSON per model and set), the
grasp-set table of docs/results.md "v4" and the grasp tables of weights/imuhoi-v[34]-*/README.md.

    .venv/bin/python experiments/physics_report.py --out experiments/results/physics_report \\
        --weights imuhoi-v3-cmu runs/v4cmu/weights \\
        --ablation "v3-cmu + lever arm=imuhoi-v3-cmu:phys_fk_offset=true" \\
        --ablation "v4-cmu, no lever arm=runs/v4cmu/weights:phys_fk_offset=false"

Each weights folder (or shipped name) and each ablation (``LABEL=WEIGHTS:FIELD=JSON[,FIELD=JSON]``:
the weights with model-config fields changed, switches that need no training, or a parameter
leaf set, ``params.stage2.inertial_weight=0.5``) is evaluated with
``imuhoi_jax.evaluation.evaluate`` (both protocols, all three heads) on the sets of
``experiments/make_test_sets.py`` that exist under ``--runs``. Writes ``<out>/<label>/<set>.json``
(the ``imuhoi eval`` JSON without its per-sequence rows; an existing one is reused, so a rerun
only evaluates what is new) and ``<out>/README.md``: per set one table, a row per model: contact
F1 L / R and the wrong-hand share, GT-root Obj Err of the three heads and HOI Err, with-root Obj /
HOI / Trans Err, path ratio and speed ratio per band.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
import time
from pathlib import Path

import jax.numpy as jnp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from imuhoi_jax.evaluation import evaluate as E  # noqa: E402
from imuhoi_jax.io.checkpoint import load_weights  # noqa: E402
from imuhoi_jax.motion.dataset import load_split  # noqa: E402

SETS = ("synth-2026", "synth-2026-grasp", "real-test", "real-test-grasp", "real-test-b", "real-test-b-grasp",
        "bandai-val")  # fmt: skip


def parse_model(spec: str):
    """"WEIGHTS" (labelled by itself) or "LABEL=WEIGHTS:FIELD=JSON,..." -> (label, weights, {field: value})."""
    if ":" not in spec:
        return spec, spec, {}
    label, _, rest = spec.partition("=")
    weights, _, fields = rest.partition(":")
    changes = {}
    for item in filter(None, fields.split(",")):
        k, _, v = item.partition("=")
        changes[k.strip()] = json.loads(v)
    return label.strip(), weights.strip(), changes


def slug(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", label).strip("_")


def row(label, res):
    wo, wr = res["protocols"]["without_root"], res["protocols"]["with_root"]
    f = wo["fusion"]
    cells = [label, f"{f['contact_f1_left']:.3f} / {f['contact_f1_right']:.3f}", f"{f['contact_wrong_hand']:.3f}",
             f"{f['obj_err_cm']:.2f} / {wo['fk_only']['obj_err_cm']:.2f} / {wo['imu_only']['obj_err_cm']:.2f}",
             f"{f['obj_err_cm'] / min(wo['fk_only']['obj_err_cm'], wo['imu_only']['obj_err_cm']):.2f}x",
             f"{f['hoi_err_cm']:.2f}", f"{wr['fusion']['obj_err_cm']:.2f}", f"{wr['fusion']['hoi_err_cm']:.2f}",
             f"{wr['fusion']['trans_err_cm']:.2f}", f"{wr['fusion']['trans_err_1s_cm']:.2f}",
             f"{wr['fusion']['path_ratio']:.3f}",
             " / ".join("–" if v["ratio"] is None else f"{v['ratio']:.2f}" for v in wr["fusion"]["speed_ratio_bands"].values())]  # fmt: skip
    return "| " + " | ".join(cells) + " |"


HEADER = ("| model | contact F1 L / R | wrong hand | GT root: Obj Err fused / FK / IMU (cm) | fused / best single "
          "| GT root: HOI Err (cm) | Obj Err (cm) | HOI Err (cm) | Trans Err (cm) | Trans Err 1 s (cm) "
          "| path ratio | speed ratio per band 0.3-0.8 / 0.8-1.1 / 1.1-1.4 / 1.4-2 / > 2 m/s "
          "|\n|---|---|---|---|---|---|---|---|---|---|---|---|")  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", nargs="*", default=[], help="weights folders or shipped names")
    ap.add_argument("--ablation", action="append", default=[], metavar="LABEL=WEIGHTS:FIELD=JSON,...")
    ap.add_argument("--runs", default=str(ROOT / "runs"))
    ap.add_argument("--out", required=True)
    ap.add_argument("--sets", nargs="*", default=list(SETS))
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    models = [parse_model(w) for w in a.weights] + [parse_model(s) for s in a.ablation]
    results = {}
    for label, weights, changes in models:
        params, cfg = load_weights(weights)
        for key in [k for k in changes if k.startswith("params.")]:  # a parameter leaf, e.g. the inertial weight
            *path, leaf = key.split(".")[1:]
            node = params
            for k in path:
                node = node[k]
            node[leaf] = jnp.asarray(changes.pop(key), node[leaf].dtype)
        cfg = dataclasses.replace(cfg, **changes)
        for name in a.sets:
            d = Path(a.runs) / name
            if not (d / "manifest.json").exists():
                continue
            dst = out / slug(label) / f"{name}.json"
            if dst.exists():
                results[(label, name)] = json.loads(dst.read_text())
                continue
            t0 = time.time()
            res = E.evaluate(params, cfg, load_split(d, "val" if name == "bandai-val" else "test"), progress=False)
            res.pop("per_sequence", None)  # the pooled figures only (a few KB a set)
            dst.parent.mkdir(parents=True, exist_ok=True)
            E.write_json(res, dst)
            results[(label, name)] = json.loads(dst.read_text())
            print(f"{label} on {name}: {time.time() - t0:.0f} s", flush=True)
    lines = ["# Physics before priors: v3 beside v4 and the ablations (issue 30)", "",
             f"`{' '.join(['.venv/bin/python experiments/physics_report.py'] + sys.argv[1:])}`", "",
             "Fusion head unless named; GT root = the without-root-translation protocol. Contact figures "
             "are the same in both protocols.", ""]  # fmt: skip
    for name in a.sets:
        rows = [row(label, results[(label, name)]) for label, _, _ in models if (label, name) in results]
        if rows:
            r0 = next(results[(lb, name)] for lb, _, _ in models if (lb, name) in results)
            lines += [f"## {name} ({r0['n_sequences']} sequences, {r0['n_frames']} frames)", "", HEADER, *rows, ""]
    (out / "README.md").write_text("\n".join(lines))
    print(f"wrote {out / 'README.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
