"""Jump cuts: where a BVH clip's body moves further between two frames than a body can.

``find_jumps(clip, info)`` / ``jump_parts(clip, info)`` find the frames where the root or a joint
moves further than a body can in one frame (a bind pose in frame 0, a spliced take) and the parts
of the clip between them; ``sub_clip`` takes one part (`imuhoi convert bvh` cuts and splits there;
docs/real-motion.md). ``info`` is `retarget.retarget`'s (units and the joint map).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from imuhoi_jax.io.bvh_clip import BVHClip, BVHError
from imuhoi_jax.io.bvh_kinematics import bvh_forward_kinematics
from imuhoi_jax.io.skeletons import strip_name

__all__ = ["ROOT_SPEED_MAX_M_S", "JOINT_SPEED_MAX_M_S", "MIN_PART_S", "find_jumps", "jump_parts", "sub_clip"]

# What a body cannot do between two frames (`find_jumps`). The root bound is 0.3 m per frame at
# 30 fps: sprinters reach 10-12 m/s only after 30-60 m of run-up, which no capture volume holds;
# the fastest root in the 46 CMU clips is 8.5 m/s (003_02: a 7-frame freeze caught up in one
# frame), 4.9 m/s otherwise, and in a tenth of the Bandai clips 4.5 m/s (runs).
ROOT_SPEED_MAX_M_S = 9.0
# The joint bound, relative to the pelvis: an elite pitcher's hand at ball release (~40 m/s) is
# the fastest a body part moves; the CMU clips' fastest joint otherwise is 29 m/s (a knee flip of
# the CC conversion in 005_06), Bandai's 6.5 m/s.
JOINT_SPEED_MAX_M_S = 40.0
MIN_PART_S = 0.5  # a piece shorter than this between jumps (a bind pose, a glitch) is cut, not kept


def _mapped_indices(clip: BVHClip, info: dict) -> dict:
    by_name = {strip_name(n): i for i, n in enumerate(clip.names)}
    return {smpl: by_name[b] for smpl, b in info["mapped"].items()}


def find_jumps(clip: BVHClip, info: dict, root_speed: float = ROOT_SPEED_MAX_M_S,
               joint_speed: float = JOINT_SPEED_MAX_M_S) -> list:
    """Frame steps where the body jumps: the mapped pelvis moves faster than ``root_speed`` (m/s)
    or a mapped joint faster than ``joint_speed`` relative to the pelvis, between frames t and t + 1
    of the file (its own frame rate; ``info`` from `retarget`: units and the joint map).
    -> [(t, reason)], t ascending."""
    if clip.n_frames < 2:
        return []
    m = _mapped_indices(clip, info)
    names = list(m)
    _, P = bvh_forward_kinematics(clip)
    P = P[:, [m[n] for n in names]] * float(info["scale_to_m"])  # (F, K, 3) m
    dt = float(clip.frame_time)
    root_step = np.linalg.norm(np.diff(P[:, 0], axis=0), axis=-1)
    rel = P[:, 1:] - P[:, :1]
    joint_step = np.linalg.norm(np.diff(rel, axis=0), axis=-1)  # (F - 1, K - 1)
    out = []
    for t in np.flatnonzero((root_step > root_speed * dt) | np.any(joint_step > joint_speed * dt, 1)):
        t = int(t)
        if root_step[t] > root_speed * dt:
            why = (f"the root ({names[0]}) moves {root_step[t]:.2f} m between frames {t} and {t + 1} "
                   f"({root_step[t] / dt:.0f} m/s; a body's root stays below {root_speed:g} m/s)")
        else:
            k = int(np.argmax(joint_step[t]))
            why = (f"{names[k + 1]} moves {joint_step[t, k]:.2f} m relative to the pelvis between frames "
                   f"{t} and {t + 1} ({joint_step[t, k] / dt:.0f} m/s; a body part stays below "
                   f"{joint_speed:g} m/s)")
        out.append((t, why))
    return out


def jump_parts(clip: BVHClip, info: dict, min_part_s: float = MIN_PART_S, **bounds) -> tuple[list, list, list]:
    """The clip cut at its jumps (`find_jumps`): pieces shorter than ``min_part_s`` are dropped (at
    the start or the end: a bind pose; in the middle: a glitch), the others are the parts the clip
    is split into. -> (parts [(first, last)], dropped [(first, last, reason)]), file frames,
    inclusive, and the jumps [(t, reason)] (`find_jumps`). No jump: ([(0, n - 1)], [], []).
    `BVHError` when no part is left."""
    n = clip.n_frames
    jumps = find_jumps(clip, info, **bounds)
    if not jumps:
        return [(0, n - 1)], [], []
    edges = [-1] + [t for t, _ in jumps] + [n - 1]
    whys = dict(jumps)
    parts, dropped = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        first, last = a + 1, b
        if (last - first + 1) * clip.frame_time >= min_part_s:
            parts.append((first, last))
            continue
        k = last - first + 1
        side = "at the start" if first == 0 else "at the end" if last == n - 1 else "between two jumps"
        near = [whys[t] for t in (a, last) if t in whys]
        dropped.append((first, last, f"cut {side}: {k} frame{'s' if k > 1 else ''} "
                                     f"({k * clip.frame_time:.2f} s, shorter than {min_part_s:g} s) "
                                     f"beside {'a jump' if len(near) == 1 else 'jumps'}: {'; '.join(near)}"))
    if not parts:
        raise BVHError(f"{clip.path}:1: no part of the clip lasts {min_part_s:g} s between jumps "
                       f"({len(jumps)} jumps; the first: {jumps[0][1]})")
    return parts, dropped, jumps


def sub_clip(clip: BVHClip, first: int, last: int) -> BVHClip:
    """Frames first..last (inclusive) of ``clip``, everything else shared."""
    return dataclasses.replace(clip, frames=clip.frames[first:last + 1])
