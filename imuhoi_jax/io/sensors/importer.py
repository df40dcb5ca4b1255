"""Vendor recordings -> one schema-1 sequence (IMU fields only) at the model's frame rate.

Steps (docs/sensors.md): parse each sensor's file (``readers``), map files to the seven sensor
slots with SENSORS.json, put the recordings on one time base (``align="clock"``: the shared
device clock, the time range all sensors cover; ``"start"``: each sensor's first sample is t = 0,
for exports whose sensors were not synced), remove gravity from raw specific force
(a = R f + g, g = (0, 0, -``gravity``) in the Z-up earth frame), rotate the vendor's Z-up earth
frame into the project's Y-up world with the proper rotation ``ZUP_TO_YUP`` (x stays, z up -> y
up, y -> -z; the heading stays arbitrary until ``imuhoi calibrate``), and resample to ``fps``:
orientations by slerp, accelerations by the mean over each output frame's interval when the
source is faster (no aliasing) and linearly otherwise. A gap longer than ``max_gap`` seconds
(default 1.5 output frames) between two valid samples is *missing*: the frames inside it hold
the last sample before the gap and are flagged in the report (``missing="nan"`` writes NaN
instead, which ``imuhoi infer --on-invalid hold`` holds and flags per frame).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from imuhoi_jax.model import body
from imuhoi_jax.io import data
from imuhoi_jax import rotations_np as rn
from imuhoi_jax.io.sensors.readers import CsvOptions, Recording, read_generic_csv, read_xsens_dot, read_xsens_mt

SENSOR_SLOTS = tuple(body.IMU_NAMES) + ("object",)
FORMATS = ("xsens-dot", "xsens-mt", "csv")
# proper rotation (det +1) from a Z-up earth frame (x east, y north, z up) to the Y-up world
ZUP_TO_YUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
_EXTENSIONS = {"xsens-dot": (".csv",), "xsens-mt": (".txt", ".csv"), "csv": (".csv", ".txt", ".tsv")}


# ----------------------------------------------------------------------------------- the map


def load_sensor_map(path_or_dict) -> dict[str, str]:
    """SENSORS.json: a flat JSON object {slot: file name | sensor id | DeviceTag} with exactly the
    slots ``body.IMU_NAMES`` + "object". -> dict; ValueError naming what is wrong."""
    m, src = data.read_json_source(path_or_dict, "sensor map", "SENSORS.json")
    if not isinstance(m, dict):
        raise ValueError(f"{src}: expected a JSON object {{slot: file}}, found {type(m).__name__}")
    missing = [s for s in SENSOR_SLOTS if s not in m]
    unknown = sorted(set(m) - set(SENSOR_SLOTS))
    if missing or unknown:
        raise ValueError(f"{src}: " + "; ".join(
            ([f"missing slots {missing}"] if missing else []) + ([f"unknown keys {unknown}"] if unknown else []))
            + f" (expected exactly {list(SENSOR_SLOTS)})")  # fmt: skip
    for k, v in m.items():
        if not isinstance(v, str) or not v.strip():
            raise ValueError(f"{src}: '{k}' maps to {v!r}, expected a file name or sensor id (a non-empty string)")
    return {k: m[k].strip() for k in SENSOR_SLOTS}


def _input_files(inputs, fmt) -> list[Path]:
    files = []
    for p in [Path(x) for x in ([inputs] if isinstance(inputs, (str, Path)) else inputs)]:
        if p.is_dir():
            files += sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in _EXTENSIONS[fmt])
        elif p.is_file():
            files.append(p)
        else:
            raise ValueError(f"{p}: no such file or folder")
    if not files:
        raise ValueError(f"{inputs}: no {'/'.join(_EXTENSIONS[fmt])} files for format {fmt}")
    return files


def _name_matches(f: Path, v: str) -> bool:
    v = v.lower()
    n, s = f.name.lower(), f.stem.lower()
    return n == v or s == v or n.startswith(v + "_") or s.endswith("_" + v)


def resolve_recordings(fmt: str, inputs, mapping: dict, csv_options: CsvOptions = CsvOptions(),
                       gravity: float = 9.81) -> dict[str, Recording]:
    """Parse the files and assign them to the slots. -> {slot: Recording}."""
    if fmt not in FORMATS:
        raise ValueError(f"format: expected one of {FORMATS}, found {fmt!r}")
    files = _input_files(inputs, fmt)
    if fmt == "csv":
        recs = {}
        for f in files:
            for sid, r in read_generic_csv(f, csv_options, gravity).items():
                if sid in recs:
                    raise ValueError(f"{f}: sensor id '{sid}' also appears in {recs[sid].source}")
                recs[sid] = r
        out = {}
        for slot, v in mapping.items():
            if v not in recs:
                raise ValueError(f"SENSORS.json: '{slot}' -> '{v}': no such sensor id in {', '.join(map(str, files))} "
                                 f"(ids: {sorted(recs)})")  # fmt: skip
            out[slot] = recs[v]
        return out
    reader = read_xsens_dot if fmt == "xsens-dot" else read_xsens_mt
    parsed: dict[Path, Recording] = {}

    def rec(f):
        if f not in parsed:
            parsed[f] = reader(f)
        return parsed[f]

    out = {}
    for slot, v in mapping.items():
        hits = [f for f in files if _name_matches(f, v)]
        if not hits:
            hits = [f for f in files if rec(f).device.lower() == v.lower()]
        if len(hits) != 1:
            what = "matches no file" if not hits else f"matches {len(hits)} files ({', '.join(h.name for h in hits)})"
            tags = sorted({rec(f).device for f in files})
            raise ValueError(f"SENSORS.json: '{slot}' -> '{v}' {what} among {[f.name for f in files]} "
                             f"(device tags/ids: {tags})")  # fmt: skip
        out[slot] = rec(hits[0])
    return out


# ----------------------------------------------------------------------------------- signals


def to_world(rec: Recording, gravity: float = 9.81):
    """A recording's samples in the project's Y-up world, gravity removed.
    -> (rot (N, 3, 3) sensor-to-world, acc (N, 3) free acceleration, m/s²)."""
    up = np.array([0.0, 0.0, 1.0]) if rec.up == "z" else np.array([0.0, 1.0, 0.0])
    acc = rec.acc
    if rec.acc_kind == "raw":  # specific force f = R^T (a - g): a = R f + g, g = -gravity * up
        acc = np.einsum("nij,nj->ni", rec.rot, rec.acc) - gravity * up
    if rec.up == "z":
        return ZUP_TO_YUP @ rec.rot, acc @ ZUP_TO_YUP.T
    return rec.rot, acc


def resample(t, rot, acc, grid, fps: float, max_gap: float):
    """Resample one sensor onto ``grid``. t (N,) increasing s; rot (N, 3, 3); acc (N, 3);
    grid (K,) within [t[0], t[-1]]. -> (rot (K, 3, 3), acc (K, 3), held (K,) bool)."""
    t, grid = np.asarray(t, np.float64), np.asarray(grid, np.float64)
    q = rn.matrix_to_quat(rot)
    i = np.clip(np.searchsorted(t, grid, "right") - 1, 0, len(t) - 2)
    j = i + 1
    gap = t[j] - t[i]
    eps = 1e-9
    on_sample = (np.abs(grid - t[i]) < eps) | (np.abs(grid - t[j]) < eps)
    held = (gap > max_gap + eps) & ~on_sample
    alpha = np.where(held, 0.0, np.clip((grid - t[i]) / gap, 0.0, 1.0))
    q_out = rn.slerp(q[i], q[j], alpha)
    a_out = acc[i] + alpha[:, None] * (acc[j] - acc[i])
    rate = (len(t) - 1) / max(t[-1] - t[0], 1e-12)
    if rate > 1.5 * fps:  # faster source: the mean over the frame's interval (a box anti-alias filter)
        h = 0.5 / fps
        lo, hi = np.maximum(grid - h, t[0]), np.minimum(grid + h, t[-1])
        a_out = (_integral(t, acc, hi) - _integral(t, acc, lo)) / np.maximum(hi - lo, 1e-12)[:, None]
    a_out = np.where(held[:, None], acc[i], a_out)
    return rn.quat_to_matrix(q_out), a_out, held


def _integral(t, a, x):
    """The integral of the piecewise-linear interpolant of a (N, 3) over [t[0], x], x (K,) in [t[0], t[-1]]."""
    seg = 0.5 * (a[1:] + a[:-1]) * np.diff(t)[:, None]
    C = np.concatenate([np.zeros((1, a.shape[1])), np.cumsum(seg, 0)], 0)
    i = np.clip(np.searchsorted(t, x, "right") - 1, 0, len(t) - 2)
    u = (x - t[i])[:, None]
    ax = a[i] + u * (a[i + 1] - a[i]) / (t[i + 1] - t[i])[:, None]
    return C[i] + 0.5 * u * (a[i] + ax)


def _runs(flags):
    """Boolean (K,) -> [[start, stop), ...] frame ranges where True."""
    f = np.concatenate([[False], np.asarray(flags, bool), [False]])
    d = np.flatnonzero(np.diff(f.astype(np.int8)))
    return [[int(a), int(b)] for a, b in zip(d[::2], d[1::2])]


FRAME_TOL = 0.05  # of a frame: the timestamps' rounding the frame count tolerates


def import_imu(fmt: str, inputs, sensor_map, fps: float = 30.0, align: str = "auto", max_gap: float | None = None,
               gravity: float = 9.81, missing: str = "hold", csv_options: CsvOptions = CsvOptions(),
               name: str = ""):  # fmt: skip
    """Read a recording of seven sensors -> (``data.Sequence`` with the four IMU arrays at
    ``fps``, report dict). See the module docstring; ``sensor_map``: path or dict (SENSORS.json);
    align: "auto" (the device clock when every file says its clock is synced, else "start") |
    "clock" | "start"; missing: "hold" | "nan"."""
    if not (isinstance(fps, (int, float)) and np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps: expected a positive number, found {fps!r}")
    if align not in ("auto", "clock", "start"):
        raise ValueError(f"align: expected auto, clock or start, found {align!r}")
    if missing not in ("hold", "nan"):
        raise ValueError(f"missing: expected hold or nan, found {missing!r}")
    mapping = load_sensor_map(sensor_map)
    recs = resolve_recordings(fmt, inputs, mapping, csv_options, gravity)
    if align == "auto":
        align = "clock" if all(r.synced for r in recs.values()) else "start"
    times = {s: (r.time_s - r.time_s[0] if align == "start" else r.time_s) for s, r in recs.items()}
    t0 = max(t[0] for t in times.values())
    t1 = min(t[-1] for t in times.values())
    if t1 <= t0:
        spans = {s: [round(float(t[0]), 3), round(float(t[-1]), 3)] for s, t in times.items()}
        raise ValueError(f"the recordings do not overlap in time on the device clock (spans in s: {spans}); "
                         "if the sensors were not synced, use --align start")  # fmt: skip
    # frames on the common range; a last frame short of the range's end by less than FRAME_TOL of a
    # frame still counts (timestamps written in whole ms: 176 samples at 30 Hz end at 5.833 s, not
    # 5.8333) and takes the last sample
    K = int(np.floor((t1 - t0) * fps + FRAME_TOL)) + 1
    if K < 2:
        raise ValueError(f"the common time range is {t1 - t0:.3f} s: less than 2 frames at {fps} fps")
    grid = t0 + np.arange(K) / fps
    gap = (1.5 / fps) if max_gap is None else float(max_gap)
    ori, acc, held = {}, {}, {}
    report = {"format": fmt, "fps": float(fps), "n_frames": K, "duration_s": (K - 1) / fps, "align": align,
              "t0_device_s": float(t0), "gravity": gravity, "max_gap_s": gap, "missing": missing, "sensors": {}}
    uses = {}
    for s in SENSOR_SLOTS:
        r = recs[s]
        uses.setdefault(r.source, []).append(s)
        R, a = to_world(r, gravity)
        ori[s], acc[s], held[s] = resample(times[s], R, a, grid, fps, gap)
        report["sensors"][s] = {
            "file": r.source, "device": r.device, "rate_hz": r.rate_hz, "acc_kind": r.acc_kind,
            "orientation": r.info.get("orientation_columns"), "time_column": r.info.get("time_column"),
            "n_rows": r.info.get("n_rows"), "n_valid": int(len(r.time_s)),
            "dropped": {k[8:]: v for k, v in r.info.items() if k.startswith("dropped_") and v},
            "truncated_last_row": r.info.get("truncated_last_row", 0), "clock_wraps": r.info.get("clock_wraps", 0),
            "missing_source_samples": r.info.get("missing_samples", 0),
            "trimmed_s": [float(t0 - times[s][0]), float(times[s][-1] - t1)],
            "held_frames": int(held[s].sum()), "held_ranges": _runs(held[s])[:50],
        }  # fmt: skip
    shared = {f: s for f, s in uses.items() if len(s) > 1}
    if shared:
        report["shared_files"] = shared
        warnings.warn(f"one file feeds several slots: {shared}", stacklevel=2)
    stack = lambda d: np.stack([d[s] for s in SENSOR_SLOTS], 1)  # (K, 7, ...)
    O, A, H = stack(ori), stack(acc), stack(held)
    if missing == "nan":
        O = np.where(H[..., None, None], np.nan, O)
        A = np.where(H[..., None], np.nan, A)
    report["held_frames_any"] = int(H.any(1).sum())
    arrays = {"fps": float(fps), "imu_acc": A[:, :6], "imu_ori": O[:, :6], "obj_imu_acc": A[:, 6],
              "obj_imu_ori": O[:, 6], "name": name, "dataset": f"import:{fmt}"}  # fmt: skip
    seq = data.sequence_from_arrays(arrays, source=f"import-imu ({fmt})", allow_nan=missing == "nan")
    return seq, report
