"""Build the real-motion libraries: CMU (shipped in the package) and Bandai Namco (outside it).

Reproduces: ``imuhoi_jax/assets/cmu_motion.npz`` and ``experiments/motion/bandai/`` (the real-motion
libraries every real-motion figure is measured on; their clip counts in docs/real-motion.md).

    .venv/bin/python experiments/build_motion_library.py --cmu ../shared/mocap/cmu --bandai ../shared/mocap/bandai

- **CMU** -> ``imuhoi_jax/assets/cmu_motion.npz``: the 46 clips of ``shared/mocap/cmu``
  (Character Creator CC_Base rig, 60 fps; skeleton ``cc``, the shipped CC T-pose rest), splits by
  subject (``realmotion.SUBJECT_SPLITS``: 06 test, 03 validation, 02 and 05 train). Credit: "The
  data used in this project was obtained from mocap.cs.cmu.edu. The database was created with
  funding from NSF EIA-0196217."
- **Bandai** -> ``experiments/motion/bandai/bandai_motion.npz`` with its ``LICENSE`` (CC BY-NC 4.0,
  copied from the source folder) and ``CREDITS.md``: the clips of Bandai-Namco-Research-
  Motiondataset-2 in ``shared/mocap/bandai`` (skeleton ``bandai``: position channels replace
  OFFSET, SMPL spine2 and hands interpolated, ``--rest auto`` T-pose solved per clip; 30 fps).
  Splits by style: ``elderly`` is real test B (never trained on, never used for selection); one
  clip per content of two other styles (rotating over contents) is validation; the rest train.
  It never goes into the package: what is trained on it carries the same license.

Each clip is stored compactly: local joint rotations as int16 quaternions (w, x, y, z; |error| <
2e-5), the root as float32, one offsets table per clip; ``meta`` (JSON) holds the library's name,
credit, license, fps and per clip its split, subject, description and retargeting facts. ``--only
cmu|bandai`` builds one. Prints one summary row per rig (docs/real-motion.md's table).
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import shutil
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from imuhoi_jax.io import bvh
from imuhoi_jax.motion import realmotion  # noqa: E402
from imuhoi_jax.io.convert.common import matrix_to_quat_np  # noqa: E402

BANDAI_OUT = ROOT / "experiments" / "motion" / "bandai"
BANDAI_TEST_STYLE = "elderly"
BANDAI_CREDIT = ("Motion data: Bandai-Namco-Research-Motiondataset-2, Bandai Namco Research Inc., CC BY-NC 4.0; "
                 "M. Kobayashi, C.-C. Liao, K. Inoue, S. Yojima, M. Takahashi, Motion Capture Dataset for "
                 "Practical Use of AI-based Motion Editing and Stylization, arXiv:2306.08861, 2023.")
BANDAI_NAME = re.compile(r"dataset-2_(?P<content>[a-z-]+)_(?P<style>[a-z]+)_(?P<number>\d+)$")


def bandai_splits(names: list[str]) -> dict:
    """name -> split: style ``elderly`` test; for the k-th content (sorted) the lowest-numbered clip
    of the training styles k % S and (k + S // 2) % S validation; the rest train."""
    parsed = {n: BANDAI_NAME.match(n).groupdict() for n in names}
    contents = sorted({p["content"] for p in parsed.values()})
    styles = sorted({p["style"] for p in parsed.values()} - {BANDAI_TEST_STYLE})
    out = {n: ("test" if p["style"] == BANDAI_TEST_STYLE else "train") for n, p in parsed.items()}
    for k, content in enumerate(contents):
        for style in {styles[k % len(styles)], styles[(k + len(styles) // 2) % len(styles)]}:
            cands = sorted((int(p["number"]), n) for n, p in parsed.items()
                           if p["content"] == content and p["style"] == style)
            if cands:
                out[cands[0][1]] = "val"
    return out


def _store(arrays, name, r):
    arrays[f"{name}/quat"] = np.round(matrix_to_quat_np(r["pose"]) * realmotion.QUAT_SCALE).astype(np.int16)
    arrays[f"{name}/root"] = r["root"].astype(np.float32)
    arrays[f"{name}/offsets"] = r["offsets"].astype(np.float32)


def _save(out: Path, arrays, meta):
    arrays["meta"] = np.array(json.dumps(meta))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(out)
    n = sum(c["n_frames"] for c in meta["clips"])
    print(f"{len(meta['clips'])} clips, {n} frames ({n / realmotion.FPS / 60:.2f} min) -> {out} "
          f"({out.stat().st_size / 1e6:.2f} MB)")


def _row(rig, infos, n_clips):
    worst = max(infos, key=lambda i: i["fk_err_max_m"])
    interp = sorted({j for i in infos for j in i["interpolated"]})
    rests = sorted({i["rest"].split(" (")[0] for i in infos})
    return {"rig": rig, "translation": sorted({i["translation"] for i in infos}), "rest": rests,
            "interpolated": interp, "clips": n_clips, "worst_fk_mm": round(1000 * worst["fk_err_max_m"], 3),
            "worst_clip": Path(worst["source"]).stem}


def build_cmu(root: Path, out: Path) -> dict:
    index = {}
    with open(root / "index.csv") as f:
        for row in csv.DictReader(f):
            index[f"{int(row['Subject']):03d}_{int(row['Trial #']):02d}"] = row["Motion Description"]
    arrays, clips, infos = {}, [], []
    for p in sorted(root.glob("[0-9][0-9][0-9]_[0-9][0-9].bvh")):
        r = bvh.retarget(bvh.read_bvh(p), skeleton="cc", fps=realmotion.FPS)
        name = p.stem
        _store(arrays, name, r)
        subject = name[:3]
        infos.append(r["info"])
        clips.append({"name": name, "subject": subject, "description": index.get(name, ""),
                      "split": realmotion.SUBJECT_SPLITS[subject], "n_frames": int(r["pose"].shape[0]),
                      "fk_err_max_mm": round(1000 * r["info"]["fk_err_max_m"], 2)})
        print(f"{name}: {r['pose'].shape[0]:4d} frames, {clips[-1]['split']:5s}, FK err "
              f"{clips[-1]['fk_err_max_mm']:.2f} mm  {clips[-1]['description']}")
    meta = {"source": "CMU Graphics Lab Motion Capture Database, subjects 02, 03, 05, 06, as BVH on "
                      "the Character Creator CC_Base rig (IClone-CMU-Mocap conversion)",
            "credit": realmotion.CREDIT, "fps": realmotion.FPS, "quat_scale": realmotion.QUAT_SCALE,
            "made_by": "experiments/build_motion_library.py (imuhoi_jax.io.bvh.retarget, skeleton cc)",
            "clips": clips}
    _save(out, arrays, meta)
    return _row("cc (CMU, IClone conversion)", infos, len(clips))


def build_bandai(root: Path, out_dir: Path) -> dict:
    from tqdm import tqdm

    files = sorted(p for p in root.glob("dataset-2_*.bvh") if BANDAI_NAME.match(p.stem))
    if not files:
        raise SystemExit(f"{root}: no dataset-2_*.bvh files")
    splits = bandai_splits([p.stem for p in files])
    arrays, clips, infos = {}, [], []
    t0 = time.perf_counter()
    for p in tqdm(files, desc="bandai", unit="clip"):
        r = bvh.retarget(bvh.read_bvh(p), skeleton="auto", fps=realmotion.FPS)
        info = r["info"]
        g = BANDAI_NAME.match(p.stem).groupdict()
        _store(arrays, p.stem, r)
        infos.append(info)
        clips.append({"name": p.stem, "subject": f"bandai_{g['style']}", "description": g["content"],
                      "style": g["style"], "split": splits[p.stem], "n_frames": int(r["pose"].shape[0]),
                      "fk_err_max_mm": round(1000 * info["fk_err_max_m"], 4), "rest": info["rest"],
                      "hinges": info.get("rest_solve", {}).get("hinges", {})})
    print(f"retargeted {len(files)} clips in {time.perf_counter() - t0:.0f} s")
    lic = root / "LICENSE"
    meta = {"name": "bandai", "source": "Bandai-Namco-Research-Motiondataset-2 (the clips numbered 1 mod 3), "
                                        "BVH, Maya-style rig", "credit": BANDAI_CREDIT,
            "license": "CC BY-NC 4.0 (non-commercial use, with attribution)", "fps": realmotion.FPS,
            "quat_scale": realmotion.QUAT_SCALE, "test_style": BANDAI_TEST_STYLE,
            "made_by": "experiments/build_motion_library.py (imuhoi_jax.io.bvh.retarget, skeleton auto -> bandai, "
                       "rest auto)", "clips": clips}
    out_dir.mkdir(parents=True, exist_ok=True)
    _save(out_dir / "bandai_motion.npz", arrays, meta)
    if lic.is_file():
        shutil.copyfile(lic, out_dir / "LICENSE")
    by = {s: sum(c["n_frames"] for c in clips if c["split"] == s) for s in ("train", "val", "test")}
    (out_dir / "CREDITS.md").write_text(
        "# Bandai Namco real-motion library (CC BY-NC 4.0)\n\n"
        f"{BANDAI_CREDIT}\n\n"
        "`bandai_motion.npz`: the clips of the dataset numbered 1 modulo 3, retargeted to SMPL-24 by\n"
        "`experiments/build_motion_library.py` (`imuhoi_jax.io.bvh.retarget`, skeleton `bandai`, rest `auto`).\n"
        "License: CC BY-NC 4.0 (`LICENSE`): non-commercial use only, with the credit above. Anything\n"
        "trained on this library (weights included) carries the same terms.\n\n"
        f"Splits by style: `{BANDAI_TEST_STYLE}` is the real test split B ({by['test']} frames), validation "
        f"{by['val']} frames, train {by['train']} frames.\n")
    return _row("bandai (Maya-style)", infos, len(clips))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cmu", "--mocap", dest="cmu", default="../shared/mocap/cmu",
                    help="folder of the CMU BVH clips + index.csv")
    ap.add_argument("--bandai", default="../shared/mocap/bandai", help="folder of the Bandai BVH clips + LICENSE")
    ap.add_argument("--out", default=str(realmotion.LIBRARY_PATH), help="the CMU library .npz")
    ap.add_argument("--bandai-out", default=str(BANDAI_OUT), help="the Bandai library folder")
    ap.add_argument("--only", choices=("cmu", "bandai"), default=None, help="build one library")
    a = ap.parse_args(argv)
    rows = []
    if a.only in (None, "cmu"):
        rows.append(build_cmu(Path(a.cmu), Path(a.out)))
    if a.only in (None, "bandai"):
        rows.append(build_bandai(Path(a.bandai), Path(a.bandai_out)))
    for r in rows:
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
