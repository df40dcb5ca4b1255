"""Build the real-motion library shipped in the package (``imuhoi_jax/assets/cmu_motion.npz``).

Converts the 46 CMU clips of ``shared/mocap/cmu`` (Character Creator CC_Base rig, 60 fps) with
``imuhoi_jax.bvh.retarget`` (skeleton "cc", the shipped T-pose rest, 30 fps) and stores each clip
compactly: local joint rotations as int16 quaternions (w, x, y, z; |error| < 2e-5), the root as
float32, one offsets table per clip. Splits are by subject (``realmotion.SUBJECT_SPLITS``).

    .venv/bin/python experiments/build_motion_library.py --mocap ../shared/mocap/cmu

CMU credit (required): "The data used in this project was obtained from mocap.cs.cmu.edu. The
database was created with funding from NSF EIA-0196217."
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from imuhoi_jax import bvh, realmotion  # noqa: E402
from imuhoi_jax.convert.common import matrix_to_quat_np  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mocap", default="../shared/mocap/cmu", help="folder of the CMU BVH clips + index.csv")
    ap.add_argument("--out", default=str(realmotion.LIBRARY_PATH), help="output .npz")
    a = ap.parse_args(argv)
    root = Path(a.mocap)
    index = {}
    with open(root / "index.csv") as f:
        for row in csv.DictReader(f):
            index[f"{int(row['Subject']):03d}_{int(row['Trial #']):02d}"] = row["Motion Description"]
    arrays, clips = {}, []
    for p in sorted(root.glob("[0-9][0-9][0-9]_[0-9][0-9].bvh")):
        r = bvh.retarget(bvh.read_bvh(p), skeleton="cc", fps=realmotion.FPS)
        name = p.stem
        q = matrix_to_quat_np(r["pose"])
        arrays[f"{name}/quat"] = np.round(q * realmotion.QUAT_SCALE).astype(np.int16)
        arrays[f"{name}/root"] = r["root"].astype(np.float32)
        arrays[f"{name}/offsets"] = r["offsets"].astype(np.float32)
        subject = name[:3]
        clips.append({"name": name, "subject": subject, "description": index.get(name, ""),
                      "split": realmotion.SUBJECT_SPLITS[subject], "n_frames": int(r["pose"].shape[0]),
                      "fk_err_max_mm": round(1000 * r["info"]["fk_err_max_m"], 2)})
        print(f"{name}: {r['pose'].shape[0]:4d} frames, {clips[-1]['split']:5s}, FK err "
              f"{clips[-1]['fk_err_max_mm']:.2f} mm  {clips[-1]['description']}")
    meta = {"source": "CMU Graphics Lab Motion Capture Database, subjects 02, 03, 05, 06, as BVH on "
                      "the Character Creator CC_Base rig (IClone-CMU-Mocap conversion)",
            "credit": realmotion.CREDIT, "fps": realmotion.FPS, "quat_scale": realmotion.QUAT_SCALE,
            "made_by": "experiments/build_motion_library.py (imuhoi_jax.bvh.retarget, skeleton cc)",
            "clips": clips}
    arrays["meta"] = np.array(json.dumps(meta))
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, **arrays)
    n = sum(c["n_frames"] for c in clips)
    print(f"{len(clips)} clips, {n} frames ({n / realmotion.FPS / 60:.2f} min) -> {out} "
          f"({out.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
