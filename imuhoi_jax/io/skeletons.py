"""Rig maps: which BVH joint each SMPL-24 joint takes, the rest frame a rig is measured from, its unit.

- `SKELETONS`: candidate joint names per SMPL joint for the rigs the package knows (Character
  Creator ``cc``, the CMU MotionBuilder-friendly conversion ``cmu``, Bandai Namco ``bandai``, the
  project's own ``smpl`` export), told apart by `detect_skeleton`; a user map is a JSON file
  (`load_joint_map`). `resolve_map` picks the BVH joint of each SMPL joint (None: one the rig
  lacks, `OPTIONAL_JOINTS` only), `present_parents` the mapped tree.
- `rest_frame`: the rest reference as a frame of channels (the zero pose, a frame of the clip, the
  shipped CC T-pose ``assets/cc_base_tpose.json``, another BVH's frame 0); `REST_DEFAULT` per rig.
- `unit_scale`: m / cm / inches (or CMU's ASF unit) from the rest height.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np

from imuhoi_jax.model import body
from imuhoi_jax.io.bvh_clip import BVHClip, BVHError
from imuhoi_jax.io.bvh_file import read_bvh
from imuhoi_jax.io.bvh_translation import place_at_offsets

__all__ = ["OPTIONAL_JOINTS", "SKELETONS", "REST_DEFAULT", "CMU_UNIT_M", "strip_name", "detect_skeleton",
           "load_joint_map", "present_parents", "resolve_map", "rest_frame", "unit_scale"]


def _lr(template):
    """{'left_hip': [...], 'right_hip': [...]} from templates with {s} (CC: L/R) or {S} (Left/Right)."""
    out = {}
    for smpl, cands in template.items():
        if "{" not in smpl:
            out[smpl] = cands
            continue
        for side, s, S in (("left", "L", "Left"), ("right", "R", "Right")):
            out[smpl.format(side=side)] = [c if c is None else c.format(s=s, S=S) for c in cands]
    return out


# SMPL joints a rig may lack (a ``null`` map entry, or ``None`` closing a candidate list): they are
# interpolated (`retarget._insert_missing`). The IMU joints, the wrists and the limbs that carry them stay required.
OPTIONAL_JOINTS = ("spine2", "spine3", "neck", "left_collar", "right_collar", "left_foot", "right_foot",
                   "left_hand", "right_hand")


# Each SMPL joint: BVH joint candidates, first present wins (each BVH joint used once); a final
# None: the joint may be missing (OPTIONAL_JOINTS only).
SKELETONS = {
    # Character Creator CC_Base rig (iClone exports, e.g. the public IClone-CMU-Mocap conversion)
    "cc": _lr({
        "pelvis": ["CC_Base_Hip"], "{side}_hip": ["CC_Base_{s}_Thigh"], "{side}_knee": ["CC_Base_{s}_Calf"],
        "{side}_ankle": ["CC_Base_{s}_Foot"], "{side}_foot": ["CC_Base_{s}_ToeBase"],
        "spine1": ["CC_Base_Waist"], "spine2": ["CC_Base_Spine01"], "spine3": ["CC_Base_Spine02"],
        "neck": ["CC_Base_NeckTwist01"], "head": ["CC_Base_Head"],
        "{side}_collar": ["CC_Base_{s}_Clavicle"], "{side}_shoulder": ["CC_Base_{s}_Upperarm"],
        "{side}_elbow": ["CC_Base_{s}_Forearm"], "{side}_wrist": ["CC_Base_{s}_Hand"],
        "{side}_hand": ["CC_Base_{s}_Mid1", "CC_Base_{s}_Index1", "CC_Base_{s}_Hand_end"],
    }),
    # MotionBuilder-friendly CMU conversion (also Mixamo-style names without the prefix)
    "cmu": _lr({
        "pelvis": ["Hips"], "{side}_hip": ["{S}UpLeg"], "{side}_knee": ["{S}Leg"],
        "{side}_ankle": ["{S}Foot"], "{side}_foot": ["{S}ToeBase", "{S}Toe", "{S}Foot_end"],
        "spine1": ["LowerBack", "Spine"], "spine2": ["Spine", "Spine1", None],
        "spine3": ["Spine1", "Spine2", None], "neck": ["Neck", None], "head": ["Head"],
        "{side}_collar": ["{S}Shoulder", None], "{side}_shoulder": ["{S}Arm"], "{side}_elbow": ["{S}ForeArm"],
        "{side}_wrist": ["{S}Hand"],
        "{side}_hand": ["{S}FingerBase", "{S}HandMiddle1", "{S}HandIndex1", "{S}Hand_end", None],
    }),
    # Bandai Namco Research Motion Dataset (Maya-style: 6 channels on every joint, two spine joints,
    # one neck joint, no fingers): SMPL spine2 and the hands are interpolated
    "bandai": _lr({
        "pelvis": ["Hips"], "{side}_hip": ["UpperLeg_{s}"], "{side}_knee": ["LowerLeg_{s}"],
        "{side}_ankle": ["Foot_{s}"], "{side}_foot": ["Toes_{s}", None],
        "spine1": ["Spine"], "spine2": [None], "spine3": ["Chest"], "neck": ["Neck", None], "head": ["Head"],
        "{side}_collar": ["Shoulder_{s}", None], "{side}_shoulder": ["UpperArm_{s}"],
        "{side}_elbow": ["LowerArm_{s}"], "{side}_wrist": ["Hand_{s}"], "{side}_hand": [None],
    }),
    # the project's own SMPL-24 export (joint names = body.JOINT_NAMES)
    "smpl": {n: [n] for n in body.JOINT_NAMES},
}
# the rest reference each skeleton defaults to ("auto": the zero pose when it passes the T-pose
# test, else a T-pose solved from the rig, `rest_pose.solve_tpose`)
REST_DEFAULT = {"cc": "cc_tpose", "cmu": "auto", "bandai": "auto", "smpl": "auto"}


def strip_name(name: str) -> str:
    """A joint name without its namespace or DAG path (``rig:Hips``, ``grp|Hips`` -> ``Hips``)."""
    return name.split(":")[-1].split("|")[-1]


def detect_skeleton(clip: BVHClip) -> str:
    """'cc', 'cmu', 'bandai' or 'smpl' from the joint names; BVHError naming what was seen otherwise."""
    names = {strip_name(n) for n in clip.names}
    if "CC_Base_Hip" in names:
        return "cc"
    if set(body.JOINT_NAMES) <= names:
        return "smpl"
    if {"Hips", "Spine", "Chest", "UpperLeg_L", "LowerArm_R", "Hand_L", "Hand_R"} <= names:
        return "bandai"
    if {"Hips", "LeftUpLeg", "LeftForeArm", "RightHand", "Head"} <= names:
        return "cmu"
    shown = ", ".join(sorted(n for n in names if not n.endswith("_end"))[:12])
    raise BVHError(f"{clip.path}:1: cannot tell the skeleton from the joint names ({shown}, ...): "
                   "pass --skeleton cc|cmu|bandai|smpl or a joint map MAP.json")


def load_joint_map(path) -> dict:
    """A user joint map: JSON object {SMPL joint name: BVH joint name or [candidates]}, all 24
    SMPL joints (body.JOINT_NAMES) required; an optional ``"_rest"`` key: "zero" or a frame index.
    -> {"map": {smpl: [candidates]}, "rest": ...}. BVHError naming file and line."""
    path = Path(path)
    try:
        text = path.read_text()
        m = json.loads(text)
    except OSError as e:
        raise BVHError(f"{path}:1: cannot read the joint map ({e.strerror})") from None
    except json.JSONDecodeError as e:
        raise BVHError(f"{path}:{e.lineno}: not valid JSON ({e.msg})") from None
    if not isinstance(m, dict):
        raise BVHError(f"{path}:1: a joint map is a JSON object {{SMPL joint: BVH joint}}")

    def line_of(key):
        for i, line in enumerate(text.splitlines(), 1):
            if f'"{key}"' in line:
                return i
        return 1

    rest = m.pop("_rest", None)
    for k, v in m.items():
        if k not in body.JOINT_NAMES:
            raise BVHError(f"{path}:{line_of(k)}: {k!r} is not an SMPL joint (expected one of "
                           f"{', '.join(body.JOINT_NAMES)})")
        if v is None:
            if k not in OPTIONAL_JOINTS:
                raise BVHError(f"{path}:{line_of(k)}: {k!r} cannot be null: only {', '.join(OPTIONAL_JOINTS)} "
                               "may be missing from a rig (the IMU joints, the wrists and the limbs carrying "
                               "them are required)")
            continue
        if not (isinstance(v, str) or (isinstance(v, list) and v and all(isinstance(x, str) for x in v))):
            raise BVHError(f"{path}:{line_of(k)}: {k!r}: expected a BVH joint name, a list of names or null "
                           f"(a joint the rig lacks), found {v!r}")
    missing = [n for n in body.JOINT_NAMES if n not in m]
    if missing:
        raise BVHError(f"{path}:1: the joint map has no entry for {', '.join(missing)} (map a joint the "
                       "rig lacks to null)")
    return {"map": {k: [None] if v is None else [v] if isinstance(v, str) else list(v) for k, v in m.items()},
            "rest": rest, "path": str(path), "lines": {k: line_of(k) for k in m}}


def present_parents(idx) -> list:
    """Each mapped SMPL joint's nearest mapped SMPL ancestor (-1 for the pelvis, None for a joint
    the rig lacks). idx: (24,) BVH joint index or None."""
    out = []
    for j in range(24):
        if idx[j] is None:
            out.append(None)
            continue
        p = body.SMPL_PARENTS[j]
        while p >= 0 and idx[p] is None:
            p = body.SMPL_PARENTS[p]
        out.append(p)
    return out


def resolve_map(clip: BVHClip, cands: dict, source: str = "", lines=None) -> list:
    """SMPL joint -> BVH joint index (24,), first candidate present and unused; None for an
    optional joint whose candidates end with None and none is present. Zero-length End Sites
    (a 0 0 0 OFFSET) are not joints to map."""
    by_name = {strip_name(n): i for i, n in enumerate(clip.names)
               if not (clip.end_site[i] and not np.any(clip.offsets[i]))}
    used, out = set(), []
    for n in body.JOINT_NAMES:
        pick = next((by_name[c] for c in cands[n] if c is not None and c in by_name and by_name[c] not in used),
                    None)
        where = f"{source}:{(lines or {}).get(n, 1)}" if source else f"{clip.path}:1"
        if pick is None and not (cands[n] and cands[n][-1] is None):
            raise BVHError(f"{where}: SMPL joint {n!r}: none of {cands[n]} is a joint of {clip.path}")
        if pick is None and n not in OPTIONAL_JOINTS:
            raise BVHError(f"{where}: SMPL joint {n!r} is required (it carries an IMU or leads to one): "
                           f"none of {[c for c in cands[n] if c]} is a joint of {clip.path}")
        if pick is not None:
            used.add(pick)
        out.append(pick)
    # each mapped joint must lie below its nearest mapped SMPL ancestor in the BVH tree
    for j, pj in enumerate(present_parents(out)):
        if j == 0 or pj is None:
            continue
        a, p = out[j], out[pj]
        k = clip.parents[a]
        while k >= 0 and k != p:
            k = clip.parents[k]
        if k != p:
            where = f"{source}:{(lines or {}).get(body.JOINT_NAMES[j], 1)}" if source else f"{clip.path}:1"
            raise BVHError(f"{where}: {body.JOINT_NAMES[j]} -> {clip.names[a]} is not below "
                           f"{body.JOINT_NAMES[pj]} -> {clip.names[p]} in the BVH tree")
    return out


# --------------------------------------------------------------------------------- rest poses
def _cc_tpose() -> dict:
    return json.loads(resources.files("imuhoi_jax").joinpath("assets/cc_base_tpose.json").read_text())


def rest_frame(clip: BVHClip, rest) -> tuple[np.ndarray, str]:
    """The rest reference as one frame of ``clip``'s channels. rest: "zero", "cc_tpose" (the
    shipped CC T-pose: rotation channels by joint name), an int frame index of the clip, a path
    to a BVH with the same joint names (its frame 0), or a dict {joint: [channel values]}.
    -> ((1, C) channel values, description)."""
    fr = np.zeros((1, clip.frames.shape[1]))
    starts = clip.channel_start
    if isinstance(rest, (int, np.integer)) or (isinstance(rest, str) and rest.lstrip("-").isdigit()):
        i = int(rest)
        if not -clip.n_frames <= i < clip.n_frames:
            raise BVHError(f"{clip.path}:1: rest frame {i} is outside the clip's {clip.n_frames} frames")
        fr = clip.frames[i:i + 1].copy()
        desc = f"frame {i}"
    elif rest in (None, "zero"):
        desc = "zero pose"
    else:
        if rest == "cc_tpose":
            table, desc = _cc_tpose()["rotations"], "CC_Base T-pose (imuhoi_jax/assets/cc_base_tpose.json)"
        elif isinstance(rest, dict):
            table, desc = rest, "given rest rotations"
        else:
            rc = read_bvh(rest)
            G = {n: i for i, n in enumerate(rc.names)}
            table = {}
            for n, k0, chs in zip(rc.names, rc.channel_start, rc.channels):
                table[n] = {c: float(rc.frames[0, k0 + m]) for m, c in enumerate(chs) if c.endswith("rotation")}
            desc = f"frame 0 of {rest}"
            missing = [n for n in clip.names if not n.endswith("_end") and n not in G]
            if missing:
                raise BVHError(f"{rest}:1: the rest file has no joint {missing[0]!r} of {clip.path}")
        for j, (n, k0, chs) in enumerate(zip(clip.names, starts, clip.channels)):
            vals = table.get(n, {})
            for m, c in enumerate(chs):
                if c.endswith("rotation") and c in vals:
                    fr[0, k0 + m] = vals[c]
    # the rest is a pose, not a place: every joint at its OFFSET (no root translation)
    return place_at_offsets(clip, fr), desc


_UNITS = ((0.6, 3.0, 1.0, "m"), (40.0, 90.0, 0.0254, "inch"), (90.0, 300.0, 0.01, "cm"))
# the length unit of CMU's ASF/AMC files (`length 0.45`: 1/0.45 inch), kept by MotionBuilder-
# friendly conversions: a person's rest head-over-feet is 16-36 of them (0.9-2.0 m)
CMU_UNIT_M = 0.0254 / 0.45
_CMU_UNITS = (16.0, 36.0)


def unit_scale(height: float, source: str, skeleton: str = "") -> tuple[float, str]:
    """The length unit of a rig from its rest height (head over feet, file units): m, inch or cm
    by range, CMU's ASF unit only for ``skeleton`` "cmu". -> (metres per unit, unit name);
    `BVHError` (``source:1:``) for a height that is no person's in any of them."""
    for lo, hi, s, name in _UNITS:
        if lo <= height <= hi:
            return s, name
    as_cmu = height * CMU_UNIT_M
    if _CMU_UNITS[0] <= height <= _CMU_UNITS[1]:
        if skeleton == "cmu":
            return CMU_UNIT_M, "cmu (1/0.45 inch, CMU's ASF length unit)"
        raise BVHError(f"{source}:1: the rest pose is {height:.3g} units tall: not a person in m, cm or "
                       f"inches; in CMU's ASF unit (1/0.45 inch) it would be {as_cmu:.2f} m (the "
                       "unit is taken only for --skeleton cmu): pass --height M to rescale")
    raise BVHError(f"{source}:1: the rest pose is {height:.3g} units tall: not a person in m, cm, "
                   "inches or CMU's 1/0.45 inch; pass --height M to rescale")
