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
"""

from __future__ import annotations

import dataclasses
import json
import math
from importlib import resources
from pathlib import Path

import numpy as np

from . import body
from .synth_motion import min_rot, rot_axis

__all__ = ["BVHError", "BVHClip", "read_bvh", "write_bvh", "bvh_forward_kinematics", "SKELETONS",
           "detect_skeleton", "load_joint_map", "retarget", "smpl_clip"]


class BVHError(ValueError):
    """A malformed BVH file or joint map; the message starts with ``file:line:``."""


# --------------------------------------------------------------------------------------- parsing
@dataclasses.dataclass
class BVHClip:
    """A parsed BVH file. Joints in file order (parents before children); End Sites are joints
    with no channels named ``<parent>_end`` (``end_site`` True).

    names: J; parents: J (-1 for roots); offsets: (J, 3) in file units; channels: J tuples of
    channel names (``Xposition`` ... ``Zrotation``); frames: (F, C) float64 channel values in
    file order (degrees for rotations); frame_time: s.
    """

    path: str
    names: list
    parents: list
    offsets: np.ndarray
    channels: list
    end_site: list
    frames: np.ndarray
    frame_time: float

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


def read_bvh(path) -> BVHClip:
    """Parse a BVH file. -> `BVHClip`. `BVHError` (``file:line: message``) on any defect:
    truncated hierarchy or MOTION block, channel counts that do not match the hierarchy,
    non-numeric values, a zero or negative frame time, unknown channel names."""
    path = Path(path)
    try:
        text = path.read_text(errors="strict")
    except UnicodeDecodeError as e:
        raise BVHError(f"{path}: not a text file ({e.reason} at byte {e.start})") from None
    except OSError as e:
        raise BVHError(f"{path}: cannot read ({e.strerror})") from None
    return parse_bvh(text, str(path))


def parse_bvh(text: str, source: str = "<bvh>") -> BVHClip:
    """`read_bvh` on a string; ``source`` names it in errors."""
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

    names, parents, offsets, channels, ends = [], [], [], [], []
    expect("HIERARCHY")

    def joint(parent, kind_ln):
        ln, name = nxt("a joint name")
        if name in names:
            raise err(ln, f"joint name {name!r} appears twice")
        idx = len(names)
        names.append(name)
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
    return BVHClip(source, names, parents, np.asarray(offsets, np.float64), channels, ends, frames,
                   float(frame_time))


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
    units: trans = OFFSET + the joint's position channels (when it has them)."""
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
                trans[:, j, "XYZ".index(c[0])] += fr[:, k0 + n]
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
            out[smpl.format(side=side)] = [c.format(s=s, S=S) for c in cands]
    return out


# Each SMPL joint: BVH joint candidates, first present wins (each BVH joint used once).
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
        "spine1": ["LowerBack", "Spine"], "spine2": ["Spine", "Spine1"], "spine3": ["Spine1", "Spine2"],
        "neck": ["Neck"], "head": ["Head"],
        "{side}_collar": ["{S}Shoulder"], "{side}_shoulder": ["{S}Arm"], "{side}_elbow": ["{S}ForeArm"],
        "{side}_wrist": ["{S}Hand"],
        "{side}_hand": ["{S}FingerBase", "{S}HandMiddle1", "{S}HandIndex1", "{S}Hand_end"],
    }),
    # the project's own SMPL-24 export (joint names = body.JOINT_NAMES)
    "smpl": {n: [n] for n in body.JOINT_NAMES},
}
_REST_DEFAULT = {"cc": "cc_tpose", "cmu": "zero", "smpl": "zero"}


def _strip(name: str) -> str:
    return name.split(":")[-1].split("|")[-1]


def detect_skeleton(clip: BVHClip) -> str:
    """'cc', 'cmu' or 'smpl' from the joint names; BVHError naming what was seen otherwise."""
    names = {_strip(n) for n in clip.names}
    if "CC_Base_Hip" in names:
        return "cc"
    if set(body.JOINT_NAMES) <= names:
        return "smpl"
    if {"Hips", "LeftUpLeg", "LeftForeArm", "RightHand", "Head"} <= names:
        return "cmu"
    shown = ", ".join(sorted(n for n in names if not n.endswith("_end"))[:12])
    raise BVHError(f"{clip.path}:1: cannot tell the skeleton from the joint names ({shown}, ...): "
                   "pass --skeleton cc|cmu|smpl or a joint map MAP.json")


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
        if not (isinstance(v, str) or (isinstance(v, list) and v and all(isinstance(x, str) for x in v))):
            raise BVHError(f"{path}:{line_of(k)}: {k!r}: expected a BVH joint name or a list of names, found {v!r}")
    missing = [n for n in body.JOINT_NAMES if n not in m]
    if missing:
        raise BVHError(f"{path}:1: the joint map has no entry for {', '.join(missing)}")
    return {"map": {k: [v] if isinstance(v, str) else list(v) for k, v in m.items()}, "rest": rest,
            "path": str(path), "lines": {k: line_of(k) for k in m}}


def resolve_map(clip: BVHClip, cands: dict, source: str = "", lines=None) -> list:
    """SMPL joint -> BVH joint index (24,), first candidate present and unused."""
    by_name = {_strip(n): i for i, n in enumerate(clip.names)}
    used, out = set(), []
    for n in body.JOINT_NAMES:
        pick = next((by_name[c] for c in cands[n] if c in by_name and by_name[c] not in used), None)
        if pick is None:
            where = f"{source}:{(lines or {}).get(n, 1)}" if source else f"{clip.path}:1"
            raise BVHError(f"{where}: SMPL joint {n!r}: none of {cands[n]} is a joint of {clip.path}")
        used.add(pick)
        out.append(pick)
    # each mapped parent must be an ancestor in the BVH tree
    for j in range(1, 24):
        a, p = out[j], out[body.SMPL_PARENTS[j]]
        k = clip.parents[a]
        while k >= 0 and k != p:
            k = clip.parents[k]
        if k != p:
            raise BVHError(f"{source or clip.path}:1: {body.JOINT_NAMES[j]} -> {clip.names[a]} is "
                           f"not below {body.JOINT_NAMES[body.SMPL_PARENTS[j]]} -> {clip.names[p]} in the BVH tree")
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
    # the rest is a pose, not a place: no root translation
    for k0, chs in zip(starts, clip.channels):
        for m, c in enumerate(chs):
            if c.endswith("position"):
                fr[0, k0 + m] = 0.0
    return fr, desc


# ---------------------------------------------------------------------------------- retarget
_UNITS = ((0.6, 3.0, 1.0, "m"), (40.0, 90.0, 0.0254, "inch"), (90.0, 300.0, 0.01, "cm"))


def _unit_scale(height: float, source: str):
    for lo, hi, s, name in _UNITS:
        if lo <= height <= hi:
            return s, name
    raise BVHError(f"{source}:1: the rest pose is {height:.3g} units tall: not a person in m, cm or "
                   "inches; pass --height M to rescale")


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
    """Map a BVH clip onto SMPL-24 (module docstring). skeleton: "auto" | "cc" | "cmu" | "smpl" |
    a joint-map JSON path; rest: None (the skeleton's default) | "zero" | int frame | REST.bvh path.

    -> dict: ``pose`` (T, 24, 3, 3) local rotations, ``root`` (T, 3), ``joints`` (T, 24, 3),
    ``global_rot`` (T, 24, 3, 3), ``offsets`` (24, 3) (row 0 = rest pelvis position above the
    floor), float64; ``fps``; ``info`` (skeleton, rest, units, up axis, mapped joints, source
    fps, ``fk_err_max_m``: the largest distance between SMPL FK and the BVH's own joints on the
    output frames).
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
        rest = (jm["rest"] if jm["rest"] is not None else "zero") if rest is None else rest
    idx = resolve_map(clip, cands, map_src, lines)
    rest_fr, rest_desc = rest_frame(clip, rest)

    # resample the clip's channels' rotations and positions to fps first (BVH level), so the
    # SMPL result is compared with the BVH's own FK on the very same frames
    rot, trans = local_transforms(clip)
    rs = Resampler(clip.n_frames, clip.fps, fps)
    rot = rs.rotations(rot, "rotations")
    trans = rs.positions(trans, "translations")
    G, P = _fk_from_local(clip, rot, trans)
    Gr, Pr = bvh_forward_kinematics(clip, rest_fr)
    Gr, Pr = Gr[0], Pr[0]

    # units and up axis, from the rest pose
    feet = [idx[7], idx[8], idx[10], idx[11]]
    up_vec = Pr[idx[15]] - Pr[feet].mean(0)
    C = _axis_to_y(up_vec)
    tall = float(np.linalg.norm(up_vec))
    if height is None:
        scale, unit = _unit_scale(tall, clip.path)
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
    Gs = G[:, idx] @ np.swapaxes(Gr[idx], -1, -2) @ W.T  # (T, 24, 3, 3) SMPL global rotations
    Pm = P[:, idx]  # (T, 24, 3) the mapped BVH joints
    offsets = np.zeros((24, 3))
    for j in range(1, 24):
        offsets[j] = Pr_c[idx[j]] - Pr_c[idx[body.SMPL_PARENTS[j]]]

    # non-rigid links: correct the parent's rotation towards where its children are
    kids = {j: [c for c in range(1, 24) if body.SMPL_PARENTS[c] == j] for j in range(24)}
    for j in range(24):
        soft = [c for c in kids[j] if not _rigid_link(clip, idx[c], idx[j])]
        if not soft:
            continue
        cs = kids[j]
        A = np.einsum("fij,kj->fki", Gs[:, j], offsets[cs])  # where the rotation puts them
        B = Pm[:, cs] - Pm[:, j:j + 1]  # where they are
        if len(cs) == 1:
            # a link that bends inside: the rest direction, the clip's median length
            L = np.median(np.linalg.norm(B[:, 0], axis=-1))
            offsets[cs[0]] *= L / np.linalg.norm(offsets[cs[0]])
            Cr = min_rot(A[:, 0], B[:, 0])
        else:
            w = np.linalg.norm(offsets[cs], axis=-1)
            Cr = _kabsch(A, B, w / w.sum())
        Gs[:, j] = Cr @ Gs[:, j]
    pose = np.empty_like(Gs)
    pose[:, 0] = Gs[:, 0]
    for j in range(1, 24):
        pose[:, j] = np.swapaxes(Gs[:, body.SMPL_PARENTS[j]], -1, -2) @ Gs[:, j]
    pose = orthonormalize(pose)

    root = Pm[:, 0].copy()
    if floor:
        low = np.percentile(Pm[:, [7, 8, 10, 11], 1].min(1), 1.0)
        shift_y = -(low - clearance)
    else:
        shift_y = 0.0
    shift = np.array([-root[0, 0], shift_y, -root[0, 2]])
    root = root + shift
    offsets[0] = (0.0, -(Pr_c[idx][[7, 8, 10, 11], 1].min() - Pr_c[idx[0], 1]) + clearance, 0.0)
    g_out, joints = forward_kinematics_np(offsets, pose, root)
    err_j = np.max(np.linalg.norm(joints - (Pm + shift), axis=-1), 0)
    info = {"source": str(clip.path), "skeleton": skeleton if map_src == "" else map_src,
            "rest": rest_desc, "units": unit, "scale_to_m": scale,
            "up_axis": "xyz"[int(np.argmax(np.abs(up_vec)))] if up_vec[int(np.argmax(np.abs(up_vec)))] > 0
            else "-" + "xyz"[int(np.argmax(np.abs(up_vec)))],
            "source_fps": clip.fps, "fps": float(fps), "n_source_frames": clip.n_frames,
            "mapped": {n: _strip(clip.names[i]) for n, i in zip(body.JOINT_NAMES, idx)},
            "fk_err_max_m": float(err_j.max()),
            "fk_err_joint_m": {n: float(e) for n, e in zip(body.JOINT_NAMES, err_j)}}
    return {"pose": pose, "root": root, "joints": joints, "global_rot": g_out, "offsets": offsets,
            "fps": float(fps), "info": info}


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
                   cols, clip.frame_time)


