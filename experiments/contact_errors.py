"""Where a hand's contact F1 is lost: per sequence, the frames the contact head gets wrong.

Reproduces: docs/results.md "v3" (where real test B's left-hand F1 goes: true-positive / false-
positive / false-negative frames).

    .venv/bin/python experiments/contact_errors.py --weights imuhoi-v3-two-studio --data runs/real-test-b [--top 8]

Runs the model (ground-truth initial state, as ``imuhoi eval``) and thresholds ``contact_prob`` at
0.5 like the metrics. For each hand it prints the pooled true-positive / false-positive /
false-negative frame counts and F1 (the figure ``imuhoi eval`` reports), then the ``--top``
sequences with the most wrong frames, with their content and the composer's HOI event
(``hold_L``, ``transfer``, ``two_hand``, ...).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from diagnose_fusion import pad_to_bucket  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", default="imuhoi-v3-two-studio")
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--top", type=int, default=8)
    a = ap.parse_args(argv)
    import jax

    from imuhoi_jax.motion import dataset
    from imuhoi_jax.model import inputs, pipeline as model
    from imuhoi_jax.io.checkpoint import load_weights
    from imuhoi_jax.evaluation.metrics import precision_recall_f1

    params, cfg = load_weights(a.weights)
    run = jax.jit(lambda x, i: model.run(params, cfg, x, i))
    rows = []
    for s in dataset.load_split(a.data, a.split):
        init = inputs.init_from_ground_truth(s)
        T = s.n_frames
        o = run(pad_to_bucket(inputs.prepare_inputs(s, cfg, init), T), init)
        pred = np.asarray(o.contact_prob)[:T] > 0.5
        true = np.asarray(s.contact, bool)
        content, _, event = s.activity.partition("+")
        for h in (0, 1):
            p, t = pred[:, h], true[:, h]
            rows.append({"hand": "LR"[h], "name": s.name, "content": content, "event": event.split("+")[0],
                         "tp": int((p & t).sum()), "fp": int((p & ~t).sum()), "fn": int((~p & t).sum())})
    for hand in "LR":
        r = [x for x in rows if x["hand"] == hand]
        tp, fp, fn = (sum(x[k] for x in r) for k in ("tp", "fp", "fn"))
        print(f"hand {hand}: {tp} true-positive, {fp} false-positive, {fn} false-negative frames; "
              f"F1 {float(precision_recall_f1(tp, fp, fn)[2]):.3f}")
        for x in sorted(r, key=lambda x: -(x["fp"] + x["fn"]))[: a.top]:
            print(f"  {x['name']} {x['content'][:44]:44s} {x['event']:10s} tp {x['tp']:4d} fp {x['fp']:4d} fn {x['fn']:4d}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
