"""Plausibility of a predicted motion: the frames in which the body does what no body does
(docs/metrics.md "Plausibility").

    flags = frame_flags(root, joints, fps=30.0, standing_height=standing_pelvis_height(offsets))
    block = summarize(flags, fps=30.0)               # {"implausible_share", "checks": {...}, ...}
    print(describe(block))                           # "12.0 % of frames implausible: root speed ..."

Every check compares a smoothed kinematic quantity of the prediction with a physical bound (the
module constants below, each with its reason). The derivatives are finite differences over
+-``SMOOTH_FRAMES_S`` (2 frames at 30 fps), so a correct prediction's sensor-level jitter (a few mm)
stays far below every bound, while a one-frame jump of tens of cm does not. World frame: Y up,
metres, the floor at y = 0 (DESIGN section 1; the converters and the calibration put the feet
there). Pure numpy; no model code.
"""

from __future__ import annotations

import numpy as np

G = 9.81  # m/s²

# Horizontal root speed. The fastest measured human speed is Usain Bolt's 12.4 m/s peak (100 m
# final, Berlin 2009, 60-80 m split; Graubner & Nixdorf, New Studies in Athletics 26, 2011);
# a pelvis moving faster over 0.13 s is not a body running.
ROOT_SPEED_MAX_M_S = 12.5

# Root (pelvis) acceleration, 3-D, averaged over the 0.13 s difference window. Sprint starts
# reach ~1 g horizontally; the pelvis of a runner at heel strike or of a stiff landing from a jump
# peaks at 2-4 g for a few tens of ms, which the window averages down: in this window the 46 CMU
# mocap clips the shipped library was built from reach 4.9 g (subject 5's dance jumps), 247 Bandai clips 2.6 g. 6 g
# sustained over 0.13 s is beyond them; a one-frame root jump of 0.37 m at 30 fps reads as 8.5 g.
ROOT_ACC_MAX_M_S2 = 6.0 * G

# Any joint's speed. The fastest body points are the swing foot of a sprinter (about twice the
# body speed at mid-swing: ~24 m/s at 12 m/s) and the wrist in an overarm throw (~20 m/s at
# ball release); 25 m/s is above both.
JOINT_SPEED_MAX_M_S = 25.0

# Pelvis height above the floor as a fraction of the body's standing pelvis height. In a full
# deep squat (ankle 35° dorsiflexed, knee 150° flexed) the SMPL pelvis joint of the default body
# sits at 0.32 of its standing height; 0.28 leaves ~5 cm for soft tissue and pose error. Sitting
# or lying on the floor goes lower and is flagged too: the shipped models' training motion has
# neither, and for an IMU model a pelvis that low is almost always vertical drift.
PELVIS_MIN_FRACTION = 0.28

# Pelvis rise above its standing height: rising onto the toes lifts it ~0.1 m, the best standing
# vertical jumps lift the centre of mass ~0.7 m (elite basketball and volleyball players).
PELVIS_MAX_RISE_M = 0.8

# Floating: every joint higher than FLOAT_CLEARANCE_M above the floor for longer than a jump's
# flight time. A vertical jump of height h is airborne 2 sqrt(2 h / g): 0.8 s for h = 0.78 m,
# above the best standing jumps. 0.2 m is above the highest joint-to-floor distance of a planted
# foot (the ankle at ~7 cm) with margin for pose error. A body standing on a chair or sitting on a
# table (nothing of which an IMU model knows) is flagged as well.
FLOAT_CLEARANCE_M = 0.2
FLIGHT_MAX_S = 0.8

SMOOTH_FRAMES_S = 1.0 / 15.0  # finite differences over +-2 frames at 30 fps
N_RANGES = 5  # flagged frame ranges listed per check

# check name -> (console wording, bound, unit) in the order they are reported
CHECKS = {
    "root_speed": ("root speed", ROOT_SPEED_MAX_M_S, "m/s"),
    "root_acceleration": ("root acceleration", ROOT_ACC_MAX_M_S2, "m/s²"),
    "joint_speed": ("joint speed", JOINT_SPEED_MAX_M_S, "m/s"),
    "pelvis_low": ("pelvis below", PELVIS_MIN_FRACTION, "x standing height"),
    "pelvis_high": ("pelvis above standing height +", PELVIS_MAX_RISE_M, "m"),
    "floating": ("whole body above the floor by", FLOAT_CLEARANCE_M, "m"),
}
FLAG_PREFIX = "implausible_"  # prediction .npz keys: implausible_frame, implausible_<check>


def standing_pelvis_height(offsets) -> float:
    """The pelvis's height above the lowest joint (the ball of the foot) in the rest pose, m.
    offsets: (24, 3) rest offsets (``body`` conventions). -> float."""
    from imuhoi_jax.model import body

    o = np.asarray(offsets, np.float64)
    if o.shape != (24, 3) or not np.isfinite(o).all():
        raise ValueError(f"offsets: expected finite (24, 3), found shape {o.shape}")
    p = np.zeros((24, 3))
    for j in range(1, 24):
        p[j] = p[body.SMPL_PARENTS[j]] + o[j]
    h = float(-p[:, 1].min())
    if not h > 0:
        raise ValueError(f"offsets: the rest pose has no joint below the pelvis (standing height {h:.3f} m)")
    return h


def _window(fps: float) -> int:
    return max(1, int(round(float(fps) * SMOOTH_FRAMES_S)))


def velocity(x, fps: float):
    """Central difference over +-k frames (k = ``SMOOTH_FRAMES_S`` * fps), one-sided where the
    window leaves the sequence. x: (T, ...) -> (T, ...) per second."""
    x = np.asarray(x, np.float64)
    T, k = x.shape[0], _window(fps)
    if T < 2:
        return np.zeros_like(x)
    t = np.arange(T)
    hi, lo = np.minimum(t + k, T - 1), np.maximum(t - k, 0)
    span = ((hi - lo) / float(fps)).reshape((T,) + (1,) * (x.ndim - 1))
    return (x[hi] - x[lo]) / span


def acceleration(x, fps: float):
    """Second difference over +-k frames, (x[t+k] - 2 x[t] + x[t-k]) / (k dt)²; frames nearer
    than k to an end take the value of the nearest frame with a whole window (zero when the
    sequence is shorter than 2k + 1 frames). x: (T, ...) -> (T, ...) per second²."""
    x = np.asarray(x, np.float64)
    T, k = x.shape[0], _window(fps)
    if T < 2 * k + 1:
        return np.zeros_like(x)
    t = np.clip(np.arange(T), k, T - 1 - k)
    return (x[t + k] - 2 * x[t] + x[t - k]) * (float(fps) / k) ** 2


def _runs(flag):
    """(T,) bool -> [(first, last)] inclusive index ranges of the True runs."""
    f = np.concatenate([[False], np.asarray(flag, bool), [False]])
    d = np.diff(f.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), (np.flatnonzero(d == -1) - 1).tolist()))


def frame_flags(root, joints, fps: float, standing_height: float) -> dict:
    """Per-frame flags of every check in ``CHECKS``.

    root: (T, 3) pelvis position, m, Y up, floor at y = 0; joints: (T, 24, 3) world joint
    positions; fps: frame rate; standing_height: the body's standing pelvis height, m
    (``standing_pelvis_height(offsets)``). -> {check: (T,) bool}.
    """
    root = np.asarray(root, np.float64)
    joints = np.asarray(joints, np.float64)
    if root.ndim != 2 or root.shape[1] != 3:
        raise ValueError(f"root: expected shape (T, 3), found {root.shape}")
    T = root.shape[0]
    if joints.shape != (T, 24, 3):
        raise ValueError(f"joints: expected shape ({T}, 24, 3), found {joints.shape}")
    if not fps > 0:
        raise ValueError(f"fps: expected > 0, found {fps}")
    if not standing_height > 0:
        raise ValueError(f"standing_height: expected > 0 m, found {standing_height}")
    v = velocity(root, fps)
    flags = {
        "root_speed": np.linalg.norm(v[:, [0, 2]], axis=-1) > ROOT_SPEED_MAX_M_S,
        "root_acceleration": np.linalg.norm(acceleration(root, fps), axis=-1) > ROOT_ACC_MAX_M_S2,
        "joint_speed": np.linalg.norm(velocity(joints, fps), axis=-1).max(-1) > JOINT_SPEED_MAX_M_S,
        "pelvis_low": root[:, 1] < PELVIS_MIN_FRACTION * standing_height,
        "pelvis_high": root[:, 1] > standing_height + PELVIS_MAX_RISE_M,
    }
    up = joints[..., 1].min(-1) > FLOAT_CLEARANCE_M
    floating = np.zeros(T, bool)
    for a, b in _runs(up):
        if (b - a + 1) / float(fps) > FLIGHT_MAX_S:
            floating[a:b + 1] = True
    flags["floating"] = floating
    nonfinite = ~(np.isfinite(root).all(-1) & np.isfinite(joints).all((-1, -2)))
    return {k: (f | nonfinite) for k, f in flags.items()}  # a NaN body is no body


def summarize(flags: dict, fps: float, standing_height: float | None = None) -> dict:
    """Per-frame flags -> the ``plausibility`` block (JSON-ready):
    ``{"implausible_share", "n_frames", "n_implausible", ["standing_pelvis_height_m"],
    "checks": {check: {"share", "frames", "n_ranges", "ranges": [[first, last], ...] (the first
    N_RANGES of the n_ranges runs of flagged frames, inclusive frame indices), "bound", "unit"}}}``;
    shares are fractions of the frames (0..1)."""
    any_flag = np.any([np.asarray(flags[k], bool) for k in CHECKS], axis=0)
    T = int(any_flag.shape[0])
    out = {"implausible_share": float(any_flag.mean()) if T else 0.0, "n_frames": T,
           "n_implausible": int(any_flag.sum()), "fps": float(fps)}  # fmt: skip
    if standing_height is not None:
        out["standing_pelvis_height_m"] = round(float(standing_height), 4)
    out["checks"] = {}
    for k, (_, bound, unit) in CHECKS.items():
        f = np.asarray(flags[k], bool)
        runs = _runs(f)
        out["checks"][k] = {"share": float(f.mean()) if T else 0.0, "frames": int(f.sum()), "n_ranges": len(runs),
                            "ranges": [list(r) for r in runs[:N_RANGES]], "bound": bound, "unit": unit}  # fmt: skip
    return out


def check(root, joints, fps: float, offsets) -> tuple[dict, dict]:
    """``frame_flags`` + ``summarize`` with the standing height from the body's offsets (24, 3).
    -> (flags {check: (T,) bool} and "frame" (any check), block)."""
    h = standing_pelvis_height(offsets)
    flags = frame_flags(root, joints, fps, h)
    block = summarize(flags, fps, h)
    flags["frame"] = np.any([flags[k] for k in CHECKS], axis=0)
    return flags, block


def pool(blocks) -> dict:
    """Per-sequence blocks -> the pooled block: shares over all frames, sequences with a flag.
    -> {"implausible_share", "n_frames", "n_implausible", "n_sequences", "n_sequences_flagged",
    "checks": {check: {"share", "frames"}}}."""
    blocks = list(blocks)
    n = sum(b["n_frames"] for b in blocks)
    bad = sum(b["n_implausible"] for b in blocks)
    return {"implausible_share": bad / n if n else 0.0, "n_frames": n, "n_implausible": bad,
            "n_sequences": len(blocks), "n_sequences_flagged": sum(b["n_implausible"] > 0 for b in blocks),
            "checks": {k: {"share": (sum(b["checks"][k]["frames"] for b in blocks) / n) if n else 0.0,
                           "frames": sum(b["checks"][k]["frames"] for b in blocks)} for k in CHECKS}}  # fmt: skip


def _bound_text(k: str, block: dict) -> str:
    words, bound, unit = CHECKS[k]
    if k == "root_acceleration":
        return f"{words} > {bound / G:g} g"
    if k == "pelvis_low":
        h = block.get("standing_pelvis_height_m")
        return f"{words} {bound:g} x standing height" + (f" ({bound * h:.2f} m)" if h else "")
    if k == "pelvis_high":
        return f"{words} {bound:g} m"
    if k == "floating":
        return f"{words} > {bound:g} m for > {FLIGHT_MAX_S:g} s"
    return f"{words} > {bound:g} {unit}"


def describe(block: dict) -> str:
    """One line for the console: "12.0 % of frames implausible: root speed > 12.5 m/s in frames
    40-44, 90; ..." (the first ranges of each check that flags); "" when nothing is flagged."""
    if not block["n_implausible"]:
        return ""
    parts = []
    for k in CHECKS:
        c = block["checks"][k]
        if c["frames"]:
            rs = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in c["ranges"])
            more = ", ..." if c.get("n_ranges", 0) > len(c["ranges"]) else ""
            parts.append(f"{_bound_text(k, block)} in frames {rs}{more}")
    return f"{100 * block['implausible_share']:.1f} % of frames implausible: " + "; ".join(parts)
