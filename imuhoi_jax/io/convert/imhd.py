"""IMHD² (Zhao et al., "I'M HOI", CVPR 2024) -> schema-1 sequences.

Input (``--root``): the dataset folder with

    ground_truth/<date>/<date>_<subject>_<object>/<motion>/gt_<part>_<start>_<end>.pkl
        smplPose (T, 66) axis-angle (root + 21 body joints), smplHandPose (T, 90),
        smplShape (T, 16), smplTrans (T, 3), objectRot (T, 3) axis-angle, objectTrans (T, 3)
    imu_preprocessed/<same path>/imu_<part>_<start>_<end>.pkl
        objectImuOri (T, 3) axis-angle sensor-to-world, objectImuAcc (T, 3) world frame, m/s²
    object_templates/<object>/<object>_simplified_transformed.obj

Conventions:

- 60 fps (``--source-fps``), converted to 30 fps by decimation (frames 0, 2, 4, ...; the real
  object-IMU acceleration is low-passed with [1, 2, 1] / 4 first, against aliasing).
- A recording is one ``<motion>`` folder; its parts are concatenated in order of ``<start>``
  (an ``<end>`` of -1 means "to the end"; lengths always come from the arrays). Parts that
  overlap lose their overlapping first frames; a gap starts a new sequence ``<name>_s<k>``
  (runs under 1 s are dropped).
- World: each capture date has its own calibrated frame. ``--up-axis auto`` (default) reads the
  up axis from the body (the mean of the pelvis's up direction, snapped to a signed axis; it must
  be within 37° of one); ``--up-axis y|z|x|-y|...`` fixes it. Floor: lowest mesh vertex at y = 0.
- Body: SMPL-H (``--body-model`` required; IMHD² uses the neutral model, 16 betas:
  smplh/neutral/model.npz), betas = mean of smplShape over frames. Joints / offsets / IMU
  vertices as for BEHAVE.
- Object: templates are mean-centred (as IMHD²'s visualiser), world = R(objectRot) v +
  objectTrans, so obj_pos = objectTrans (the template centre). Object name from the sequence
  folder, 'bat' -> 'baseball' (the template's name).
- Object IMU: the real one (orientation C R(objectImuOri), acceleration C acc with gravity removed
  when present, see ``--obj-imu-gravity``); ``--synth-object-imu`` synthesises it at obj_pos
  instead. If any part lacks its imu_*.pkl, the recording's object IMU is synthesised.
- Split: none published: 80/20 by recording (seeded), val = 10 % of train.
"""

from __future__ import annotations

import pickle
import re
import warnings
from pathlib import Path

import numpy as np

from imuhoi_jax.io.convert import common
from imuhoi_jax.io.convert.common import ConvertOptions, Item, Motion, ObjectPart, SmplParams

DATASET = "imhd"
SOURCE_FPS = 60.0
OBJECT_ALIASES = {"bat": "baseball"}
MIN_SEGMENT_S = 1.0  # runs between gaps shorter than this are dropped
GT_FILE = re.compile(r"^gt_(\d+)_(\d+)_(-?\d+)\.pkl$")
_GT_KEYS = ("smplPose", "smplShape", "smplTrans", "objectRot", "objectTrans")


def _load_pickle(path):
    try:
        with open(path, "rb") as f:
            return pickle.load(f, encoding="latin1")
    except Exception:
        import joblib

        return joblib.load(path)


def find_recordings(root) -> list:
    """-> [(motion folder, relative path under ground_truth, sorted [(part, start, end, file)])]."""
    gt = Path(root) / "ground_truth"
    if not gt.is_dir():
        raise FileNotFoundError(f"IMHD² root {root}: no ground_truth/ folder")
    recs = {}
    for f in sorted(gt.rglob("gt_*.pkl")):
        m = GT_FILE.match(f.name)
        if not m:
            raise ValueError(f"{f}: unexpected file name, expected gt_<part>_<start>_<end>.pkl")
        recs.setdefault(f.parent, []).append((int(m.group(1)), int(m.group(2)), int(m.group(3)), f))
    if not recs:
        raise FileNotFoundError(f"IMHD² root {root}: no gt_<part>_<start>_<end>.pkl under {gt}")
    return [(d, d.relative_to(gt), sorted(p, key=lambda x: (x[1], x[0]))) for d, p in sorted(recs.items())]


def recording_name(rel: Path) -> tuple:
    """'<date>/<date>_<subject>_<object>/<motion>' -> (date, seq, motion, '<seq>_<motion>')."""
    p = list(rel.parts)[-3:]
    p = [""] * (3 - len(p)) + p
    date, seq, motion = p
    name = "_".join(x for x in ([] if (not date or seq.startswith(date)) else [date]) + [seq, motion] if x)
    return date, seq, motion, name


def object_of(seq_folder: str, templates_dir) -> str:
    """'<date>_<subject>_<object...>' -> the object (template) name, 'bat' -> 'baseball'."""
    tokens = seq_folder.split("_")
    obj = "_".join(tokens[2:]) if len(tokens) > 2 else seq_folder
    obj = OBJECT_ALIASES.get(obj, obj)
    if templates_dir is not None and not (Path(templates_dir) / obj).is_dir():
        names = sorted((p.name for p in Path(templates_dir).iterdir() if p.is_dir()), key=len, reverse=True)
        for n in names:  # the longest template name found in the folder name
            if n in seq_folder or any(OBJECT_ALIASES.get(t) == n for t in tokens):
                return n
    return obj


def load_template(templates_dir, obj: str):
    """Mean-centred template vertices (V, 3), or None."""
    if templates_dir is None:
        return None
    d = Path(templates_dir) / obj
    cands = [d / f"{obj}_simplified_transformed.obj"] + sorted(d.glob("*simplified*.obj")) + sorted(d.glob("*.obj"))
    for c in cands:
        if c.is_file():
            v = common.load_mesh_vertices(c)
            return v - v.mean(0)
    return None


def _field(rec, key, T, width, src):
    a = np.asarray(rec[key], np.float64)
    if a.ndim == 1 and width is not None and a.shape == (width,):
        a = np.tile(a, (T, 1))
    if a.shape != (T, width):
        raise ValueError(f"{src}: key '{key}' has shape {a.shape}, expected ({T}, {width}) (T from 'smplPose')")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{src}: key '{key}' has non-finite values")
    return a


def read_part(path):
    rec = _load_pickle(path)
    if not isinstance(rec, dict):
        raise ValueError(f"{path}: expected a dict, found {type(rec).__name__}")
    missing = [k for k in _GT_KEYS if k not in rec]
    if missing:
        raise ValueError(f"{path}: missing keys {missing} (an IMHD² gt file has {list(_GT_KEYS)} and smplHandPose)")
    pose = np.asarray(rec["smplPose"], np.float64)
    if pose.ndim != 2 or pose.shape[1] != 66:
        raise ValueError(f"{path}: key 'smplPose' has shape {pose.shape}, expected (T, 66)")
    T = pose.shape[0]
    hand = np.zeros((T, 90))
    if "smplHandPose" in rec:
        h = np.asarray(rec["smplHandPose"], np.float64).reshape(T, -1)
        if h.shape[1] == 90:
            hand = h
    shape = np.asarray(rec["smplShape"], np.float64)
    shape = shape.reshape(-1, shape.shape[-1]) if shape.ndim else shape
    return {"pose": np.concatenate([pose, hand], 1), "betas": shape,
            "trans": _field(rec, "smplTrans", T, 3, path), "obj_aa": _field(rec, "objectRot", T, 3, path),
            "obj_t": _field(rec, "objectTrans", T, 3, path), "T": T}


def read_imu(path, T):
    rec = _load_pickle(path)
    for k in ("objectImuOri", "objectImuAcc"):
        if k not in rec:
            raise ValueError(f"{path}: missing key '{k}'")
    ori = _field(rec, "objectImuOri", T, 3, path)
    acc = _field(rec, "objectImuAcc", T, 3, path)
    return ori, acc


def read_recording(root, motion_dir, rel, parts, fps, templates_dir, tcache) -> list:
    """One motion folder -> list of `Motion` (one per contiguous run of parts)."""
    date, seq, motion, name = recording_name(rel)
    imu_dir = Path(root) / "imu_preprocessed" / rel
    segs, cur, next_start = [], [], None
    imu_ok = True
    for part, start, end, f in parts:
        d = read_part(f)
        T = d["T"]
        if end != -1 and T not in (end - start, end - start + 1):
            warnings.warn(f"{f}: {T} frames, but the name says {start}..{end}")
        imu_f = imu_dir / f.name.replace("gt_", "imu_", 1)
        if imu_f.is_file():
            d["imu_ori"], d["imu_acc"] = read_imu(imu_f, T)
        else:
            imu_ok = False
        if next_start is not None and start < next_start:  # overlap: drop the repeated frames
            k = next_start - start
            if k >= T:
                continue
            d = {key: (v[k:] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == T else v)
                 for key, v in d.items()}
            d["T"], start = T - k, next_start
        if next_start is not None and start > next_start and cur:
            segs.append(cur)
            cur = []
        cur.append(d)
        next_start = start + d["T"]
    if cur:
        segs.append(cur)
    short = [s for s in segs if sum(d["T"] for d in s) < MIN_SEGMENT_S * fps]
    if short:
        warnings.warn(f"IMHD² {name}: {len(short)} run(s) shorter than {MIN_SEGMENT_S:g} s between gaps dropped")
        segs = [s for s in segs if not any(s is x for x in short)]
    obj = object_of(seq, templates_dir)
    if obj not in tcache:
        tcache[obj] = load_template(templates_dir, obj)
    tmpl = tcache[obj]
    tokens = seq.split("_")
    motions = []
    for k, seg in enumerate(segs):
        cat = lambda key: np.concatenate([d[key] for d in seg], 0)  # noqa: E731
        pose = cat("pose")
        T = pose.shape[0]
        betas = np.concatenate([d["betas"].reshape(-1, d["betas"].shape[-1]) for d in seg], 0).mean(0)
        obj_rot = common.rotvec_to_matrix(cat("obj_aa"))
        obj_pos = cat("obj_t")
        acc = ori = None
        if imu_ok:
            acc, ori = cat("imu_acc"), common.rotvec_to_matrix(cat("imu_ori"))
        motions.append(Motion(
            name=name if len(segs) == 1 else f"{name}_s{k}", fps=fps, obj_pos=obj_pos, obj_rot=obj_rot,
            up="auto", smpl=SmplParams(betas=betas, pose=pose.reshape(T, 52, 3), trans=cat("trans"),
                                       gender="neutral", kinds=("smplh",)),
            parts=[ObjectPart(tmpl, obj_rot, obj_pos)] if tmpl is not None else [],
            obj_imu_acc=acc, obj_imu_ori=ori, dataset=DATASET,
            subject=tokens[1] if len(tokens) > 1 else "", object=obj, activity=motion, group=name,
            info={"date": date, "parts": [p[3].name for p in parts], "real_object_imu_files": imu_ok}))
    return motions


def convert(root, out, opts: ConvertOptions = ConvertOptions(), body_model=None, objects=None) -> dict:
    """Convert IMHD² under ``root`` into ``out``. -> the manifest (also written)."""
    recs = find_recordings(root)
    if not body_model:
        raise ValueError(common.model_help("IMHD²", "smplh", "neutral")
                         + " (IMHD² carries no skeleton: joints come from the SMPL-H model.)")
    models = common.ModelCache(body_model)
    templates_dir = Path(objects) if objects else Path(root) / "object_templates"
    if not templates_dir.is_dir():
        templates_dir = None
    fps = opts.source_fps or SOURCE_FPS
    tcache = {}
    items = []
    for d, rel, parts in recs:
        name = recording_name(rel)[3]
        items.append(Item(name=name, group=name, split=None, info={"path": str(rel)},
                          load=lambda d=d, rel=rel, parts=parts: read_recording(
                              root, d, rel, parts, fps, templates_dir, tcache)))
    extra = {"templates_dir": str(templates_dir) if templates_dir else None,
             "split_rule": f"generated: {1 - opts.test_frac:.0%}/{opts.test_frac:.0%} by recording "
                           f"(seed {opts.seed}), val = {opts.val_frac:g} of train"}
    return common.write_dataset(DATASET, items, out, opts, source=str(root), models=models,
                                default_floor="auto", extra=extra)
