"""Calibration on synthetic data (issue 14): random mountings (10-45°, the pelvis a pure tilt) and
a random heading offset, several seeds. Prints the recovered mounting / heading errors and the
shipped model's Pos Err on a test sequence with the ground-truth mounting, with the recovered
calibration, and without calibration.

Reproduces: experiments/results/calibration_check.json, the calibration figures of README.md and
docs/sensors.md.

    nice -n 19 python experiments/calibration_check.py --seeds 5 --json experiments/results/calibration_check.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", default=str(ROOT / "weights" / "imuhoi-synth-v1"))
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=8.0, help="test sequence length")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()

    import jax

    from imuhoi_jax.io import calibration
    from imuhoi_jax.motion import dataset
    from imuhoi_jax.model import inputs, pipeline as model
    from imuhoi_jax import load_weights
    from imuhoi_jax.evaluation import metrics
    from imuhoi_jax import rotations_np as rn

    params, cfg = load_weights(a.weights)
    f = jax.jit(model.run, static_argnums=1)
    rows = []
    for seed in range(a.seeds):
        rng = np.random.default_rng(100 + seed)
        D, h = calibration.random_mounts(rng), float(rng.uniform(-np.pi, np.pi))
        pose = ("tpose", "npose")[seed % 2]
        clip, _ = calibration.simulate_still_pose(pose, D, h, seed=seed)
        c = calibration.load_calibration(calibration.calibrate(clip, pose=pose))
        seq = dataset.make_sequence(200 + seed, a.seconds)
        W = rn.axis_rotation("Y", h)
        raw = {"fps": 30.0, "imu_ori": W @ seq.imu_ori.astype(np.float64) @ D, "imu_acc": seq.imu_acc @ W.T,
               "obj_imu_ori": W @ seq.obj_imu_ori.astype(np.float64), "obj_imu_acc": seq.obj_imu_acc @ W.T}  # fmt: skip
        variants = {"ground_truth_mounting": {k: getattr(seq, k) for k in ("imu_ori", "imu_acc", "obj_imu_ori", "obj_imu_acc")},
                    "recovered_calibration": calibration.apply_calibration(raw, c, acc_bias=False),
                    "no_calibration": {k: np.asarray(v, np.float32) for k, v in raw.items() if k != "fps"}}  # fmt: skip
        init = inputs.init_from_ground_truth(seq)
        err = {}
        for name, arrs in variants.items():
            out = f(params, cfg, inputs.prepare_inputs({**arrs, "fps": 30.0}, cfg, init), init)
            err[name] = round(float(metrics.pos_err_cm(out.joints, seq.joints)), 3)
        row = {"seed": seed, "pose": pose, "true_mount_deg": np.round(rn.geodesic_deg(np.eye(3), D), 1).tolist(),
               "mount_err_deg_max": round(float(rn.geodesic_deg(c["mounts"], D).max()), 4),
               "heading_err_deg": round(float(rn.geodesic_deg(c["world_from_import"], rn.axis_rotation("Y", -h))), 4),
               "pos_err_cm": err,
               "pos_err_ratio_recovered": round(err["recovered_calibration"] / err["ground_truth_mounting"], 4)}  # fmt: skip
        print(json.dumps(row))
        rows.append(row)
    summary = {"mount_err_deg_max": max(r["mount_err_deg_max"] for r in rows),
               "heading_err_deg_max": max(r["heading_err_deg"] for r in rows),
               "pos_err_rel_diff_max": round(max(abs(r["pos_err_ratio_recovered"] - 1) for r in rows), 4),
               "device": "CPU", "weights": a.weights, "rows": rows}  # fmt: skip
    print(json.dumps({k: v for k, v in summary.items() if k != "rows"}))
    if a.json:
        Path(a.json).write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
