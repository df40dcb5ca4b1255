"""Where the root's walking distance comes from (issue 23 item 2): per sequence, the horizontal
path of the fused root velocity, of the trunk branch's regressed velocity and of the stance-foot
velocity alone, each over the true path, with the mean foot weight (TransPose-style fusion).

    .venv/bin/python experiments/diagnose_root.py --weights imuhoi-v3-two-studio --data runs/real-test-b [--match walk]

Paths on 0.5 s hops like ``metrics.path_ratio``; sequences whose true root travels < 0.5 m are skipped.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
BUCKET = 512


def path(v_or_p, fps, hop=15, is_vel=False):
    p = np.cumsum(v_or_p, 0) / fps if is_vel else v_or_p
    idx = np.arange(0, len(p) - hop, hop)
    return float(np.linalg.norm((p[idx + hop] - p[idx])[:, [0, 2]], axis=-1).sum())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", default="imuhoi-v3-two-studio")
    ap.add_argument("--data", nargs="+", required=True)
    ap.add_argument("--match", default="", help="only sequences whose activity contains this")
    a = ap.parse_args(argv)
    import jax
    import jax.numpy as jnp

    from imuhoi_jax import dataset, inputs, model
    from imuhoi_jax.checkpoint import load_weights

    params, cfg = load_weights(a.weights)
    run = jax.jit(lambda x, i: model.run(params, cfg, x, i))
    for folder in a.data:
        rows = []
        for s in dataset.load_split(folder, "test"):
            if a.match not in s.activity:
                continue
            true = path(np.asarray(s.root), cfg.fps)
            if true < 0.5:
                continue
            init = inputs.init_from_ground_truth(s)
            x = inputs.prepare_inputs(s, cfg, init)
            T = s.n_frames
            n = -(-T // BUCKET) * BUCKET
            out = run(jax.tree.map(lambda v: jnp.concatenate([v, jnp.repeat(v[-1:], n - T, 0)], 0), x), init)
            o = jax.tree.map(lambda v: np.asarray(v)[:T], out)
            rows.append({"name": s.name, "activity": s.activity.split("+")[0], "true_m": round(true, 2),
                         "fused": path(o.root, cfg.fps) / true,
                         "trunk_vel": path(o.root_vel_trunk, cfg.fps, is_vel=True) / true,
                         "stance_vel": path(o.root_vel_stance, cfg.fps, is_vel=True) / true,
                         "foot_weight": float(np.mean(o.foot_weight))})
        w = np.array([r["true_m"] for r in rows])
        summary = {k: round(float(np.average([r[k] for r in rows], weights=w)), 3)
                   for k in ("fused", "trunk_vel", "stance_vel", "foot_weight")}
        print(folder, a.match or "all", f"{len(rows)} sequences, {w.sum():.1f} m true path;",
              "path over true (path-weighted):", json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
