"""`imuhoi convert bvh`: BVH motion (any rig: Character Creator, CMU MotionBuilder-friendly, Rokoko,
Xsens MVN, the project's own export, or a user joint map) -> one schema-1 sequence per clip.

Each clip is retargeted to SMPL-24 (``imuhoi_jax.motion.retarget.retarget``), then either composed into an HOI
sequence (``objects="compose"``: ``imuhoi_jax.motion.compose``, a catalogue object picked up where a hand
goes) or written as body motion with a static object away from the body and no contact
(``objects="none"``); the IMUs are synthesised (DESIGN section 3) with the chosen noise. All clips
are read and converted before anything is written: a bad file leaves the output folder untouched.

**Jump cuts** (`bvh_cuts.jump_parts`): where the root or a joint moves further between two frames than
a body can (a bind pose in frame 0, a spliced take), the clip is cut: pieces shorter than
`bvh_cuts.MIN_PART_S` go, the longer ones become sequences of their own (``NAME_part1``, ...), each
retargeted on its own frames. ``manifest["clips"][name]["dropped_frames"]`` lists the file's frames
a sequence does not hold, ``[[first, last, reason], ...]`` (file frames, inclusive; DESIGN section
13), ``"source_frames"`` the ones it holds.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

from imuhoi_jax.io import data
from imuhoi_jax.motion import dataset, imu
from imuhoi_jax.motion.bvh_cuts import jump_parts, sub_clip
from imuhoi_jax.io.bvh_file import read_bvh
from imuhoi_jax.motion.retarget import retarget
from imuhoi_jax.io.skeletons import rest_frame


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
    """A BVH file -> (``realmotion.Clip``, retarget info), the whole file (no jump cut)."""
    from imuhoi_jax.motion.realmotion import Clip

    r = retarget(read_bvh(path, translation), skeleton=skeleton, rest=rest, fps=fps, height=height)
    name = data_name(Path(path).stem)
    return Clip(name, "bvh", "", "test", r["pose"], r["root"], r["offsets"], float(fps)), r["info"]


def _part_rest(bc, rest):
    """The rest of a part of ``bc``: a frame index of the file becomes that frame's rotations."""
    if isinstance(rest, (int, np.integer)) or (isinstance(rest, str) and rest.lstrip("-").isdigit()):
        fr, desc = rest_frame(bc, rest)
        table = {n: {c: float(fr[0, k0 + m]) for m, c in enumerate(chs) if c.endswith("rotation")}
                 for n, k0, chs in zip(bc.names, bc.channel_start, bc.channels)}
        return table, f"{desc} of the file"
    return rest, None


def _jump_between(jumps, t0: int) -> str:
    """The first jump at or after the step t0 -> t0 + 1 (parts are separated by at least one)."""
    return next(why for t, why in jumps if t >= t0)


def clips_from_bvh(path, skeleton="auto", rest=None, height=None, fps: float = 30.0, translation="auto",
                   cut: bool = True) -> list:
    """A BVH file -> [(``realmotion.Clip``, retarget info)]: one per part between jumps
    (`bvh_cuts.jump_parts`; one for a file without jumps, retargeted exactly as `clip_from_bvh`). Each
    info has ``source_frames`` [first, last] and ``dropped_frames`` [[first, last, reason]]."""
    from imuhoi_jax.motion.realmotion import Clip

    bc = read_bvh(path, translation)
    r = retarget(bc, skeleton=skeleton, rest=rest, fps=fps, height=height)
    name = data_name(Path(path).stem)
    n = bc.n_frames
    parts, dropped, jumps = jump_parts(bc, r["info"]) if cut else ([(0, n - 1)], [], [])
    if not dropped and len(parts) == 1:
        info = r["info"] | {"source_frames": [0, n - 1], "dropped_frames": []}
        return [(Clip(name, "bvh", "", "test", r["pose"], r["root"], r["offsets"], float(fps)), info)]
    names = [name] if len(parts) == 1 else [f"{name}_part{k + 1}" for k in range(len(parts))]
    part_rest, rest_desc = _part_rest(bc, rest)
    out = []
    for k, (a, b) in enumerate(parts):
        rk = retarget(sub_clip(bc, a, b), skeleton=skeleton, rest=part_rest, fps=fps, height=height)
        info = rk["info"]
        if rest_desc:
            info["rest"] = rest_desc
        others = [(a2, b2, f"split off, in {names[j]}: "
                           f"{_jump_between(jumps, b if j > k else b2)}")
                  for j, (a2, b2) in enumerate(parts) if j != k]
        info["source_frames"] = [int(a), int(b)]
        info["dropped_frames"] = [[int(f), int(last), why] for f, last, why in sorted(dropped + others)]
        out.append((Clip(names[k], "bvh", "", "test", rk["pose"], rk["root"], rk["offsets"], float(fps)), info))
    return out


def data_name(stem: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9._+-]+", "_", stem) or "clip"


def convert(root, out, skeleton="auto", rest=None, height=None, fps: float = 30.0, objects: str = "compose",
            seed: int = 0, noise: str = "default", overwrite: bool = False, progress: bool = True,
            translation: str = "auto") -> dict:
    """Convert every .bvh under ``root`` (or one file) into ``out``. -> the manifest (also written).

    noise: "clean" | "default" | "training" (``imu.NoiseConfig.preset``) for the synthesised IMUs;
    translation: "auto" | "replace" | "add" (`bvh_file.read_bvh`). ``manifest["clips"][name]`` records
    the skeleton, rest (and a ``rest_fallback``), translation convention, interpolated joints, the
    worst FK error, ``source_frames`` and ``dropped_frames`` (the jump cuts, module docstring)."""
    from tqdm import tqdm

    from imuhoi_jax.motion.compose import ComposeConfig, compose

    if objects not in ("compose", "none"):
        raise ValueError(f"--objects: expected 'compose' or 'none', found {objects!r}")
    nz = None if noise == "clean" else imu.NoiseConfig.preset(noise)
    files = _files(root)
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out}: not empty; pass --overwrite to replace its sequences")
    seqs, infos, names = [], {}, []
    for p in tqdm(files, desc="bvh", unit="clip", disable=not progress):
        for clip, info in clips_from_bvh(p, skeleton, rest, height, fps, translation):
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
    from imuhoi_jax import __version__

    manifest = {
        "schema": data.SCHEMA, "name": "bvh", "source": f"imuhoi convert bvh --root {root}",
        "created_by": f"imuhoi_jax {__version__} (imuhoi_jax.io.convert.bvh)", "fps": float(fps),
        "seed": int(seed), "splits": {"train": [], "val": [], "test": names, "long": []},
        "objects": objects, "noise": None if nz is None else nz.to_dict(), "clips": infos,
        "n_frames": int(sum(s.n_frames for s in seqs)), "sha256": data.dataset_hash(out, names),
    }
    data.write_manifest(out, manifest)
    return manifest
