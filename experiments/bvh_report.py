"""Retargeting report over the real BVH files beside the checkout (docs/real-motion.md's tables).

    .venv/bin/python experiments/bvh_report.py --mocap ../shared/mocap [--json experiments/results/bvh_report.json]

For every clip of ``<mocap>/cmu`` (CC rig) and ``<mocap>/bandai`` (Maya-style rig), with
``--skeleton auto`` and the default rest:

- **retargeting error**: the project's JAX FK (``body.forward_kinematics``) of the SMPL-24 result
  against the BVH's own FK of the joints the rig has (limbs and spine), max over frames; the worst
  clip per rig;
- **Bandai checks**: the share of the knees' / elbows' local rotation about SMPL's hinge axis
  (X for knees, Y for elbows: sum of |rotation-vector component| over sum of angles) on the walks,
  the body's tilt from upright (pelvis -> head) in standing frames (root slower than 0.1 m/s), the
  lowest foot joint (should sit at the 2 cm sole clearance), walking speeds of the ``normal``
  walks (median horizontal root speed over the frames faster than 0.5 m/s, 1 s smoothing);
- **rest auto on CC**: the angle between each SMPL joint's rest rotation solved by ``--rest auto``
  and the shipped CC T-pose (a performer's real T-pose frame), worst over the CMU clips; and on
  the project's own SMPL export (a zero T-pose), ``auto``'s angle from the zero pose.

``--jumps`` instead runs the jump cut of ``imuhoi convert bvh`` (``convert.bvh.clips_from_bvh``:
``bvh.find_jumps`` / ``bvh.jump_parts``) over every clip of ``<mocap>/cmu`` (``--rigs cmu,bandai``
for both) and reports what was cut or split and the largest root step per output frame (30 fps)
of every sequence:

    .venv/bin/python experiments/bvh_report.py --jumps [--json experiments/results/bvh_jumps.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from imuhoi_jax.model import body
from imuhoi_jax.io import bvh  # noqa: E402
from imuhoi_jax.io.convert.common import Resampler  # noqa: E402
from imuhoi_jax.motion.synth_motion import R_to_aa  # noqa: E402
from imuhoi_jax.rotations_np import geodesic_deg  # noqa: E402

BUCKET = 1024


def _jax_fk():
    import jax

    fk = jax.jit(lambda off, pose, root: body.forward_kinematics(off, pose, root)[1])

    def run(r):
        T = len(r["pose"])
        n = -(-T // BUCKET) * BUCKET
        pose = np.concatenate([r["pose"], np.broadcast_to(np.eye(3), (n - T, 24, 3, 3))])
        root = np.concatenate([r["root"], np.zeros((n - T, 3))])
        return np.asarray(fk(r["offsets"], pose, root), np.float64)[:T]
    return run


def fk_error(clip, r, fk) -> float:
    """Max distance (m) between the JAX FK of the result and the BVH's own joints it maps."""
    _, P = bvh.bvh_forward_kinematics(clip)
    P = Resampler(clip.n_frames, clip.fps, r["fps"]).positions(P)
    names = [n for n in body.JOINT_NAMES if n in r["info"]["mapped"]]
    js = [body.JOINT_NAMES.index(n) for n in names]
    idx = [clip.index(r["info"]["mapped"][n]) for n in names]
    C = bvh.axis_to_y(np.eye(3)["xyz".index(r["info"]["up_axis"][-1])] * (-1 if r["info"]["up_axis"][0] == "-" else 1))
    P = r["info"]["scale_to_m"] * np.einsum("ij,ftj->fti", C, P[:, idx])
    J = fk(r)[:, js]
    P = P - (P[0, 0] - J[0, 0])
    return float(np.linalg.norm(J - P, axis=-1).max())


def hinge_share(pose, j, axis) -> float:
    rv = R_to_aa(pose[:, j])
    a = np.linalg.norm(rv, axis=-1)
    return float(np.abs(rv[:, axis]).sum() / max(a.sum(), 1e-12))


def bandai_checks(name, r, acc):
    J, root, fps = r["joints"], r["root"], r["fps"]
    v = np.linalg.norm(np.gradient(root[:, [0, 2]], axis=0), axis=-1) * fps
    k = min(len(v), max(1, int(fps)))
    vs = np.convolve(v, np.ones(k) / k, mode="same")[: len(v)]
    up = J[:, 15] - J[:, 0]
    tilt = np.degrees(np.arccos(np.clip(up[:, 1] / np.linalg.norm(up, axis=-1), -1, 1)))
    acc["tilt_standing"].extend(tilt[vs < 0.1].tolist())
    acc["foot_min"].append(float(J[:, [7, 8, 10, 11], 1].min()))
    content, style = name.split("_")[1], name.split("_")[2]
    if content.startswith("walk"):
        for key, j, ax in (("knee", 4, 0), ("knee", 5, 0), ("elbow", 18, 1), ("elbow", 19, 1)):
            acc[key].append(hinge_share(r["pose"], j, ax))
    if content == "walk" and style == "normal" and np.any(vs > 0.5):
        acc["walk_speed_normal"].append(float(np.median(vs[vs > 0.5])))


def jump_report(files, fps: float = 30.0) -> dict:
    """The jump cut over ``files``: per file its parts, dropped frames and the largest root step
    (m per output frame) of each part; the worst step overall."""
    from imuhoi_jax.io.convert.bvh import clips_from_bvh

    out, worst = {}, (0.0, "")
    for p in files:
        clips = clips_from_bvh(p, fps=fps)
        steps = {c.name: float(np.linalg.norm(np.diff(c.root, axis=0), axis=-1).max()) if c.n_frames > 1 else 0.0
                 for c, _ in clips}
        worst = max(worst, max((v, k) for k, v in steps.items()))
        cut = [info["dropped_frames"] for _, info in clips if info["dropped_frames"]]
        if cut:
            out[p.name] = {"parts": {c.name: info["source_frames"] for c, info in clips},
                           "dropped_frames": cut[0] if len(clips) == 1 else {c.name: i["dropped_frames"]
                                                                              for c, i in clips}}
    return {"files": len(files), "cut_or_split": out, "max_root_step_m": round(worst[0], 4),
            "max_root_step_clip": worst[1], "fps": fps}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mocap", default="../shared/mocap")
    ap.add_argument("--json", default=None)
    ap.add_argument("--limit", type=int, default=None, help="first N clips per rig (a quick look)")
    ap.add_argument("--jumps", action="store_true", help="report the jump cut instead (module docstring)")
    ap.add_argument("--rigs", default="cmu", help="--jumps: the folders of --mocap to run (cmu, bandai)")
    a = ap.parse_args(argv)
    from tqdm import tqdm

    if a.jumps:
        report = {}
        for folder in a.rigs.split(","):
            files = sorted((Path(a.mocap) / folder).glob("*.bvh"))[: a.limit]
            report[folder] = jump_report(tqdm(files, desc=folder, unit="clip"))
            print(json.dumps({folder: report[folder]}, indent=1))
        if a.json:
            Path(a.json).parent.mkdir(parents=True, exist_ok=True)
            Path(a.json).write_text(json.dumps(report, indent=1) + "\n")
        return 0

    fk = _jax_fk()
    root = Path(a.mocap)
    report = {"rigs": {}}
    for rig, folder, pattern in (("cc", "cmu", "[0-9]*.bvh"), ("bandai", "bandai", "dataset-2_*.bvh")):
        files = sorted((root / folder).glob(pattern))[: a.limit]
        if not files:
            continue
        acc = {"tilt_standing": [], "foot_min": [], "knee": [], "elbow": [], "walk_speed_normal": []}
        rest_diff = {}
        worst, interp, rests, trans = (0.0, ""), set(), set(), set()
        for p in tqdm(files, desc=rig, unit="clip"):
            c = bvh.read_bvh(p)
            r = bvh.retarget(c)
            e = fk_error(c, r, fk)
            worst = max(worst, (e, p.stem))
            interp |= set(r["info"]["interpolated"])
            rests.add(r["info"]["rest"].split(" (")[0])
            trans.add(r["info"]["translation"])
            if rig == "bandai":
                bandai_checks(p.stem, r, acc)
            else:
                ra = bvh.retarget(c, rest="auto")
                ang = geodesic_deg(ra["global_rot"][0], r["global_rot"][0])
                for n, x in zip(body.JOINT_NAMES, ang):
                    rest_diff[n] = max(rest_diff.get(n, 0.0), float(x))
        row = {"clips": len(files), "skeleton": r["info"]["skeleton"], "translation": sorted(trans),
               "rest": sorted(rests), "interpolated": sorted(interp, key=body.JOINT_NAMES.index),
               "worst_fk_err_mm": round(1000 * worst[0], 3), "worst_clip": worst[1]}
        if rig == "bandai":
            row["checks"] = {
                "knee_share_about_x_walks": [round(min(acc["knee"]), 3), round(float(np.mean(acc["knee"])), 3)],
                "elbow_share_about_y_walks": [round(min(acc["elbow"]), 3), round(float(np.mean(acc["elbow"])), 3)],
                "standing_tilt_deg_median_p95": [round(float(np.median(acc["tilt_standing"])), 1),
                                                 round(float(np.percentile(acc["tilt_standing"], 95)), 1)],
                "lowest_foot_joint_m_min_max": [round(min(acc["foot_min"]), 4), round(max(acc["foot_min"]), 4)],
                "walk_speed_normal_m_s_min_max": [round(min(acc["walk_speed_normal"]), 2),
                                                  round(max(acc["walk_speed_normal"]), 2)]}
        else:
            row["rest_auto_vs_cc_tpose_deg"] = {n: round(x, 1) for n, x in rest_diff.items()}
        report["rigs"][rig] = row
        print(json.dumps({rig: row}, indent=1))
    # the project's own export: auto keeps a zero T-pose
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    pose = Rotation.from_rotvec(rng.normal(0, 0.3, (60 * 24, 3))).as_matrix().reshape(60, 24, 3, 3)
    off = body.default_offsets(1.7).astype(np.float64)
    clip = bvh.smpl_clip(off, pose, np.zeros((60, 3)) + off[0], 30.0)
    rz, ra = bvh.retarget(clip, rest="zero"), bvh.retarget(clip, rest="auto")
    report["smpl_export_auto_vs_zero_deg"] = round(float(geodesic_deg(ra["global_rot"], rz["global_rot"]).max()), 4)
    report["smpl_export_rest"] = ra["info"]["rest"]
    print("smpl export, rest auto vs zero:", report["smpl_export_auto_vs_zero_deg"], "deg;", ra["info"]["rest"])
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
