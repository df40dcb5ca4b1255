"""`imuhoi convert bvh`: BVH motion (any rig: Character Creator, CMU MotionBuilder-friendly, Rokoko,
Xsens MVN, the project's own export, or a user joint map) -> one schema-1 sequence per clip.

Each clip is retargeted to SMPL-24 (``imuhoi_jax.bvh.retarget``), then either composed into an HOI
sequence (``objects="compose"``: ``imuhoi_jax.compose``, a catalogue object picked up where a hand
goes) or written as body motion with a static object away from the body and no contact
(``objects="none"``); the IMUs are synthesised (DESIGN section 3) with the chosen noise. All clips
are read and converted before anything is written: a bad file leaves the output folder untouched.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

from .. import bvh as B
from .. import data, dataset, imu


def _files(root) -> list[Path]:
    root = Path(root)
    if root.is_file():
        return [root]
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such file or folder")
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() == ".bvh")
    if not files:
        raise FileNotFoundError(f"{root}: no .bvh files")
    return files


def clip_from_bvh(path, skeleton="auto", rest=None, height=None, fps: float = 30.0, translation="auto"):
    """A BVH file -> (``realmotion.Clip``, retarget info)."""
    from ..realmotion import Clip

    r = B.retarget(B.read_bvh(path, translation), skeleton=skeleton, rest=rest, fps=fps, height=height)
    name = data_name(Path(path).stem)
    return Clip(name, "bvh", "", "test", r["pose"], r["root"], r["offsets"], float(fps)), r["info"]


def data_name(stem: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9._+-]+", "_", stem) or "clip"


def convert(root, out, skeleton="auto", rest=None, height=None, fps: float = 30.0, objects: str = "compose",
            seed: int = 0, noise: str = "default", overwrite: bool = False, progress: bool = True,
            translation: str = "auto") -> dict:
    """Convert every .bvh under ``root`` (or one file) into ``out``. -> the manifest (also written).

    noise: "clean" | "default" | "training" (``imu.NoiseConfig.preset``) for the synthesised IMUs;
    translation: "auto" | "replace" | "add" (`bvh.read_bvh`). ``manifest["clips"][name]`` records
    the skeleton, rest, translation convention, interpolated joints and the worst FK error."""
    from tqdm import tqdm

    from ..compose import ComposeConfig, compose

    if objects not in ("compose", "none"):
        raise ValueError(f"--objects: expected 'compose' or 'none', found {objects!r}")
    nz = None if noise == "clean" else imu.NoiseConfig.preset(noise)
    files = _files(root)
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out}: not empty; pass --overwrite to replace its sequences")
    seqs, infos, names = [], {}, []
    for p in tqdm(files, desc="bvh", unit="clip", disable=not progress):
        clip, info = clip_from_bvh(p, skeleton, rest, height, fps, translation)
        name = clip.name
        k = 2
        while name in names:
            name, k = f"{clip.name}_{k}", k + 1
        names.append(name)
        s = zlib.crc32(name.encode()) ^ int(seed)
        rng = np.random.default_rng(np.random.SeedSequence([s, 0xB5]))
        cfg = ComposeConfig() if objects == "compose" else ComposeConfig(p_idle=1.0)
        m = compose(clip, rng, cfg)
        seq = dataset.make_sequence(s, clip.n_frames / fps, fps, None, nz, name=name,
                                    motion_fn=lambda *_a, _m=m: _m, noise_seed=s + 1, dataset="bvh")
        seqs.append(seq)
        infos[name] = {k2: v for k2, v in info.items() if k2 != "fk_err_joint_m"} | {
            "activity": seq.activity, "object": seq.object, "n_frames": seq.n_frames}
    out.mkdir(parents=True, exist_ok=True)
    for old in [*out.glob("*.npz"), out / data.MANIFEST]:
        if old.exists():
            old.unlink()
    for seq in seqs:
        data.save_sequence(seq, out / f"{seq.name}.npz", validate=False)
    from .. import __version__

    manifest = {
        "schema": data.SCHEMA, "name": "bvh", "source": f"imuhoi convert bvh --root {root}",
        "created_by": f"imuhoi_jax {__version__} (imuhoi_jax.convert.bvh)", "fps": float(fps),
        "seed": int(seed), "splits": {"train": [], "val": [], "test": names, "long": []},
        "objects": objects, "noise": None if nz is None else nz.to_dict(), "clips": infos,
        "n_frames": int(sum(s.n_frames for s in seqs)), "sha256": data.dataset_hash(out, names),
    }
    data.write_manifest(out, manifest)
    return manifest
