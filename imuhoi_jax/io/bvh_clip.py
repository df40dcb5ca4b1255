"""A parsed BVH file (`BVHClip`) and the error every BVH reader and retarget step raises (`BVHError`).

The other BVH modules work on this type: `bvh_file` (parse, write), `bvh_translation` (the
position-channel conventions), `bvh_kinematics` (Euler angles, forward kinematics), `skeletons`
(rig maps, rest frames), `retarget` (onto SMPL-24), `bvh_cuts` (jump cuts); `bvh` re-exports
their public names.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["BVHError", "BVHClip"]


class BVHError(ValueError):
    """A malformed BVH file or joint map; the message starts with ``file:line:``."""


@dataclasses.dataclass
class BVHClip:
    """A parsed BVH file. Joints in file order (parents before children); End Sites are joints
    with no channels named ``<parent>_end`` (``end_site`` True).

    names: J; parents: J (-1 for roots); offsets: (J, 3) in file units; channels: J tuples of
    channel names (``Xposition`` ... ``Zrotation``); frames: (F, C) float64 channel values in
    file order (degrees for rotations); frame_time: s; translation: ``"add"`` (a joint with
    position channels sits at OFFSET + channels) or ``"replace"`` (the channels are its whole local
    translation), decided per file by `bvh_translation.detect_translation` unless forced.
    """

    path: str
    names: list
    parents: list
    offsets: np.ndarray
    channels: list
    end_site: list
    frames: np.ndarray
    frame_time: float
    translation: str = "add"  # how position channels combine with OFFSET: "add" | "replace"
    translation_evidence: str = ""
    lines: list | None = None  # the file line of each joint's name (errors name it)

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def fps(self) -> float:
        """1 / frame_time, snapped to a whole number within 0.01 % (0.016667 s -> 60)."""
        f = 1.0 / self.frame_time
        return float(round(f)) if abs(f - round(f)) < 1e-4 * f else f

    @property
    def channel_start(self) -> list:
        out, k = [], 0
        for ch in self.channels:
            out.append(k)
            k += len(ch)
        return out

    def index(self, name: str) -> int:
        return self.names.index(name)
