"""Why the fusion loses to its FK branch, and how far the root path falls short (issue 23 diagnosis).

Reproduces: experiments/results/diagnose_fusion_v3.json (docs/model.md, Stage III) and the gate
figures of docs/results.md "v3" (IMU-branch weight in holds).

    .venv/bin/python experiments/diagnose_fusion.py --weights imuhoi-v2-real --data DIR [DIR ...] [--max-seq 40]

Runs the model with the **ground-truth root** (the protocol where the fusion loses) and reports,
over the frames where a hand holds the object (ground-truth contact):

- each FK branch's error, and split into the error of the predicted wrist and the error of the
  hand-object offset (the object frame's offset of the branch against the true one);
- the **rigid-hold oracle**: the offset in the object frame fixed at the first frame of each
  contact segment from the truth (``latch_gt``) or from the model's own fused estimate
  (``latch_fused``), carried with the predicted wrist and the object IMU's orientation: what an FK
  branch that knew the grasp is a rigid one could reach;
- the gate's weights against the contact probability, and the IMU branch's drift;
- with the predicted root, the path-length ratio (predicted / true horizontal root path) and the
  stance-foot path ratio.

Prints one block per data folder (and ``--json`` writes them).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
BUCKET = 512


def pad_to_bucket(tree, T):
    """Every (T, ...) leaf padded at the end with its last frame to a multiple of BUCKET frames (the
    model is causal, so frames [0, T) are unchanged): one compile per bucket, not per length."""
    import jax
    import jax.numpy as jnp

    n = -(-T // BUCKET) * BUCKET
    return jax.tree.map(lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], n - T, 0)], 0), tree)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", default="imuhoi-v2-real")
    ap.add_argument("--data", nargs="+", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--max-seq", type=int, default=40)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    import jax
    import jax.numpy as jnp

    from imuhoi_jax.model import body, inputs, pipeline as model
    from imuhoi_jax.motion import dataset
    from imuhoi_jax.io.checkpoint import load_weights

    params, cfg = load_weights(a.weights)

    @jax.jit
    def run_both(x, init, gt_root):
        s1 = model.run_stage1(params, cfg, x, init)
        s2, root_pred = model.run_stage2(params, cfg, x, init)
        s3 = model.run_stage3(params, cfg, x, init, s1, s2["joints_rel"], gt_root, head="fusion")
        return s1, s2, root_pred, s3

    report = {}
    for folder in a.data:
        seqs = dataset.load_split(folder, a.split)[: a.max_seq]
        acc = {k: [] for k in ("fk_err", "wrist_err", "offset_err", "latch_gt", "latch_fused", "fused", "imu",
                               "w_fk_hold", "w_imu_hold", "prob_hold", "path_ratio", "path_true_m")}
        for s in seqs:
            init = inputs.init_from_ground_truth(s)
            x = inputs.prepare_inputs(s, cfg, init)
            T = s.n_frames
            xp, root_gt = pad_to_bucket((x, jnp.asarray(s.root, jnp.float32)), T)
            out = run_both(xp, init, root_gt)
            s1, s2, root_pred, s3 = jax.tree.map(lambda v: np.asarray(v)[:T], out)
            R = np.asarray(s.obj_imu_ori, np.float64)  # the object frame (IMU)
            wr_pred = s2["joints_rel"][:, body.HAND_JOINTS] + np.asarray(s.root)[:, None]
            _, J = body.forward_kinematics(np.asarray(s.offsets, np.float32), np.asarray(s.pose, np.float32),
                                           np.asarray(s.root, np.float32))
            wr_gt = np.asarray(J)[:, body.HAND_JOINTS]
            p_gt = np.asarray(s.obj_pos)
            c = np.asarray(s.contact, bool)
            for h, key in ((0, "obj_pos_fk_left"), (1, "obj_pos_fk_right")):
                m = c[:, h]
                if not m.any():
                    continue
                fk = s3[key]
                off_pred = np.einsum("tji,tj->ti", R, fk - wr_pred[:, h])
                off_gt = np.einsum("tji,tj->ti", R, p_gt - wr_gt[:, h])
                # rigid-hold oracle: the offset latched at the first frame of each contact segment
                starts = np.flatnonzero(m & ~np.r_[False, m[:-1]])
                lat_gt, lat_fu = np.zeros_like(off_gt), np.zeros_like(off_gt)
                seg = np.cumsum(np.isin(np.arange(len(m)), starts)) - 1
                for k, t0 in enumerate(starts):
                    sel = m & (seg == k)
                    o_gt = R[t0].T @ (p_gt[t0] - wr_pred[t0, h])
                    prev = s3["obj_pos"][t0 - 1] if t0 > 0 else p_gt[0]
                    o_fu = R[t0].T @ (prev - wr_pred[t0, h])
                    lat_gt[sel], lat_fu[sel] = o_gt, o_fu
                p_lat_gt = wr_pred[:, h] + np.einsum("tij,tj->ti", R, lat_gt)
                p_lat_fu = wr_pred[:, h] + np.einsum("tij,tj->ti", R, lat_fu)
                acc["fk_err"] += np.linalg.norm(fk - p_gt, axis=-1)[m].tolist()
                acc["wrist_err"] += np.linalg.norm(wr_pred[:, h] - wr_gt[:, h], axis=-1)[m].tolist()
                acc["offset_err"] += np.linalg.norm(off_pred - off_gt, axis=-1)[m].tolist()
                acc["latch_gt"] += np.linalg.norm(p_lat_gt - p_gt, axis=-1)[m].tolist()
                acc["latch_fused"] += np.linalg.norm(p_lat_fu - p_gt, axis=-1)[m].tolist()
                acc["fused"] += np.linalg.norm(s3["obj_pos"] - p_gt, axis=-1)[m].tolist()
                acc["imu"] += np.linalg.norm(s3["obj_pos_imu_only"] - p_gt, axis=-1)[m].tolist()
                acc["w_fk_hold"] += s3["gate_weights"][m, h].tolist()
                acc["w_imu_hold"] += s3["gate_weights"][m, 2].tolist()
                acc["prob_hold"] += s1["contact_prob"][m, h].tolist()
            true = np.linalg.norm(np.diff(np.asarray(s.root)[:, [0, 2]], axis=0), axis=-1).sum()
            pred = np.linalg.norm(np.diff(root_pred[:, [0, 2]], axis=0), axis=-1).sum()
            if true > 0.5:
                acc["path_ratio"].append(pred / true)
                acc["path_true_m"].append(true)
        cm = lambda k: round(100 * float(np.mean(acc[k])), 1) if acc[k] else None  # noqa: E731
        out = {"n_seq": len(seqs), "hold_frames": len(acc["fk_err"]),
               "fk_branch_err_cm": cm("fk_err"), "wrist_err_cm": cm("wrist_err"),
               "offset_err_cm": cm("offset_err"), "latch_gt_cm": cm("latch_gt"),
               "latch_fused_cm": cm("latch_fused"), "fused_err_cm": cm("fused"), "imu_only_err_cm": cm("imu"),
               "gate_w_fk_in_hold": round(float(np.mean(acc["w_fk_hold"])), 3) if acc["w_fk_hold"] else None,
               "gate_w_imu_in_hold": round(float(np.mean(acc["w_imu_hold"])), 3) if acc["w_imu_hold"] else None,
               "contact_prob_in_hold": round(float(np.mean(acc["prob_hold"])), 3) if acc["prob_hold"] else None,
               "path_ratio_mean": round(float(np.average(acc["path_ratio"], weights=acc["path_true_m"])), 3)
               if acc["path_ratio"] else None, "n_paths": len(acc["path_ratio"])}
        report[folder] = out
        print(folder, json.dumps(out))
    if a.json:
        Path(a.json).write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
