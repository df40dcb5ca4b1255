"""OMOMO (Li et al., "Object Motion Guided Human Motion Synthesis", 2023) -> schema-1 sequences.

Input (``--root``): the folder with OMOMO's joblib pickles ``train_diffusion_manip_seq_joints24.p``
and ``test_diffusion_manip_seq_joints24.p`` (or any ``*.p`` there, or one pickle file), and
optionally ``captured_objects/<object>_cleaned_simplified.obj`` (two-part objects: ``..._top.obj``
/ ``..._bottom.obj``). Each pickle is a dict {index: sequence} with

    seq_name 'sub10_clothesstand_000', gender (str or 0-d array), betas (1, 16) SMPL-X shape,
    trans (T, 3), root_orient (T, 3), pose_body (T, 63) axis-angle (21 body joints),
    rest_offsets (24, 3), trans2joint (3,), obj_trans (T, 3, 1), obj_rot (T, 3, 3),
    obj_scale (T,), obj_com_pos (T, 3); two-part objects (vacuum, mop) add obj_bottom_trans,
    obj_bottom_rot, obj_bottom_scale.

Conventions (as OMOMO's own loader, ``manip/data/hand_foot_dataset.py`` of lijiaman/omomo_release):

- World Z up, floor z = 0; converted with C = -90° about x, (x, y, z) -> (x, z, -y) (det +1:
  a counter-clockwise turn about +Z becomes counter-clockwise about +Y).
- Skeleton: FK over the 24 SMPL joints from ``rest_offsets`` with the pelvis at
  ``trans - trans2joint`` (OMOMO sets the FK root to ``trans - trans2joint``); local rotations of
  joints 0-21 from root_orient / pose_body, hands 22/23 identity (OMOMO's FK gives them no
  rotation). ``offsets`` = rest_offsets, so FK reproduces ``joints`` by construction.
- Frame rate: no field; 30 fps (``--source-fps``).
- Object: ``obj_pos`` = obj_com_pos (the object's centre, the reference point the IMU-HOI code
  uses), ``obj_rot`` = obj_rot (the top part for two-part objects); mesh world vertices =
  obj_scale * obj_rot @ v + obj_trans (bottom part with the bottom fields), used only for contact
  distances. The synthesised object IMU sits at obj_pos, oriented as obj_rot.
- Split: by subject, sub1-15 train, sub16-17 test (OMOMO's); val = 10 % of train by sequence.
- ``--body-model`` (optional; SMPL-H preferred, SMPL-X accepted): body IMU positions from the
  mesh vertices ``body.IMU_VERTICES`` (SMPL-H topology only; an SMPL-X mesh falls back to
  joints), posed with OMOMO's betas and body pose and shifted onto the skeleton's pelvis; the
  skeleton (joints, offsets) stays OMOMO's. Without it the body IMUs sit at joints.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from imuhoi_jax.io.convert import common
from imuhoi_jax.io.convert.common import ConvertOptions, Item, Motion, ObjectPart, SmplParams

DATASET = "omomo"
SOURCE_FPS = 30.0
TWO_PART = ("vacuum", "mop")
TEST_SUBJECT_MIN = 16  # sub16, sub17
_REQUIRED = ("seq_name", "gender", "betas", "trans", "root_orient", "pose_body", "rest_offsets",
             "trans2joint", "obj_trans", "obj_rot", "obj_scale", "obj_com_pos")
_SUBJECT = re.compile(r"^(sub(\d+))_")


def find_pickles(root) -> list:
    """``root`` (a pickle file, or a folder) -> the OMOMO sequence pickles, sorted."""
    root = Path(root)
    if root.is_file():
        return [root]
    if not root.is_dir():
        raise FileNotFoundError(f"OMOMO root {root}: no such file or folder")
    files = sorted(root.glob("*_diffusion_manip_seq_joints24.p"))
    if not files:
        files = sorted(p for p in root.iterdir() if p.suffix in (".p", ".pkl") and p.is_file())
    if not files:
        raise FileNotFoundError(f"OMOMO root {root}: no train_diffusion_manip_seq_joints24.p / "
                                "test_diffusion_manip_seq_joints24.p (or other *.p) found")
    return files


def _arr(seq, key, shape, src):
    """seq[key] as float64 with ``shape`` (-1 = any length, T given by trans)."""
    a = np.asarray(seq[key], np.float64)
    ok = a.ndim == len(shape) and all(s == -1 or s == d for s, d in zip(shape, a.shape))
    if not ok:
        raise ValueError(f"{src}: key '{key}' has shape {a.shape}, expected "
                         f"({', '.join('T' if s == -1 else str(s) for s in shape)})")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{src}: key '{key}' has non-finite values")
    return a


def _per_frame(seq, key, T, src, tail):
    """A per-frame field (T, *tail), accepting a trailing singleton (OMOMO stores (T, 3, 1))."""
    a = np.asarray(seq[key], np.float64)
    if a.shape == (T,) + tail + (1,):
        a = a[..., 0]
    if a.shape != (T,) + tail:
        raise ValueError(f"{src}: key '{key}' has shape {a.shape}, expected {(T,) + tail} (T = {T} from 'trans')")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{src}: key '{key}' has non-finite values")
    return a


def _scale(seq, key, T, src):
    a = np.asarray(seq[key], np.float64)
    if a.size != T or a.ndim > 2:
        raise ValueError(f"{src}: key '{key}' has shape {a.shape}, expected ({T},) (T from 'trans')")
    a = a.reshape(T)
    if not np.all(np.isfinite(a) & (a > 0)):
        raise ValueError(f"{src}: key '{key}' has non-finite or non-positive values")
    return a


def object_name(seq_name: str) -> str:
    parts = seq_name.split("_")
    return parts[1] if len(parts) > 1 else ""


def load_object_parts(objects_dir, name: str) -> list | None:
    """Mesh vertices of an OMOMO object: [(vertices,)] one or two (top, bottom) arrays, or None."""
    if objects_dir is None:
        return None
    d = Path(objects_dir)
    if name in TWO_PART:
        top, bot = d / f"{name}_cleaned_simplified_top.obj", d / f"{name}_cleaned_simplified_bottom.obj"
        if top.is_file() and bot.is_file():
            return [common.load_mesh_vertices(top), common.load_mesh_vertices(bot)]
    f = d / f"{name}_cleaned_simplified.obj"
    if f.is_file():
        return [common.load_mesh_vertices(f)]
    return None


def sequence_to_motion(seq: dict, src: str, fps: float, meshes, with_model: bool) -> Motion:
    """One OMOMO sequence dict -> `Motion` (Z-up source frame)."""
    missing = [k for k in _REQUIRED if k not in seq]
    if missing:
        raise ValueError(f"{src}: missing keys {missing} (an OMOMO *_seq_joints24.p sequence has {list(_REQUIRED)})")
    name = common._as_str(seq["seq_name"])
    src = f"{src} ('{name}')"
    trans = _arr(seq, "trans", (-1, 3), src)
    T = trans.shape[0]
    root_orient = _per_frame(seq, "root_orient", T, src, (3,))
    pose_body = _per_frame(seq, "pose_body", T, src, (63,))
    offsets = _arr(seq, "rest_offsets", (24, 3), src)
    t2j = np.asarray(seq["trans2joint"], np.float64).reshape(-1)
    if t2j.shape != (3,):
        raise ValueError(f"{src}: key 'trans2joint' has {t2j.size} values, expected 3")
    betas = np.asarray(seq["betas"], np.float64).reshape(-1)
    gender = common._as_str(seq["gender"]).lower()
    obj_trans = _per_frame(seq, "obj_trans", T, src, (3,))
    obj_rot = common.orthonormalize(_per_frame(seq, "obj_rot", T, src, (3, 3)))
    obj_scale = _scale(seq, "obj_scale", T, src)
    com = _per_frame(seq, "obj_com_pos", T, src, (3,))
    obj = object_name(name)

    aa = np.concatenate([root_orient[:, None], pose_body.reshape(T, 21, 3)], 1)  # (T, 22, 3)
    pose = np.tile(np.eye(3), (T, 24, 1, 1))
    pose[:, :22] = common.rotvec_to_matrix(aa)
    root = trans - t2j  # OMOMO: FK root = trans - trans2joint

    parts = []
    if meshes:
        parts.append(ObjectPart(meshes[0], obj_rot, obj_trans, obj_scale))
        if len(meshes) > 1:
            for k in ("obj_bottom_trans", "obj_bottom_rot", "obj_bottom_scale"):
                if k not in seq:
                    raise ValueError(f"{src}: two-part object '{obj}' lacks key '{k}'")
            bt = _per_frame(seq, "obj_bottom_trans", T, src, (3,))
            br = common.orthonormalize(_per_frame(seq, "obj_bottom_rot", T, src, (3, 3)))
            bs = _scale(seq, "obj_bottom_scale", T, src)
            parts.append(ObjectPart(meshes[1], br, bt, bs))
    m = _SUBJECT.match(name)
    smpl = None
    if with_model:
        smpl = SmplParams(betas=betas, pose=aa, trans=trans, gender=gender, kinds=("smplh", "smplx"))
    return Motion(
        name=name, fps=fps, obj_pos=com, obj_rot=obj_rot, up="z", offsets=offsets, pose=pose,
        root=root, smpl=smpl, parts=parts, dataset=DATASET, subject=m.group(1) if m else "",
        object=obj, activity="", group=name, info={"gender": gender},
    )


def subject_split(name: str, file_name: str) -> str:
    """OMOMO's split: sub1-15 train, sub16-17 test; else the pickle's train_/test_ prefix."""
    m = _SUBJECT.match(name)
    if m:
        return "test" if int(m.group(2)) >= TEST_SUBJECT_MIN else "train"
    if file_name.startswith("test"):
        return "test"
    if file_name.startswith("train"):
        return "train"
    raise ValueError(f"OMOMO sequence '{name}' in {file_name}: cannot tell its subject (expected "
                     "'sub<N>_<object>_<k>') nor its split from the file name")


def convert(root, out, opts: ConvertOptions = ConvertOptions(), body_model=None, objects=None) -> dict:
    """Convert OMOMO under ``root`` into ``out``. -> the manifest (also written)."""
    import joblib

    files = find_pickles(root)
    base = Path(root) if Path(root).is_dir() else Path(root).parent
    objects_dir = Path(objects) if objects else base / "captured_objects"
    if not objects_dir.is_dir():
        objects_dir = None
    fps = opts.source_fps or SOURCE_FPS
    models = common.ModelCache(body_model) if body_model else None
    mesh_cache = {}
    items, seen = [], {}
    for f in files:
        d = joblib.load(f)
        if not isinstance(d, dict):
            raise ValueError(f"{f}: expected a dict of sequences, found {type(d).__name__}")
        for key in sorted(d, key=str):
            seq = d[key]
            src = f"{f.name}[{key!r}]"
            if not isinstance(seq, dict) or "seq_name" not in seq:
                raise ValueError(f"{src}: expected a sequence dict with 'seq_name'")
            name = common._as_str(seq["seq_name"])
            if name in seen:
                raise ValueError(f"OMOMO sequence '{name}' appears twice ({seen[name]} and {src})")
            seen[name] = src
            obj = object_name(name)
            if obj not in mesh_cache:
                mesh_cache[obj] = load_object_parts(objects_dir, obj)

            def load(seq=seq, src=src, obj=obj):
                return [sequence_to_motion(seq, src, fps, mesh_cache[obj], models is not None)]

            items.append(Item(name=name, group=name, load=load, split=subject_split(name, f.name),
                              info={"file": f.name}))
    missing = sorted(o for o, v in mesh_cache.items() if v is None)
    extra = {"object_meshes_missing": missing, "objects_dir": str(objects_dir) if objects_dir else None,
             "split_rule": f"subjects sub1-{TEST_SUBJECT_MIN - 1} train, sub{TEST_SUBJECT_MIN}+ test; "
                           f"val = {opts.val_frac:g} of train"}
    return common.write_dataset(DATASET, items, out, opts, source=str(root), models=models,
                                default_floor="keep", extra=extra)
