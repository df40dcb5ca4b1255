"""Where the root's walking distance comes from (issue 23 item 2): per sequence, the horizontal
path of the fused root velocity, of the trunk branch's regressed velocity and of the stance-foot
velocity alone, each over the true path, with the mean foot weight (TransPose-style fusion).

Reproduces: experiments/results/diagnose_root.json, the root figures of docs/results.md "v3" and
experiments/results/v3_round2_*/README.md.

    .venv/bin/python experiments/diagnose_root.py --weights imuhoi-v3-two-studio --data runs/real-test-b [--match walk]
        [--split val] [--rows] [--json experiments/results/diagnose_root.json]

(the sets: experiments/make_test_sets.py; ``runs/bandai-val`` is read with ``--split val``).

Paths on 0.5 s hops like ``metrics.path_ratio``; sequences whose true root travels < 0.5 m are skipped.
The stance branch is also taken apart: ``stance_true_legs`` (true joints, the predicted stance
foot), ``stance_true_foot`` (predicted joints, the true stance foot), ``stance_oracle`` (both
true: what the stance rule itself loses on rolling, sliding feet), with ``stride_ratio`` (95th
percentile foot spread), ``stance_oracle_copy_rule`` / ``stride_ratio_copy_rule`` (the true pose
with the feet and hands copying their parent's rotation, as the model's poser does),
``stance_ankle`` / ``stance_oracle_ankle`` (the ankles as the stance point, predicted / true),
the thighs' ``thigh_err_deg`` / ``thigh_swing_ratio`` / ``thigh_pitch_bias_deg``, and the share
of frames in which no foot stands by the set's label (``footless_label``) and by the
foot-contact branch (``footless_pred``).

``speed_ratio_bands`` (DESIGN 13, ``metrics.pooled_speed_ratio_bands``): per root branch (``fused``
= the model's root, ``trunk`` / ``stance`` = those velocities integrated from the initial root,
and ``inertial`` = the model's ``phys_root_vel`` integrated the same way when its outputs have
it) the predicted / true horizontal speed on 0.5 s hops per band of the true speed, pooled over
the sequences, with the band's frames (the same for every branch). ``inertial_vel`` is that
branch's path ratio beside ``trunk_vel`` and ``stance_vel``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from diagnose_fusion import pad_to_bucket  # noqa: E402

from imuhoi_jax.evaluation import metrics as M  # noqa: E402
from imuhoi_jax.model.body import ANKLE_JOINTS as ANKLE  # noqa: E402
from imuhoi_jax.model.body import FOOT_JOINTS as FOOT  # noqa: E402


def path(v_or_p, fps, hop=15, is_vel=False):
    p = np.cumsum(v_or_p, 0) / fps if is_vel else v_or_p
    idx = np.arange(0, len(p) - hop, hop)
    return float(np.linalg.norm((p[idx + hop] - p[idx])[:, [0, 2]], axis=-1).sum())


def track(v, r0, fps):
    """A root track from a velocity: r0 (3,) + the cumulative sum of v (T, 3) m/s over 1 / fps
    (as ``path(..., is_vel=True)``). -> (T, 3) m."""
    return np.asarray(r0, np.float64) + np.cumsum(np.asarray(v, np.float64), 0) / fps


def branch_tracks(o, r0, fps) -> dict:
    """The root branches of model outputs ``o`` (numpy, leading T) as tracks from r0: fused
    (``o.root``), trunk, stance, and inertial when ``o`` has a ``phys_root_vel`` (T, 3)."""
    out = {"fused": np.asarray(o.root, np.float64), "trunk": track(o.root_vel_trunk, r0, fps),
           "stance": track(o.root_vel_stance, r0, fps)}  # fmt: skip
    if getattr(o, "phys_root_vel", None) is not None:
        out["inertial"] = track(o.phys_root_vel, r0, fps)
    return out


def stride(jr):
    """The 95th percentile of the horizontal distance between the feet: jr (T, 24, 3) joints
    (root-relative or world) -> m."""
    return float(np.percentile(np.linalg.norm((jr[:, FOOT[0]] - jr[:, FOOT[1]])[:, [0, 2]], axis=-1), 95))


def pitch_deg(R, v):
    """Forward pitch of the vectors v (T, 3) in the frames R (T, 3, 3) (0: straight down along -y,
    + towards +z). -> (T,) degrees."""
    u = np.einsum("tji,tj->ti", R, v)
    return np.degrees(np.arctan2(u[:, 2], -u[:, 1]))


def thigh_errors(jr, jr_true, R0):
    """The predicted thighs (hip -> knee) against the true ones, both legs, in the pelvis-IMU frame:
    mean angle (deg), the swing ratio (std over time of the forward (z) component, predicted over
    true) and the pitch bias (mean forward pitch predicted minus true, deg; + more flexed).
    jr, jr_true (T, 24, 3); R0 (T, 3, 3)."""
    err, swing, bias = [], [], []
    for hip, knee in ((1, 4), (2, 5)):
        u = [np.einsum("tji,tj->ti", R0, j[:, knee] - j[:, hip]) for j in (jr, jr_true)]
        u = [v / np.linalg.norm(v, axis=-1, keepdims=True) for v in u]
        err.append(np.degrees(np.arccos(np.clip((u[0] * u[1]).sum(-1), -1, 1))).mean())
        swing.append(np.std(u[0][:, 2]) / np.std(u[1][:, 2]))
        bias.append(np.mean(pitch_deg(R0, jr[:, knee] - jr[:, hip]) - pitch_deg(R0, jr_true[:, knee] - jr_true[:, hip])))
    return {"thigh_err_deg": float(np.mean(err)), "thigh_swing_ratio": float(np.mean(swing)),
            "thigh_pitch_bias_deg": float(np.mean(bias))}


def stance_velocity(jr, left, fps, joints=FOOT):
    """-(displacement) of the chosen stance foot's joint: jr (T, 24, 3) root-relative joints, left
    (T,) bool (True: the left foot stands), joints the (left, right) stance joints. -> (T, 3) m/s,
    0 at t = 0 (as stage2.translation_apply)."""
    d = np.diff(jr, axis=0, prepend=jr[:1]) * fps
    return -np.where(left[:, None], d[:, joints[0]], d[:, joints[1]])


def true_stance_left(s):
    """The ground-truth stance foot: the contacting one; both or neither -> the slower one."""
    fc = np.asarray(s.foot_contact, bool)
    v = np.linalg.norm(np.diff(np.asarray(s.joints)[:, FOOT], axis=0, prepend=np.asarray(s.joints)[:1, FOOT]), axis=-1)
    return np.where(fc[:, 0] != fc[:, 1], fc[:, 0], v[:, 0] <= v[:, 1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", default="imuhoi-v3-two-studio")
    ap.add_argument("--data", nargs="+", required=True)
    ap.add_argument("--match", default="", help="only sequences whose activity contains this")
    ap.add_argument("--rows", action="store_true", help="also print one line per sequence")
    ap.add_argument("--split", default="test", help="the dataset split to read (test; val for runs/bandai-val)")
    ap.add_argument("--json", default=None, help="add the summaries to this JSON file ({weights: {data+match: summary}})")
    a = ap.parse_args(argv)
    import jax

    from imuhoi_jax.motion import dataset
    from imuhoi_jax.model import inputs, pipeline as model, stage2
    from imuhoi_jax.io.checkpoint import load_weights
    from imuhoi_jax.io.convert.common import forward_kinematics_np

    params, cfg = load_weights(a.weights)
    run = jax.jit(lambda x, i: model.run(params, cfg, x, i))
    for folder in a.data:
        rows, tracks, trues = [], {}, []
        for s in dataset.load_split(folder, a.split):
            if a.match not in s.activity:
                continue
            true = path(np.asarray(s.root), cfg.fps)
            if true < 0.5:
                continue
            init = inputs.init_from_ground_truth(s)
            x = inputs.prepare_inputs(s, cfg, init)
            T = s.n_frames
            out = run(pad_to_bucket(x, T), init)
            o = jax.tree.map(lambda v: np.asarray(v)[:T], out)
            jr_true = np.asarray(s.joints) - np.asarray(s.root)[:, None]
            left_pred = o.foot_contact_prob[:, 0] >= o.foot_contact_prob[:, 1]
            left_true = true_stance_left(s)
            pose_copy = np.asarray(s.pose, np.float64).copy()
            pose_copy[:, list(stage2.COPY_JOINTS)] = np.eye(3)
            jr_copy = forward_kinematics_np(s.offsets, pose_copy, np.zeros((T, 3)))[1]
            branches = branch_tracks(o, np.asarray(s.root)[0], cfg.fps)
            for k, r in branches.items():
                tracks.setdefault(k, []).append(r)
            trues.append(np.asarray(s.root))
            inertial = {"inertial_vel": path(o.phys_root_vel, cfg.fps, is_vel=True) / true} if "inertial" in branches else {}
            rows.append({"name": s.name, "activity": s.activity.split("+")[0], "true_m": round(true, 2),
                         "fused": path(o.root, cfg.fps) / true,
                         "trunk_vel": path(o.root_vel_trunk, cfg.fps, is_vel=True) / true,
                         "stance_vel": path(o.root_vel_stance, cfg.fps, is_vel=True) / true,
                         **inertial,
                         "foot_weight": float(np.mean(o.foot_weight)),
                         # frames where no foot stands: by the label, by the foot-contact branch
                         "footless_label": float(np.mean(~np.asarray(s.foot_contact, bool).any(1))),
                         "footless_pred": float(np.mean(o.foot_contact_prob.max(-1) < 0.5)),
                         # the stance branch taken apart: predicted or true legs (J_rel), stance foot
                         # chosen by the predicted foot contact or by the true one
                         "stance_true_legs": path(stance_velocity(jr_true, left_pred, cfg.fps), cfg.fps, is_vel=True) / true,
                         "stance_true_foot": path(stance_velocity(o.joints_rel, left_true, cfg.fps), cfg.fps, is_vel=True) / true,
                         "stance_oracle": path(stance_velocity(jr_true, left_true, cfg.fps), cfg.fps, is_vel=True) / true,
                         # the true pose under the model's copy rule (feet and hands copy their
                         # parent's rotation, stage2.COPY_JOINTS): what that rule alone adds
                         "stance_oracle_copy_rule": path(stance_velocity(jr_copy, left_true, cfg.fps), cfg.fps, is_vel=True) / true,
                         "stride_ratio_copy_rule": stride(jr_copy) / stride(jr_true),
                         # the ankles as the stance point (they do not hang on the ankle rotation)
                         "stance_ankle": path(stance_velocity(o.joints_rel, left_pred, cfg.fps, ANKLE), cfg.fps, is_vel=True) / true,
                         "stance_oracle_ankle": path(stance_velocity(jr_true, left_true, cfg.fps, ANKLE), cfg.fps, is_vel=True) / true,
                         "stance_foot_agree": float(np.mean(left_pred == left_true)),
                         "pelvis_height_ratio": float(np.mean(-o.joints_rel[:, FOOT, 1].min(-1)) / np.mean(-jr_true[:, FOOT, 1].min(-1))),
                         "stride_ratio": stride(o.joints_rel) / stride(jr_true),
                         **thigh_errors(o.joints_rel, jr_true, np.asarray(x.imu_ori)[:T, 0])})
        w = np.array([r["true_m"] for r in rows])
        summary = {k: round(float(np.average([r[k] for r in rows], weights=w)), 3)
                   for k in rows[0] if k not in ("name", "activity", "true_m")}
        if a.rows:
            for r in rows:
                print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in r.items()}))
        bands = {k: M.pooled_speed_ratio_bands(v, trues, cfg.fps) for k, v in tracks.items()}
        print(folder, a.match or "all", f"{len(rows)} sequences, {w.sum():.1f} m true path;",
              "path over true (path-weighted):", json.dumps(summary))
        print("  speed ratio per true-speed band, frames:", json.dumps({b: v["frames"] for b, v in bands["fused"].items()}))
        for k, v in bands.items():
            print(f"  {k}:", json.dumps({b: None if x["ratio"] is None else round(x["ratio"], 3) for b, x in v.items()}))
        if a.json:
            out = json.loads(Path(a.json).read_text()) if Path(a.json).exists() else {}
            out.setdefault(str(a.weights), {})[f"{folder} {a.match or 'all'}"] = {
                "n_sequences": len(rows), "true_path_m": round(float(w.sum()), 1), **summary, "speed_ratio_bands": bands}
            Path(a.json).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
