"""Splits by sequence (seeded, group-preserving) and the dataset writer: split first, then crop the
windows, then write the schema-1 files plus ``manifest.json`` (``write_dataset``)."""

from __future__ import annotations

import re
import zlib
from pathlib import Path
from typing import Iterable

import numpy as np

from imuhoi_jax.io import data
from imuhoi_jax.io.convert.body_imus import ModelCache
from imuhoi_jax.io.convert.crops import crop_windows
from imuhoi_jax.io.convert.pipeline import convert_motion
from imuhoi_jax.io.convert.records import ConvertOptions


def stable_rng(seed: int, *keys: str) -> np.random.Generator:
    """A Generator that depends only on ``seed`` and the strings ``keys`` (crc32, not hash())."""
    return np.random.default_rng(np.random.SeedSequence([int(seed)] + [zlib.crc32(k.encode()) for k in keys]))


def pick_share(names: Iterable[str], frac: float, seed: int, key: str) -> tuple:
    """Deterministically move a share ``frac`` of ``names`` out. -> (kept, picked), sorted.

    round(frac * n) names (at least 1 when frac > 0 and n >= 2, never all), chosen by a seeded
    permutation of the sorted names.
    """
    names = sorted(set(names))
    n = len(names)
    k = int(round(frac * n))
    if frac > 0 and n >= 2:
        k = min(max(k, 1), n - 1)
    else:
        k = min(k, max(n - 1, 0))
    perm = stable_rng(seed, key).permutation(n)
    picked = sorted(names[i] for i in perm[:k])
    return sorted(set(names) - set(picked)), picked


def assign_splits(items: list, opts: ConvertOptions, key: str) -> dict:
    """item name -> 'train' | 'val' | 'test'. Items with a fixed split keep it (test stays, val is
    carved from train); without one, a share ``test_frac`` of the groups goes to test first.
    Groups (e.g. the parts of one recording) never straddle splits."""
    groups = {}
    for it in items:
        groups.setdefault(it.group, set()).add(it.split)
    for g, s in groups.items():
        if len(s) > 1:
            raise ValueError(f"{key}: recordings of group {g!r} are in different splits {sorted(map(str, s))}")
    fixed = {g: next(iter(s)) for g, s in groups.items()}
    free = [g for g, s in fixed.items() if s is None]
    if free:
        keep, test = pick_share(free, opts.test_frac, opts.seed, key + ":test")
        fixed.update({g: "train" for g in keep})
        fixed.update({g: "test" for g in test})
    train = [g for g, s in fixed.items() if s == "train"]
    keep, val = pick_share(train, opts.val_frac, opts.seed, key + ":val")
    fixed.update({g: "val" for g in val})
    return {it.name: fixed[it.group] for it in items}


_NAME_OK = re.compile(r"[^A-Za-z0-9._+-]+")


def safe_name(name: str) -> str:
    """A file-name-safe sequence name (runs of other characters become '-')."""
    return _NAME_OK.sub("-", name).strip("-") or "seq"


def write_dataset(dataset: str, items: list, out, opts: ConvertOptions, source: str,
                  models: ModelCache | None = None, default_floor: str = "auto",
                  extra: dict | None = None) -> dict:
    """Convert ``items`` into ``out`` (one .npz per sequence or window) + manifest.json -> manifest.

    Splits are assigned per item before any cropping; the splits in ``opts.crop`` are cut into
    `crop_windows` (named ``<sequence>_w<k>``); with ``opts.long`` and a cropped test split the
    test sequences that were cut are also written whole (``<sequence>_whole``), as split 'long'.
    """
    from tqdm import tqdm

    from imuhoi_jax import __version__

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    old = [p for p in out.iterdir() if p.suffix == ".npz" or p.name == data.MANIFEST]
    if old:
        if not opts.overwrite:
            raise FileExistsError(f"{out}: already holds {len(old)} dataset files (e.g. {old[0].name}); "
                                  "pass --overwrite or choose another --out")
        for p in old:
            p.unlink()
    items = sorted(items, key=lambda it: it.name)
    if opts.limit is not None:
        items = items[: opts.limit]
    if not items:
        raise ValueError(f"{dataset}: no recordings found under {source}")
    split_of = assign_splits(items, opts, dataset)
    splits = {"train": [], "val": [], "test": []}
    want_long = opts.long and "test" in opts.crop
    if want_long:
        splits["long"] = []
    seqs, n_frames, used = {}, 0, set()

    def put(seq, split, meta):
        nonlocal n_frames
        name = seq.name
        if name in used:
            raise ValueError(f"{dataset}: two sequences are both named {name!r}")
        used.add(name)
        data.save_sequence(seq, out / f"{name}.npz")
        splits[split].append(name)
        seqs[name] = {"split": split, **meta}
        n_frames += seq.n_frames

    for it in tqdm(items, desc=f"convert {dataset}", unit="rec", disable=not opts.progress):
        split = split_of[it.name]
        for mo in it.load():
            seq, info = convert_motion(mo, opts, models, default_floor)
            name = safe_name(seq.name)
            seq = seq.replace(name=name)
            meta = {"source_sequence": it.name, "group": it.group, **it.info, **info}
            if split in opts.crop:
                rng = stable_rng(opts.seed, "crop", name)
                wins = crop_windows(seq.n_frames, opts.fps, rng, *opts.crop_s)
                for k, (a, b) in enumerate(wins):
                    w = seq.slice(a, b).replace(name=f"{name}_w{k:02d}" if len(wins) > 1 else name)
                    put(w, split, {**meta, "start": int(a), "stop": int(b), "n_frames": int(b - a)})
                if want_long and split == "test" and len(wins) > 1:
                    put(seq.replace(name=f"{name}_whole"), "long", {**meta, "start": 0, "stop": seq.n_frames})
            else:
                put(seq, split, {**meta, "start": 0, "stop": seq.n_frames})
    manifest = {
        "schema": data.SCHEMA,
        "name": dataset,
        "source": str(source),
        "created_by": f"imuhoi_jax {__version__} (imuhoi convert {dataset})",
        "fps": float(opts.fps),
        "seed": int(opts.seed),
        "splits": {k: sorted(v) for k, v in splits.items()},
        "converter": opts.to_dict(),
        "n_frames": int(n_frames),
        "sequences": dict(sorted(seqs.items())),
        **(extra or {}),
    }
    manifest["sha256"] = data.dataset_hash(out, list(seqs))
    data.write_manifest(out, _jsonable(manifest))
    return manifest


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    return x
