"""BEHAVE (Bhatnagar et al., CVPR 2022), 30 fps parameters -> schema-1 sequences.

Input (``--root``): the unpacked ``behave-30fps-params-v1`` folder, with or without a
``sequences/`` level, one folder per recording ``<Date>_<Sub>_<object>[_<action>][_part<k>]``:

    info.json          {"gender": "male" | "female", "cat": object name, ...}
    smpl_fit_all.npz   poses (T, 156) SMPL-H axis-angle (root, 21 body, 2 x 15 hand joints),
                       betas (T, 10), trans (T, 3), frame_times (T,) ('t0003.000' strings or s)
    object_fit_all.npz angles (T', 3) axis-angle, trans (T', 3), frame_times (T',)

plus ``objects/<name>/<name>_f*.ply`` (the simplified mesh used for the registration) or
``objects/<name>/<name>.obj`` and ``split.json`` ({"train": [...], "test": [...]}) next to the
sequences (``--objects`` / ``--split`` point elsewhere).

Conventions:

- World: the first Kinect's camera frame (y down, z forward), turned to Y-up by 180° about x,
  (x, y, z) -> (x, -y, -z); then the floor is put at y = 0 (lowest mesh vertex, 1st percentile).
- Human and object streams are aligned by the intersection of their frame_times (rounded to
  1 ms); a gap longer than 1.5 frames in the common times splits the recording into runs
  ``<name>_s<k>`` (runs under 1 s are dropped).
- Body: SMPL-H (no skeleton in the data, so ``--body-model`` is required: SMPLH_MALE /
  SMPLH_FEMALE, chosen by info.json's gender). betas: mean over frames. Joints = the model's SMPL
  24 joints (hands 22/23 = middle-finger bases); offsets from the model's rest joints, so FK of
  (offsets, pose, root) reproduces them; body IMU positions = mesh vertices body.IMU_VERTICES.
- Object: the fit transforms the template *centred on the simplified mesh's vertex mean*
  (as BEHAVE's tools/parse_obj_pose.py): obj_pos = trans (that centre), obj_rot = R(angles).
- ``_part<k>`` recordings (a sequence BEHAVE split where frames could not be registered) are kept
  as separate sequences (merging them would put a jump in the motion) but always share their
  base sequence's split; a part split.json does not list takes the base name's split.
- Split: split.json's train / test (val = 10 % of train, by base sequence); without split.json an
  80/20 split of the base sequences. Cropping: see docs/datasets.md.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from imuhoi_jax.io.convert import common
from imuhoi_jax.io.convert.common import ConvertOptions, Item, Motion, ObjectPart, SmplParams

DATASET = "behave"
SOURCE_FPS = 30.0
_PART = re.compile(r"^(.*)_part(\d+)$")
MIN_RUN_S = 1.0


def find_sequences(root) -> list:
    """Recording folders (holding smpl_fit_all.npz) under root/sequences or root, sorted."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"BEHAVE root {root}: no such folder")
    for base in (root / "sequences", root):
        if base.is_dir():
            found = sorted(p for p in base.iterdir() if p.is_dir() and (p / "smpl_fit_all.npz").is_file())
            if found:
                return found
    raise FileNotFoundError(f"BEHAVE root {root}: no sequence folders with smpl_fit_all.npz in "
                            f"{root / 'sequences'} or {root}")


def base_name(name: str) -> str:
    m = _PART.match(name)
    return m.group(1) if m else name


def parse_frame_times(ft, src) -> np.ndarray:
    """frame_times ('t0003.000' strings, bytes or numbers) -> seconds (T,) float64."""
    a = np.asarray(ft)
    if a.dtype.kind in "iuf":
        return a.astype(np.float64).reshape(-1)
    try:
        s = np.char.strip(a.astype(str))
        return np.char.lstrip(s, "tT").astype(np.float64).reshape(-1)
    except ValueError as e:
        raise ValueError(f"{src}: frame_times are not 't<seconds>' strings or numbers ({e})") from None


def _load_npz(path, keys):
    if not Path(path).is_file():
        raise FileNotFoundError(f"{path}: missing (a BEHAVE 30 fps recording has smpl_fit_all.npz "
                                "and object_fit_all.npz)")
    with np.load(path, allow_pickle=True) as z:
        missing = [k for k in keys if k not in z.files]
        if missing:
            raise ValueError(f"{path}: missing keys {missing} (has {sorted(z.files)})")
        return {k: z[k] for k in z.files}


def load_template(objects_dir, name: str):
    """Object template centred on its simplified mesh's vertex mean -> (V, 3) or None.

    Uses ``<name>/<name>_f*.ply`` (or any ``*_f<digits>.ply`` there, e.g. monitor_closed_f1000)
    for both the vertices and the centre; without one, ``<name>/<name>.obj`` centred on itself.
    """
    if objects_dir is None:
        return None
    d = Path(objects_dir) / name
    if not d.is_dir():
        return None
    simp = sorted(d.glob(f"{name}_f*.ply")) or sorted(p for p in d.glob("*.ply") if re.search(r"_f\d+\.ply$", p.name))
    if simp:
        v = common.load_mesh_vertices(simp[0])
        return v - v.mean(0)
    full = d / f"{name}.obj"
    if full.is_file():
        v = common.load_mesh_vertices(full)
        return v - v.mean(0)
    return None


def read_recording(seq_dir: Path, objects_dir, fps_opt, template_cache) -> list:
    """One recording folder -> list of `Motion` (one per contiguous run of common frames)."""
    name = seq_dir.name
    smpl = _load_npz(seq_dir / "smpl_fit_all.npz", ("poses", "betas", "trans", "frame_times"))
    obj = _load_npz(seq_dir / "object_fit_all.npz", ("angles", "trans", "frame_times"))
    info_path = seq_dir / "info.json"
    info = common.read_json(info_path) if info_path.is_file() else {}
    gender = info.get("gender", smpl.get("gender"))
    if gender is None:
        raise ValueError(f"{seq_dir}: no info.json with 'gender' (needed to pick SMPLH_MALE / SMPLH_FEMALE)")
    gender = common._as_str(gender).lower()
    if gender not in ("male", "female", "neutral"):
        raise ValueError(f"{info_path}: gender {gender!r}, expected 'male' or 'female'")
    tokens = base_name(name).split("_")
    cat = common._as_str(info["cat"]) if "cat" in info else (tokens[2] if len(tokens) > 2 else "")

    poses = np.asarray(smpl["poses"], np.float64)
    T = poses.shape[0]
    src = seq_dir / "smpl_fit_all.npz"
    if poses.ndim != 2 or poses.shape[1] != 156:
        raise ValueError(f"{src}: key 'poses' has shape {poses.shape}, expected (T, 156) SMPL-H axis-angle")
    trans = np.asarray(smpl["trans"], np.float64)
    if trans.shape != (T, 3):
        raise ValueError(f"{src}: key 'trans' has shape {trans.shape}, expected ({T}, 3)")
    betas = np.asarray(smpl["betas"], np.float64)
    betas = betas.reshape(-1, betas.shape[-1]).mean(0) if betas.ndim == 2 else betas.reshape(-1)
    th = parse_frame_times(smpl["frame_times"], src)
    osrc = seq_dir / "object_fit_all.npz"
    angles = np.asarray(obj["angles"], np.float64)
    otrans = np.asarray(obj["trans"], np.float64)
    to = parse_frame_times(obj["frame_times"], osrc)
    if angles.shape != (len(to), 3) or otrans.shape != (len(to), 3):
        raise ValueError(f"{osrc}: angles {angles.shape} / trans {otrans.shape}, expected ({len(to)}, 3) "
                         "(one row per frame_times entry)")
    if len(th) != T:
        raise ValueError(f"{src}: {len(th)} frame_times for {T} poses")
    kh, ko = np.round(th * 1000).astype(np.int64), np.round(to * 1000).astype(np.int64)
    for k, f in ((kh, src), (ko, osrc)):
        if len(np.unique(k)) != len(k):
            raise ValueError(f"{f}: repeated frame_times")
    common_t, ih, io = np.intersect1d(kh, ko, assume_unique=True, return_indices=True)
    fps = fps_opt or SOURCE_FPS
    runs = common.contiguous_runs(common_t / 1000.0, fps, min_frames=int(MIN_RUN_S * fps))
    if not runs:
        warnings.warn(f"BEHAVE {name}: no run of >= {MIN_RUN_S:g} s with both human and object fits; skipped")
        return []
    if cat not in template_cache:
        template_cache[cat] = load_template(objects_dir, cat)
    tmpl = template_cache[cat]
    motions = []
    for r, (a, b) in enumerate(runs):
        hi, oi = ih[a:b], io[a:b]
        obj_rot = common.rotvec_to_matrix(angles[oi])
        obj_pos = otrans[oi]
        parts = [ObjectPart(tmpl, obj_rot, obj_pos)] if tmpl is not None else []
        sm = SmplParams(betas=betas, pose=poses[hi].reshape(-1, 52, 3), trans=trans[hi],
                        gender=gender, kinds=("smplh",))
        motions.append(Motion(
            name=name if len(runs) == 1 else f"{name}_s{r}", fps=fps, obj_pos=obj_pos, obj_rot=obj_rot,
            up="-y", smpl=sm, parts=parts, dataset=DATASET, subject=tokens[1] if len(tokens) > 1 else "",
            object=cat, activity="_".join(tokens[3:]), group=base_name(name),
            info={"gender": gender, "frame_time_start_s": float(common_t[a] / 1000.0),
                  "human_frames": int(T), "object_frames": int(len(to)),
                  "common_frames": int(len(common_t))}))
    return motions


def read_split(path) -> dict | None:
    """split.json -> {sequence name: 'train' | 'test'} (None when absent)."""
    if path is None or not Path(path).is_file():
        return None
    s = common.read_json(path)
    if not isinstance(s, dict) or not all(isinstance(s.get(k, []), list) for k in ("train", "test")):
        raise ValueError(f"{path}: expected {{\"train\": [names], \"test\": [names]}}")
    out = {}
    for k in ("train", "test"):
        for n in s.get(k, []):
            out[str(n)] = k
    return out


def convert(root, out, opts: ConvertOptions = ConvertOptions(), body_model=None, objects=None,
            split_file=None) -> dict:
    """Convert BEHAVE under ``root`` into ``out``. -> the manifest (also written)."""
    seq_dirs = find_sequences(root)
    if not body_model:
        raise ValueError(common.model_help("BEHAVE", "smplh", ("male", "female"))
                         + " (BEHAVE carries no skeleton: joints come from the SMPL-H model.)")
    models = common.ModelCache(body_model)
    root = Path(root)
    objects_dir = Path(objects) if objects else next(
        (d for d in (root / "objects", root.parent / "objects") if d.is_dir()), None)
    split_path = Path(split_file) if split_file else next(
        (p for p in (root / "split.json", root.parent / "split.json") if p.is_file()), None)
    if split_file and not Path(split_file).is_file():
        raise FileNotFoundError(f"--split {split_file}: no such file")
    fixed = read_split(split_path)
    fps = opts.source_fps
    cache = {}
    items, unlisted = [], []
    for d in seq_dirs:
        split = None
        if fixed is not None:
            split = fixed.get(d.name, fixed.get(base_name(d.name)))
            if split is None:
                unlisted.append(d.name)
        items.append(Item(name=d.name, group=base_name(d.name), split=split,
                          load=lambda d=d: read_recording(d, objects_dir, fps, cache)))
    if unlisted:
        warnings.warn(f"BEHAVE: {len(unlisted)} recordings not in {split_path} (e.g. {unlisted[0]}); "
                      f"they get a generated {1 - opts.test_frac:.0%}/{opts.test_frac:.0%} split")
    extra = {"split_file": str(split_path) if split_path else None,
             "objects_dir": str(objects_dir) if objects_dir else None,
             "unlisted_in_split": unlisted}
    return common.write_dataset(DATASET, items, out, opts, source=str(root), models=models,
                                default_floor="auto", extra=extra)
