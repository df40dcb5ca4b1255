"""BVH position channels: the two conventions files use, how a file's is told, and how each reads.

A joint with ``Xposition``/``Yposition``/``Zposition`` channels sits, in its parent's frame, at

- ``"add"``: OFFSET + the channels (the Character Creator exports, the CMU conversions), or
- ``"replace"``: the channels alone on their axes, OFFSET ignored there (Maya-style rigs such as the
  Bandai Namco files, where every joint has 6 channels and frame values equal to its OFFSET).

`detect_translation` tells them apart per file (`bvh_file.parse_bvh` stores the verdict in
``BVHClip.translation``); `local_translations` reads a clip's channels under its convention and
`place_at_offsets` writes channel values that put every joint at its OFFSET (a rest pose).
"""

from __future__ import annotations

import numpy as np

from imuhoi_jax.io.bvh_clip import BVHClip, BVHError

__all__ = ["TRANSLATION_MODES", "detect_translation", "local_translations", "place_at_offsets"]

TRANSLATION_MODES = ("add", "replace")


def detect_translation(clip: BVHClip, rel_tol: float = 0.02) -> tuple[str, str]:
    """Whether position channels are an addition to OFFSET ("add", the CC exports) or the joint's
    whole local translation ("replace", Maya-style rigs such as the Bandai Namco files).

    Evidence comes from joints below a root with position channels and a non-zero OFFSET on
    those axes: channels equal to OFFSET in (the median) frame say "replace", channels at zero say
    "add" (within ``rel_tol`` of the OFFSET's length); joints whose channels move on their own (a
    root's child carrying the root motion, stretch) say nothing. With no evidence both readings
    agree or nothing tells them apart: "add". -> (mode, evidence). `BVHError` when joints
    disagree."""
    votes = {"add": [], "replace": []}
    for j, (k0, chs) in enumerate(zip(clip.channel_start, clip.channels)):
        cols = [(n, "XYZ".index(c[0])) for n, c in enumerate(chs) if c.endswith("position")]
        if clip.parents[j] < 0 or not cols:
            continue
        off = clip.offsets[j, [a for _, a in cols]]
        size = float(np.linalg.norm(off))
        if size < 1e-9:
            continue
        ch = clip.frames[:, [k0 + n for n, _ in cols]]
        if np.median(np.linalg.norm(ch - off, axis=-1)) <= rel_tol * size:
            votes["replace"].append(j)
        elif np.median(np.linalg.norm(ch, axis=-1)) <= rel_tol * size:
            votes["add"].append(j)
    line = (lambda j: clip.lines[j]) if clip.lines else (lambda j: 1)
    if votes["add"] and votes["replace"]:
        ja, jr = votes["add"][0], votes["replace"][0]
        raise BVHError(f"{clip.path}:{line(ja)}: mixed position-channel conventions: those of "
                       f"{clip.names[ja]!r} are zero (an addition to its OFFSET) but those of "
                       f"{clip.names[jr]!r} (line {line(jr)}) equal its OFFSET (the whole local "
                       "translation); pass --translation add|replace to read the file one way")
    if votes["replace"]:
        return "replace", f"{len(votes['replace'])} joints' position channels equal their OFFSET"
    if votes["add"]:
        return "add", f"{len(votes['add'])} joints' position channels are zero"
    return "add", "no joint below a root tells the readings apart"


def local_translations(clip: BVHClip, frames) -> np.ndarray:
    """Each joint's translation in its parent's frame. frames: (F, C) channel values -> (F, J, 3)
    file units: OFFSET + the joint's position channels (``clip.translation == "add"``) or the
    channels in place of OFFSET on their axes (``"replace"``)."""
    trans = np.broadcast_to(clip.offsets, (frames.shape[0], len(clip.names), 3)).copy()
    for j, (k0, chs) in enumerate(zip(clip.channel_start, clip.channels)):
        for n, c in enumerate(chs):
            if c.endswith("position"):
                a = "XYZ".index(c[0])
                if clip.translation == "replace":
                    trans[:, j, a] = frames[:, k0 + n]
                else:
                    trans[:, j, a] += frames[:, k0 + n]
    return trans


def place_at_offsets(clip: BVHClip, frames) -> np.ndarray:
    """``frames`` (F, C) with every position channel set so that its joint sits at its OFFSET (0
    under "add", the OFFSET's coordinate under "replace"): a pose, not a place. -> (F, C) copy."""
    frames = np.array(frames, np.float64)
    for j, (k0, chs) in enumerate(zip(clip.channel_start, clip.channels)):
        for m, c in enumerate(chs):
            if c.endswith("position"):
                frames[:, k0 + m] = clip.offsets[j, "XYZ".index(c[0])] if clip.translation == "replace" else 0.0
    return frames
