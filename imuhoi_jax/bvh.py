"""BVH motion files: parse any hierarchy, forward kinematics, and retarget to the SMPL-24 tree.

``read_bvh(path) -> BVHClip`` reads ROOT / JOINT / End Site hierarchies with per-joint channel
lists in any order and count (0, 3 or 6: positions and rotations, degrees), Euler orders taken
from the channel order (``Zrotation Yrotation Xrotation`` -> R = Rz Ry Rx, intrinsic), and
``Frame Time``. Errors are `BVHError` with ``file:line:`` in front of the message.

``retarget(clip, skeleton="auto", rest=None, fps=30, height=None) -> dict`` maps a clip onto the
project's SMPL-24 conventions (DESIGN section 1):

1. **Joint map** (`SKELETONS`): each SMPL joint takes one BVH joint (first candidate present);
   twist, share and extra bones are skipped: the mapped joints' world rotations already compose
   every rotation along the chain.
2. **Rest reference**: the rig's zero pose is not the SMPL rest pose in general (Character Creator
   rigs point every limb up at zero). SMPL global rotations are world rotations relative to a rest
   pose: ``G_smpl(t) = G_bvh(t) G_bvh,rest^T W^T``, with W the yaw that turns the rest pose to face
   +Z with its left side at +X (SMPL's canonical rest), offsets from the rest joint positions.
   For ``cc`` the rest is the Character Creator T-pose shipped with the package
   (``assets/cc_base_tpose.json``), for ``cmu`` and ``smpl`` the zero pose.
3. **Non-rigid links**: where a BVH joint between two mapped joints rotates on its own (the CC
   neck's NeckTwist02, a hip/pelvis split), the parent's rotation is corrected so that its SMPL
   children point where the BVH's do (a minimal swing for one child, with the link's median
   length over the clip as its offset; a Kabsch fit for several); what remains is the change of
   length of such a link (mm).
4. Units to metres (cm / m / inches from the rest height), up axis to +Y, floor at y = 0 from the
   lowest foot joint, frame 0's pelvis above the origin, resampling to ``fps``
   (`convert.common.Resampler`: decimation for integer ratios, else quaternion interpolation).

``write_bvh(path, clip)`` writes a `BVHClip` back (round trip).

``find_jumps(clip, info)`` / ``jump_parts(clip, info)`` find the frames where the root or a joint
moves further than a body can in one frame (a bind pose in frame 0, a spliced take) and the parts
of the clip between them (`imuhoi convert bvh` cuts and splits there; docs/real-motion.md).
"""

from __future__ import annotations

import dataclasses
import json
import math
from importlib import resources
from pathlib import Path

import numpy as np

from . import body
from .synth_motion import aa_to_R, min_rot, rot_axis

__all__ = ["BVHError", "BVHClip", "read_bvh", "write_bvh", "bvh_forward_kinematics", "SKELETONS",
           "detect_skeleton", "load_joint_map", "retarget", "smpl_clip", "find_jumps", "jump_parts",
           "sub_clip"]


class BVHError(ValueError):
    """A malformed BVH file or joint map; the message starts with ``file:line:``."""


# --------------------------------------------------------------------------------------- parsing
@dataclasses.dataclass
class BVHClip:
    """A parsed BVH file. Joints in file order (parents before children); End Sites are joints
    with no channels named ``<parent>_end`` (``end_site`` True).

    names: J; parents: J (-1 for roots); offsets: (J, 3) in file units; channels: J tuples of
    channel names (``Xposition`` ... ``Zrotation``); frames: (F, C) float64 channel values in
    file order (degrees for rotations); frame_time: s; translation: ``"add"`` (a joint with
    position channels sits at OFFSET + channels) or ``"replace"`` (the channels are its whole local
    translation), decided per file by `detect_translation` unless forced.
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
    if translation not in ("auto", "add", "replace"):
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


# ------------------------------------------------------------------------ forward kinematics
def _axis_rot(axis: str, deg) -> np.ndarray:
    a = np.deg2rad(np.asarray(deg, np.float64))
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    i = "XYZ".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    R[..., i, i] = 1.0
    R[..., j, j] = c
    R[..., k, k] = c
    R[..., j, k] = -s
    R[..., k, j] = s
    return R


def euler_to_matrix(order: str, angles_deg) -> np.ndarray:
    """Intrinsic Euler rotation R = R_{order[0]} R_{order[1]} ..., ``angles_deg`` (..., len(order))."""
    angles_deg = np.asarray(angles_deg, np.float64)
    R = np.broadcast_to(np.eye(3), angles_deg.shape[:-1] + (3, 3)).copy()
    for n, ax in enumerate(order):
        R = R @ _axis_rot(ax, angles_deg[..., n])
    return R


def matrix_to_euler(order: str, R) -> np.ndarray:
    """Inverse of `euler_to_matrix` for a 3-axis ``order`` (all distinct). (..., 3, 3) -> degrees."""
    i, j, k = ("XYZ".index(a) for a in order)
    R = np.asarray(R, np.float64)
    sign = 1.0 if (j - i) % 3 == 1 else -1.0  # even (cyclic) or odd permutation
    b = np.arcsin(np.clip(sign * R[..., i, k], -1.0, 1.0))
    a = np.arctan2(-sign * R[..., j, k], R[..., k, k])
    c = np.arctan2(-sign * R[..., i, j], R[..., i, i])
    return np.rad2deg(np.stack([a, b, c], -1))


def local_transforms(clip: BVHClip, frames=None):
    """Per-joint local rotations and translations. -> (rot (F, J, 3, 3), trans (F, J, 3)) in file
    units: trans = OFFSET + the joint's position channels (``clip.translation == "add"``) or the
    channels in place of OFFSET on their axes (``"replace"``)."""
    fr = clip.frames if frames is None else np.asarray(frames, np.float64)
    F, J = fr.shape[0], len(clip.names)
    rot = np.broadcast_to(np.eye(3), (F, J, 3, 3)).copy()
    trans = np.broadcast_to(clip.offsets, (F, J, 3)).copy()
    for j, (k0, chs) in enumerate(zip(clip.channel_start, clip.channels)):
        order = "".join(c[0] for c in chs if c.endswith("rotation"))
        if order:
            cols = [k0 + n for n, c in enumerate(chs) if c.endswith("rotation")]
            rot[:, j] = euler_to_matrix(order, fr[:, cols])
        for n, c in enumerate(chs):
            if c.endswith("position"):
                a = "XYZ".index(c[0])
                if clip.translation == "replace":
                    trans[:, j, a] = fr[:, k0 + n]
                else:
                    trans[:, j, a] += fr[:, k0 + n]
    return rot, trans


def bvh_forward_kinematics(clip: BVHClip, frames=None):
    """World rotations and positions of every joint (End Sites included), file units and axes.
    -> (global_rot (F, J, 3, 3), positions (F, J, 3))."""
    return _fk_from_local(clip, *local_transforms(clip, frames))


# ----------------------------------------------------------------------------------- joint maps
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
# interpolated (`_insert_missing`). The IMU joints, the wrists and the limbs that carry them stay required.
OPTIONAL_JOINTS = ("spine2", "spine3", "neck", "left_collar", "right_collar", "left_foot", "right_foot",
                   "left_hand", "right_hand")


# Each SMPL joint: BVH joint candidates, first present wins (each BVH joint used once); a final
# None: the joint may be missing (OPTIONAL_JOINTS only).
SKELETONS = {
    # Character Creator CC_Base rig (iClone exports, the CMU conversion in shared/mocap)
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
_REST_DEFAULT = {"cc": "cc_tpose", "cmu": "auto", "bandai": "auto", "smpl": "auto"}


def _strip(name: str) -> str:
    return name.split(":")[-1].split("|")[-1]


def detect_skeleton(clip: BVHClip) -> str:
    """'cc', 'cmu', 'bandai' or 'smpl' from the joint names; BVHError naming what was seen otherwise."""
    names = {_strip(n) for n in clip.names}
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
    by_name = {_strip(n): i for i, n in enumerate(clip.names)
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
    for j, (k0, chs) in enumerate(zip(starts, clip.channels)):
        for m, c in enumerate(chs):
            if c.endswith("position"):
                fr[0, k0 + m] = clip.offsets[j, "XYZ".index(c[0])] if clip.translation == "replace" else 0.0
    return fr, desc


# ---------------------------------------------------------------------------------- retarget
_UNITS = ((0.6, 3.0, 1.0, "m"), (40.0, 90.0, 0.0254, "inch"), (90.0, 300.0, 0.01, "cm"))
MAX_FK_ERR_M = 0.05  # a retarget whose FK misses the rig's own joints by more is refused, not written
ZERO_LEN_M = 1e-6  # m: a link or bone shorter than this has no direction (zero-length bones: OFFSET 0 0 0)
# the length unit of CMU's ASF/AMC files (`length 0.45`: 1/0.45 inch), kept by MotionBuilder-
# friendly conversions: a person's rest head-over-feet is 16-36 of them (0.9-2.0 m)
CMU_UNIT_M = 0.0254 / 0.45
_CMU_UNITS = (16.0, 36.0)


def _unit_scale(height: float, source: str, skeleton: str = ""):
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


def _axis_to_y(u) -> np.ndarray:
    """Proper rotation C with C @ (signed axis nearest u) = +Y."""
    k = int(np.argmax(np.abs(u)))
    s = np.sign(u[k])
    e = np.zeros(3)
    e[k] = s
    if k == 1:
        return np.eye(3) if s > 0 else np.diag([1.0, -1.0, -1.0])
    # rotate e onto +Y about the axis e x Y (90 degrees)
    axis = np.cross(e, [0.0, 1.0, 0.0])
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + K + K @ K  # sin 90 = 1, 1 - cos 90 = 1


def _kabsch(A, B, w):
    """Rotation R minimising sum_k w_k |R a_k - b_k|^2. A, B: (F, K, 3); w: (K,) -> (F, 3, 3)."""
    H = np.einsum("k,fki,fkj->fij", w, B, A)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.broadcast_to(np.eye(3), H.shape).copy()
    D[:, 2, 2] = d
    return U @ D @ Vt


def _min_rot_or_eye(u, v) -> np.ndarray:
    """`min_rot` (F, 3) -> (F, 3, 3), the identity on frames where u or v has no length."""
    ok = (np.linalg.norm(u, axis=-1) > ZERO_LEN_M) & (np.linalg.norm(v, axis=-1) > ZERO_LEN_M)
    if np.all(ok):
        return min_rot(u, v)
    out = np.broadcast_to(np.eye(3), u.shape[:-1] + (3, 3)).copy()
    if np.any(ok):
        out[ok] = min_rot(u[ok], v[ok])
    return out


def _rigid_link(clip: BVHClip, child: int, parent: int) -> bool:
    """True when the BVH chain parent -> child has no rotating joint strictly between them."""
    k = clip.parents[child]
    while k != parent:
        if any(c.endswith("rotation") for c in clip.channels[k]) or \
                any(c.endswith("position") for c in clip.channels[k]):
            return False
        k = clip.parents[k]
    return True


def retarget(clip: BVHClip, skeleton="auto", rest=None, fps: float = 30.0, height: float | None = None,
             floor: bool = True, clearance: float = 0.02) -> dict:
    """Map a BVH clip onto SMPL-24 (module docstring). skeleton: "auto" | "cc" | "cmu" | "bandai" |
    "smpl" | a joint-map JSON path; rest: None (the skeleton's default) | "auto" | "zero" | "cc_tpose"
    | int frame | REST.bvh path.

    -> dict: ``pose`` (T, 24, 3, 3) local rotations, ``root`` (T, 3), ``joints`` (T, 24, 3),
    ``global_rot`` (T, 24, 3, 3), ``offsets`` (24, 3) (row 0 = rest pelvis position above the
    floor), float64; ``fps``; ``info`` (skeleton, rest, translation convention, units, up axis,
    mapped and ``interpolated`` joints, source fps, ``fk_err_max_m``: the largest distance between
    SMPL FK and the BVH's own joints the rig has, on the output frames).
    """
    from .convert.common import Resampler, forward_kinematics_np, orthonormalize

    if not fps > 0:
        raise BVHError(f"{clip.path}:1: output fps must be > 0, found {fps}")
    if clip.n_frames < 1:
        raise BVHError(f"{clip.path}:1: the clip has no frames")
    lines = None
    if skeleton == "auto":
        skeleton = detect_skeleton(clip)
    if skeleton in SKELETONS:
        cands, map_src = SKELETONS[skeleton], ""
        rest = _REST_DEFAULT[skeleton] if rest is None else rest
    else:
        jm = load_joint_map(skeleton)
        cands, map_src, lines = jm["map"], jm["path"], jm["lines"]
        rest = (jm["rest"] if jm["rest"] is not None else "auto") if rest is None else rest
    idx = resolve_map(clip, cands, map_src, lines)
    present = [j for j in range(24) if idx[j] is not None]
    rpar = present_parents(idx)

    # resample the clip's channels' rotations and positions to fps first (BVH level), so the
    # SMPL result is compared with the BVH's own FK on the very same frames
    rot, trans = local_transforms(clip)
    rs = Resampler(clip.n_frames, clip.fps, fps)
    rot = rs.rotations(rot, "rotations")
    trans = rs.positions(trans, "translations")
    G, P = _fk_from_local(clip, rot, trans)
    rest_info = {}
    if rest == "auto":
        from .rest_pose import rest_auto

        Gr, Pr, rest_desc, rest_info = rest_auto(clip, idx)
    else:
        rest_fr, rest_desc = rest_frame(clip, rest)
        Gr, Pr = bvh_forward_kinematics(clip, rest_fr)
        Gr, Pr = Gr[0], Pr[0]

    # units and up axis, from the rest pose
    feet = [idx[j] for j in (7, 8, 10, 11) if idx[j] is not None]
    up_vec = Pr[idx[15]] - Pr[feet].mean(0)
    tall = float(np.linalg.norm(up_vec))
    if not tall > 0:
        raise BVHError(f"{clip.path}:1: the rest pose ({rest_desc}) puts the head {clip.names[idx[15]]!r} "
                       "at the feet: no up axis or height; pass --rest zero|FRAME|REST.bvh")
    C = _axis_to_y(up_vec)
    if height is None:
        scale, unit = _unit_scale(tall, clip.path, skeleton)
    else:
        if not 0.5 <= float(height) <= 2.5:
            raise BVHError(f"{clip.path}:1: --height {height} m is not a person's height (0.5-2.5)")
        scale, unit = float(height) / (tall * 1.075), "rescaled"  # head joint ~ 93 % of the height
    P = scale * np.einsum("ij,ftj->fti", C, P)
    G = np.einsum("ij,ftjk->ftik", C, G)
    Pr = scale * Pr @ C.T
    Gr = np.einsum("ij,tjk->tik", C, Gr)
    # canonical facing of the rest: left hip at +X, so the body faces +Z
    lr = Pr[idx[1]] - Pr[idx[2]]
    W = rot_axis(1, math.atan2(lr[2], lr[0]))  # W @ lr has z = 0, x > 0
    Pr_c = Pr @ W.T
    ip = [idx[j] for j in present]
    Gs = np.zeros((G.shape[0], 24, 3, 3))
    Gs[:, present] = G[:, ip] @ np.swapaxes(Gr[ip], -1, -2) @ W.T  # SMPL global rotations
    Pm = np.full((G.shape[0], 24, 3), np.nan)
    Pm[:, present] = P[:, ip]  # the mapped BVH joints
    offsets = np.zeros((24, 3))  # to the nearest mapped ancestor, for now
    for j in present[1:]:
        offsets[j] = Pr_c[idx[j]] - Pr_c[idx[rpar[j]]]

    # non-rigid links: correct the parent's rotation towards where its children are
    kids = {j: [c for c in present[1:] if rpar[c] == j] for j in present}
    for j in present:
        soft = [c for c in kids[j] if not _rigid_link(clip, idx[c], idx[j])]
        if not soft:
            continue
        cs = kids[j]
        A = np.einsum("fij,kj->fki", Gs[:, j], offsets[cs])  # where the rotation puts them
        B = Pm[:, cs] - Pm[:, j:j + 1]  # where they are
        if len(cs) == 1:
            # a link that bends inside: the rest direction, the clip's median length
            L = np.median(np.linalg.norm(B[:, 0], axis=-1))
            n0 = np.linalg.norm(offsets[cs[0]])
            if not (n0 > ZERO_LEN_M and L > ZERO_LEN_M):
                continue  # a link of no length has no direction to correct
            offsets[cs[0]] *= L / n0
            Cr = _min_rot_or_eye(A[:, 0], B[:, 0])
        else:
            w = np.linalg.norm(offsets[cs], axis=-1)
            if not w.sum() > ZERO_LEN_M:
                continue
            Cr = _kabsch(A, B, w / w.sum())
        Gs[:, j] = Cr @ Gs[:, j]
    try:
        Gs, offsets, interpolated = _insert_missing(Gs, offsets, idx, rpar)
    except ValueError as e:
        raise BVHError(f"{clip.path}:1: cannot insert the joint the rig lacks: {e}") from None
    pose = np.empty_like(Gs)
    pose[:, 0] = Gs[:, 0]
    for j in range(1, 24):
        pose[:, j] = np.swapaxes(Gs[:, body.SMPL_PARENTS[j]], -1, -2) @ Gs[:, j]
    pose = orthonormalize(pose)
    bad = [j for j in range(24) if not np.all(np.isfinite(pose[:, j]))]
    if bad:
        j = bad[0]
        src = clip.names[idx[j]] if idx[j] is not None else "interpolated"
        raise BVHError(f"{clip.path}:1: the retargeted rotation of {body.JOINT_NAMES[j]} ({src}) is not "
                       f"finite with the rest {rest_desc!r}: a bone of the rig has no length or direction "
                       "there; pass --rest zero|FRAME|REST.bvh or a joint map")

    rest_full = np.zeros((24, 3))
    for j in range(1, 24):
        rest_full[j] = rest_full[body.SMPL_PARENTS[j]] + offsets[j]
    offsets[0] = (0.0, -rest_full[[7, 8, 10, 11], 1].min() + clearance, 0.0)
    root = Pm[:, 0].copy()
    _, joints = forward_kinematics_np(offsets, pose, root)
    if floor:
        low = np.percentile(joints[:, [7, 8, 10, 11], 1].min(1), 1.0)
        shift_y = -(low - clearance)
    else:
        shift_y = 0.0
    shift = np.array([-root[0, 0], shift_y, -root[0, 2]])
    root = root + shift
    g_out, joints = forward_kinematics_np(offsets, pose, root)
    err_j = np.max(np.linalg.norm(joints[:, present] - (Pm[:, present] + shift), axis=-1), 0)
    if err_j.max() > MAX_FK_ERR_M:
        bad = body.JOINT_NAMES[present[int(np.argmax(err_j))]]
        raise BVHError(f"{clip.path}:1: the SMPL skeleton misses the rig's own {bad} by {err_j.max():.2f} m "
                       f"(more than {MAX_FK_ERR_M} m): the rest pose, joint map or position-channel reading "
                       f"({clip.translation}, {clip.translation_evidence}) does not fit this file")
    ax = int(np.argmax(np.abs(up_vec)))
    info = {"source": str(clip.path), "skeleton": skeleton if map_src == "" else map_src,
            "rest": rest_desc, "translation": clip.translation,
            "translation_evidence": clip.translation_evidence, "units": unit, "scale_to_m": scale,
            "up_axis": ("" if up_vec[ax] > 0 else "-") + "xyz"[ax],
            "source_fps": clip.fps, "fps": float(fps), "n_source_frames": clip.n_frames,
            "mapped": {body.JOINT_NAMES[j]: _strip(clip.names[idx[j]]) for j in present},
            "interpolated": interpolated, "fk_err_max_m": float(err_j.max()),
            "fk_err_joint_m": {body.JOINT_NAMES[j]: float(e) for j, e in zip(present, err_j)}}
    if rest_info:
        info["rest_solve"] = rest_info
    if rest_info.get("fallback"):
        info["rest_fallback"] = rest_info["fallback"]
    return {"pose": pose, "root": root, "joints": joints, "global_rot": g_out, "offsets": offsets,
            "fps": float(fps), "info": info}


# ------------------------------------------------------------------------------------ jump cuts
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
    by_name = {_strip(n): i for i, n in enumerate(clip.names)}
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


def _twist_angle(Q, d) -> np.ndarray:
    """Angle (rad) of the twist of rotations Q (..., 3, 3) about the unit axis d (swing-twist)."""
    from .convert.common import matrix_to_quat_np

    q = matrix_to_quat_np(Q)
    return np.angle(np.exp(2j * np.arctan2(q[..., 1:] @ d, q[..., 0])))


def _insert_missing(Gs, off_red, idx, rpar):
    """Insert the SMPL joints a rig lacks (docs/real-motion.md, "Sparse rigs").

    A missing joint M between SMPL parent A and the next mapped joint B of its chain sits on the
    rest segment A-B at SMPL's share of the segment length (``f``). Its global rotation is A's
    composed with the share ``f`` of the twist of B relative to A about the segment, when B is the
    only mapped joint hanging from M; any swing of M, or any rotation when other mapped joints
    hang from it (a missing spine3 carries the neck and both collars), would move a joint the rig
    has away from where the rig's own FK puts it. A missing leaf (hand, foot) continues its
    parent's bone (SMPL's offset, turned from SMPL's parent bone onto the rig's, scaled by its
    length) and takes its parent's rotation.

    Gs: (T, 24, 3, 3) SMPL global rotations of the mapped joints; off_red: (24, 3) offsets of the
    mapped joints from their nearest mapped ancestor (rpar). -> (Gs, offsets (24, 3) on the full
    tree, names of the interpolated joints)."""
    missing = [j for j in range(24) if idx[j] is None]
    if not missing:
        return Gs, off_red, []
    Gs = Gs.copy()
    R = {}  # rest positions
    for j in range(24):
        if idx[j] is not None:
            R[j] = np.zeros(3) if j == 0 else R[rpar[j]] + off_red[j]
    kids = {j: [c for c in range(24) if body.SMPL_PARENTS[c] == j] for j in range(24)}

    def hanging(j):  # mapped joints below j through missing joints only
        out = []
        for c in kids[j]:
            out += [c] if idx[c] is not None else hanging(c)
        return out

    d_def = body.default_offsets(1.75).astype(np.float64)
    d_len = np.linalg.norm(d_def, axis=-1)
    # process parents first; a mapped joint's rest position is known, a missing one's is set here
    for j in missing:
        p = body.SMPL_PARENTS[j]
        path, c = [j], min(kids[j], default=None)
        while c is not None and idx[c] is None:
            path.append(c)
            c = min(kids[c], default=None)
        if c is None:  # a leaf block: continue the parent's bone
            gp = body.SMPL_PARENTS[p]
            seg, seg_def = R[p] - R[gp], d_def[p]
            while np.linalg.norm(seg) <= ZERO_LEN_M and gp > 0:  # a zero-length bone: merge with the one above
                seg_def = seg_def + d_def[gp]
                gp = body.SMPL_PARENTS[gp]
                seg = R[p] - R[gp]
            if np.linalg.norm(seg) <= ZERO_LEN_M:
                raise ValueError(f"{body.JOINT_NAMES[j]}: every bone above it has zero length")
            turn = min_rot(seg_def, seg)
            R[j] = R[p] + (np.linalg.norm(seg) / np.linalg.norm(seg_def)) * (turn @ d_def[j])
            Gs[:, j] = Gs[:, p]
            continue
        f = d_len[j] / (d_len[j] + sum(d_len[k] for k in path[1:]) + d_len[c])
        R[j] = R[p] + f * (R[c] - R[p])
        if hanging(j) == [c] and np.linalg.norm(R[c] - R[j]) > ZERO_LEN_M:
            d = R[c] - R[j]
            d = d / np.linalg.norm(d)
            theta = _twist_angle(np.swapaxes(Gs[:, p], -1, -2) @ Gs[:, c], d)
            Gs[:, j] = Gs[:, p] @ aa_to_R((f * theta)[:, None] * d)
        else:
            Gs[:, j] = Gs[:, p]
    offsets = np.zeros((24, 3))
    for j in range(1, 24):
        offsets[j] = R[j] - R[body.SMPL_PARENTS[j]]
    return Gs, offsets, [body.JOINT_NAMES[j] for j in missing]


def _fk_from_local(clip: BVHClip, rot, trans):
    G = np.empty_like(rot)
    P = np.empty_like(trans)
    for j, p in enumerate(clip.parents):
        if p < 0:
            G[:, j], P[:, j] = rot[:, j], trans[:, j]
        else:
            G[:, j] = G[:, p] @ rot[:, j]
            P[:, j] = P[:, p] + np.einsum("fij,fj->fi", G[:, p], trans[:, j])
    return G, P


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


