"""BVH files: read any hierarchy into a `BVHClip`, write one back, and an SMPL-24 motion as a clip.

``read_bvh(path) -> BVHClip`` reads ROOT / JOINT / End Site hierarchies with per-joint channel
lists in any order and count (0, 3 or 6: positions and rotations, degrees), Euler orders taken
from the channel order (``Zrotation Yrotation Xrotation`` -> R = Rz Ry Rx, intrinsic; see
`bvh_kinematics`), and ``Frame Time``; the position-channel convention is detected per file
(`bvh_translation`). Errors are `BVHError` with ``file:line:`` in front of the message.

``write_bvh(path, clip)`` writes a `BVHClip` back (round trip); ``smpl_clip`` builds the clip of
an SMPL-24 motion (the project's BVH export; `retarget.retarget` with skeleton "smpl" inverts it).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from imuhoi_jax.model import body
from imuhoi_jax.io.bvh_clip import BVHClip, BVHError
from imuhoi_jax.io.bvh_kinematics import matrix_to_euler
from imuhoi_jax.io.bvh_translation import TRANSLATION_MODES, detect_translation

__all__ = ["read_bvh", "parse_bvh", "write_bvh", "smpl_clip"]


_CHANNELS = {"Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"}


def _tokens(text: str):
    for ln, line in enumerate(text.splitlines(), 1):
        for tok in line.split():
            yield ln, tok


def read_bvh(path, translation: str = "auto") -> BVHClip:
    """Parse a BVH file. -> `BVHClip`. `BVHError` (``file:line: message``) on any defect:
    truncated hierarchy or MOTION block, channel counts that do not match the hierarchy,
    non-numeric values, a zero or negative frame time, unknown channel names, position channels
    that add to OFFSET in some joints and replace it in others (``translation="auto"``).
    translation: "auto" (`detect_translation`) | "add" | "replace"."""
    path = Path(path)
    try:
        text = path.read_text(errors="strict")
    except UnicodeDecodeError as e:
        raise BVHError(f"{path}: not a text file ({e.reason} at byte {e.start})") from None
    except OSError as e:
        raise BVHError(f"{path}: cannot read ({e.strerror})") from None
    return parse_bvh(text, str(path), translation)


def parse_bvh(text: str, source: str = "<bvh>", translation: str = "auto") -> BVHClip:
    """`read_bvh` on a string; ``source`` names it in errors."""
    if translation not in ("auto",) + TRANSLATION_MODES:
        raise BVHError(f"{source}:1: translation must be auto, add or replace, found {translation!r}")
    lines = text.splitlines()
    toks = list(_tokens(text))
    pos = 0

    def err(ln, msg):
        return BVHError(f"{source}:{ln}: {msg}")

    def nxt(what):
        nonlocal pos
        if pos >= len(toks):
            raise err(len(lines), f"file ends early: expected {what}")
        ln, t = toks[pos]
        pos += 1
        return ln, t

    def expect(word):
        ln, t = nxt(repr(word))
        if t != word:
            raise err(ln, f"expected {word!r}, found {t!r}")
        return ln

    def number(what):
        ln, t = nxt(what)
        try:
            v = float(t)
        except ValueError:
            raise err(ln, f"{what}: {t!r} is not a number") from None
        if not math.isfinite(v):
            raise err(ln, f"{what}: {t!r} is not finite")
        return v

    names, parents, offsets, channels, ends, jlines = [], [], [], [], [], []
    expect("HIERARCHY")

    def joint(parent, kind_ln):
        ln, name = nxt("a joint name")
        if name in names:
            raise err(ln, f"joint name {name!r} appears twice")
        idx = len(names)
        names.append(name)
        jlines.append(ln)
        parents.append(parent)
        ends.append(False)
        offsets.append(None)
        channels.append(())
        expect("{")
        ln, t = nxt("OFFSET")
        if t != "OFFSET":
            raise err(ln, f"joint {name!r}: expected OFFSET, found {t!r}")
        offsets[idx] = [number(f"joint {name!r} OFFSET") for _ in range(3)]
        ln, t = nxt("CHANNELS, JOINT, End Site or }")
        if t == "CHANNELS":
            cln, cnt = nxt("the channel count")
            if not cnt.isdigit() or int(cnt) > 6:
                raise err(cln, f"joint {name!r}: channel count {cnt!r} is not an integer 0-6")
            chs = []
            for _ in range(int(cnt)):
                cl, c = nxt(f"channel name of {name!r}")
                if c not in _CHANNELS:
                    raise err(cl, f"joint {name!r}: unknown channel {c!r} (expected one of "
                                  f"{sorted(_CHANNELS)}; the CHANNELS count {cnt} may not match)")
                chs.append(c)
            if len(set(chs)) != len(chs):
                raise err(cln, f"joint {name!r}: repeated channel in {chs}")
            channels[idx] = tuple(chs)
            ln, t = nxt("JOINT, End Site or }")
        while t != "}":
            if t == "JOINT":
                joint(idx, ln)
            elif t == "End":
                expect("Site")
                ename = f"{name}_end"
                names.append(ename)
                jlines.append(ln)
                parents.append(idx)
                ends.append(True)
                channels.append(())
                expect("{")
                el, o = nxt("OFFSET")
                if o != "OFFSET":
                    raise err(el, f"End Site of {name!r}: expected OFFSET, found {o!r}")
                offsets.append([number(f"End Site of {name!r} OFFSET") for _ in range(3)])
                expect("}")
            else:
                raise err(ln, f"joint {name!r}: expected JOINT, End Site or '}}', found {t!r}")
            ln, t = nxt("JOINT, End Site or } (the hierarchy is truncated)")

    ln, t = nxt("ROOT")
    if t != "ROOT":
        raise err(ln, f"expected ROOT, found {t!r}")
    while True:
        joint(-1, ln)
        ln, t = nxt("MOTION")
        if t == "ROOT":
            continue
        if t != "MOTION":
            raise err(ln, f"expected MOTION or another ROOT after the hierarchy, found {t!r}")
        break
    ln = expect("Frames:")
    fl, ft = nxt("the frame count")
    if not ft.isdigit():
        raise err(fl, f"Frames: {ft!r} is not a non-negative integer")
    n_frames = int(ft)
    ln, t = nxt("Frame Time:")
    ln2, t2 = nxt("Frame Time:")
    if (t, t2) != ("Frame", "Time:"):
        raise err(ln, f"expected 'Frame Time:', found {t!r} {t2!r}")
    frame_time = number("Frame Time")
    if not frame_time > 0:
        raise err(ln2, f"Frame Time must be > 0, found {frame_time}")
    n_ch = sum(len(c) for c in channels)
    # the frame lines: one per frame, n_ch numbers each
    if pos < len(toks):
        first_ln = toks[pos][0]
    else:
        first_ln = ln2 + 1
    body_lines = [ln_ for ln_ in range(first_ln, len(lines) + 1) if lines[ln_ - 1].strip()]
    if len(body_lines) < n_frames:
        raise err(len(lines), f"MOTION block truncated: 'Frames: {n_frames}' (line {fl}) but only "
                              f"{len(body_lines)} frame lines follow")
    if len(body_lines) > n_frames:
        raise err(body_lines[n_frames], f"{len(body_lines) - n_frames} more frame lines than "
                                        f"'Frames: {n_frames}' (line {fl})")
    frames = np.empty((n_frames, n_ch), np.float64)
    for i, ln_ in enumerate(body_lines):
        vals = lines[ln_ - 1].split()
        if len(vals) != n_ch:
            raise err(ln_, f"frame {i}: {len(vals)} values, the hierarchy has {n_ch} channels")
        try:
            frames[i] = [float(v) for v in vals]
        except ValueError:
            bad = next(v for v in vals if not _is_float(v))
            raise err(ln_, f"frame {i}: {bad!r} is not a number") from None
    if not np.all(np.isfinite(frames)):
        i = int(np.flatnonzero(~np.all(np.isfinite(frames), 1))[0])
        raise err(body_lines[i], f"frame {i}: non-finite value")
    clip = BVHClip(source, names, parents, np.asarray(offsets, np.float64), channels, ends, frames,
                   float(frame_time), lines=jlines)
    if translation == "auto":
        clip.translation, clip.translation_evidence = detect_translation(clip)
    else:
        clip.translation, clip.translation_evidence = translation, "forced (--translation)"
    return clip


def _is_float(v) -> bool:
    try:
        float(v)
        return True
    except ValueError:
        return False


def write_bvh(path, clip: BVHClip, precision: int = 6) -> Path:
    """Write ``clip`` as a BVH file (the inverse of `read_bvh`). -> path."""
    path = Path(path)
    children = {i: [] for i in range(len(clip.names))}
    for i, p in enumerate(clip.parents):
        if p >= 0:
            children[p].append(i)
    out = ["HIERARCHY"]
    f = f"{{:.{precision}f}}"

    def emit(i, depth):
        ind = "  " * depth
        o = " ".join(f.format(v) for v in clip.offsets[i])
        if clip.end_site[i]:
            out.extend([f"{ind}End Site", f"{ind}{{", f"{ind}  OFFSET {o}", f"{ind}}}"])
            return
        out.append(f"{ind}{'ROOT' if clip.parents[i] < 0 else 'JOINT'} {clip.names[i]}")
        out.extend([f"{ind}{{", f"{ind}  OFFSET {o}"])
        if clip.channels[i]:
            out.append(f"{ind}  CHANNELS {len(clip.channels[i])} {' '.join(clip.channels[i])}")
        for c in children[i]:
            emit(c, depth + 1)
        out.append(f"{ind}}}")

    for i, p in enumerate(clip.parents):
        if p < 0:
            emit(i, 0)
    out.extend(["MOTION", f"Frames: {clip.n_frames}", f"Frame Time: {clip.frame_time:.8f}"])
    out.extend(" ".join(f.format(v) for v in row) for row in clip.frames)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(out) + "\n")
    return path


def smpl_clip(offsets, pose, root, fps: float, order: str = "ZXY", names=body.JOINT_NAMES) -> BVHClip:
    """An SMPL-24 motion as a `BVHClip` (metres, Y-up; the pelvis carries 6 channels, every other
    joint ``order`` rotations; a 10 cm End Site after each leaf). offsets (24, 3), pose (T, 24, 3, 3)
    local, root (T, 3). `retarget` with skeleton "smpl" inverts it."""
    pose = np.asarray(pose, np.float64)
    root = np.asarray(root, np.float64)
    leaves = [j for j in range(24) if j not in body.SMPL_PARENTS]
    out_names, parents, offs, chans, ends, cols = [], [], [], [], [], []
    pos_of = {}
    for j in range(24):
        pos_of[j] = len(out_names)
        out_names.append(names[j])
        parents.append(-1 if j == 0 else pos_of[body.SMPL_PARENTS[j]])
        offs.append(np.zeros(3) if j == 0 else np.asarray(offsets[j], np.float64))
        rch = tuple(f"{a}rotation" for a in order)
        chans.append((("Xposition", "Yposition", "Zposition") + rch) if j == 0 else rch)
        ends.append(False)
        e = matrix_to_euler(order, pose[:, j])
        cols.append(np.concatenate([root, e], 1) if j == 0 else e)
        if j in leaves:
            d = np.asarray(offsets[j], np.float64)
            n = np.linalg.norm(d)
            out_names.append(f"{names[j]}_end")
            parents.append(pos_of[j])
            offs.append(d / n * 0.1 if n > 0 else np.array([0.0, 0.1, 0.0]))
            chans.append(())
            ends.append(True)
    # keep the file's child order = parse order: children are emitted under their parent in
    # index order, and parse order is depth first, so reorder to match what read_bvh returns
    clip = BVHClip("<smpl>", out_names, parents, np.asarray(offs), chans, ends,
                   np.concatenate(cols, 1), 1.0 / float(fps))
    return _depth_first(clip)


def _depth_first(clip: BVHClip) -> BVHClip:
    """Reorder joints into the depth-first order `read_bvh` produces (frames columns follow)."""
    children = {i: [] for i in range(len(clip.names))}
    for i, p in enumerate(clip.parents):
        if p >= 0:
            children[p].append(i)
    order = []

    def visit(i):
        order.append(i)
        for c in children[i]:
            visit(c)

    for i, p in enumerate(clip.parents):
        if p < 0:
            visit(i)
    new = {o: n for n, o in enumerate(order)}
    starts = clip.channel_start
    cols = np.concatenate([clip.frames[:, starts[o]:starts[o] + len(clip.channels[o])] for o in order], 1)
    return BVHClip(clip.path, [clip.names[o] for o in order],
                   [-1 if clip.parents[o] < 0 else new[clip.parents[o]] for o in order],
                   clip.offsets[order], [clip.channels[o] for o in order], [clip.end_site[o] for o in order],
                   cols, clip.frame_time, clip.translation, clip.translation_evidence)
