"""Parsers of vendor IMU exports -> ``Recording`` (one sensor, its own clock, vendor earth frame).

Layouts (checked against real files, see docs/sensors.md):

- Movella/Xsens DOT app CSV (``read_xsens_dot``): an optional ``sep=,`` line, ``Key:,value``
  header lines (DeviceTag, OutputRate, SyncStatus, ...), a copyright line, a blank line, then the
  column header ``PacketCounter,SampleTimeFine,...`` and one row per sample.
- Xsens MT Manager text export (``read_xsens_mt``): ``// Key: value`` comment lines, then a
  tab-separated column header and rows; CRLF line ends; empty cells where a field was not logged
  (``SampleTimeFine`` is often empty: the packet counter and the update rate give the time).
- The generic CSV of this project (``read_generic_csv``): one row per time and sensor.

Columns are found by name (case-insensitive), in every variant the vendors write:
orientation ``Quat_W..Quat_Z`` / ``Quat_q0..Quat_q3`` (w first), ``Mat[i][j]`` (row i, column j,
any column order) or ``Euler_X..Euler_Z`` / ``Roll, Pitch, Yaw`` (degrees, Xsens convention
R = R_Z(yaw) R_Y(pitch) R_X(roll)); acceleration ``FreeAcc_X..Z`` / ``FreeAcc_E, _N, _U``
(earth frame, gravity removed) or ``Acc_X..Z`` (sensor-frame specific force, gravity included).
All rotate sensor to the vendor's earth frame, which is Z-up (ENU for Xsens).

Time: ``SampleTimeFine`` (µs, uint32, wraps every 71.6 min) when present, else ``PacketCounter``
(uint16, wraps at 65536) divided by the rate. Wraps are unwrapped; a repeated or backwards
timestamp that is not a wrap is dropped and counted. A sample with an unparseable, non-finite
or implausible value (|acc| > ``MAX_ACC``, a quaternion far from unit norm, a matrix that is not
a rotation, an all-zero raw acceleration such as the DOT's first offline sample) is dropped and
counted; the importer then sees a gap and holds-and-flags. Anything that makes the whole file
unusable is a ``ValueError`` naming the file (and line).
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np

from imuhoi_jax import rotations_np as rn

MAX_ACC = 2000.0  # m/s²: beyond any MEMS accelerometer range (DOT/MTw: 16 g = 157 m/s²)
QUAT_NORM_TOL = 0.1
ROT_TOL = 0.02
# time column -> (wrap modulus, seconds per tick; None = 1 / rate)
TIME_MODULI = {"SampleTimeFine": (2**32, 1e-6), "PacketCounter": (2**16, None), "time": (2**62, 1e-6)}


@dataclasses.dataclass
class Recording:
    """One sensor's samples after parsing and cleaning (N valid samples, time-sorted).

    time_s (N,) float64 seconds on the device clock (unwrapped); rot (N, 3, 3) float64
    sensor-to-earth; acc (N, 3) float64 m/s²: earth frame with gravity removed when
    ``acc_kind == "free"``, sensor-frame specific force when ``"raw"``; ``up`` the earth frame's
    up axis ("z": vendor ENU-like, "y": already the project's world); rate_hz nominal rate;
    synced: the clock is shared with the other sensors of the recording; device: tag / id;
    info: counts of what was dropped and why, and the header.
    """

    source: str
    device: str
    time_s: np.ndarray
    rot: np.ndarray
    acc: np.ndarray
    acc_kind: str
    up: str
    rate_hz: float
    synced: bool
    info: dict


# ----------------------------------------------------------------------------------- text


def _read_lines(path) -> list[str]:
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    data = path.read_bytes()
    if b"\0" in data:
        raise ValueError(f"{path}: binary data (NUL bytes), expected a text export")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")  # the copyright sign of some exports
    return text.splitlines()


def _float(cell: str) -> float:
    cell = cell.strip()
    return float(cell) if cell else math.nan


def _find(cols_lower, names):
    """Indices of ``names`` (all present, case-insensitive) or None."""
    try:
        return [cols_lower.index(n.lower()) for n in names]
    except ValueError:
        return None


_ORI_VARIANTS = (
    ("quat", ("Quat_W", "Quat_X", "Quat_Y", "Quat_Z")),
    ("quat", ("Quat_q0", "Quat_q1", "Quat_q2", "Quat_q3")),
    ("mat", tuple(f"Mat[{i}][{j}]" for i in (1, 2, 3) for j in (1, 2, 3))),  # row-major target
    ("euler", ("Euler_X", "Euler_Y", "Euler_Z")),
    ("euler", ("Roll", "Pitch", "Yaw")),
)
_ACC_VARIANTS = (
    ("free", ("FreeAcc_X", "FreeAcc_Y", "FreeAcc_Z")),
    ("free", ("FreeAcc_E", "FreeAcc_N", "FreeAcc_U")),
    ("raw", ("Acc_X", "Acc_Y", "Acc_Z")),
)


def _pick(cols, variants, what, src):
    low = [c.strip().lower() for c in cols]
    for kind, names in variants:
        idx = _find(low, names)
        if idx is not None:
            return kind, idx
    found = ", ".join(c.strip() for c in cols)
    want = " or ".join("/".join(n[:1] + ("...",)) for _, n in variants)
    raise ValueError(f"{src}: no {what} columns (expected {want}); the header has: {found}")


def _parse_rows(lines, start, delim, ncols, src):
    """Rows -> (n, ncols) float array (NaN for empty / bad cells), the 1-based line numbers, and
    counts. A short last row (a truncated file) is dropped; a short row elsewhere is an error."""
    rows, line_no, bad_cells = [], [], 0
    body = [(i, ln) for i, ln in enumerate(lines[start:], start + 1) if ln.strip()]
    truncated = 0
    for n, (i, ln) in enumerate(body):
        cells = ln.split(delim)
        if len(cells) < ncols:
            if n == len(body) - 1:
                truncated = 1
                continue
            raise ValueError(f"{src}:{i}: {len(cells)} fields, expected {ncols} as in the column header")
        vals = []
        for c in cells[:ncols]:
            try:
                vals.append(_float(c))
            except ValueError:
                vals.append(math.nan)
                bad_cells += 1
        rows.append(vals)
        line_no.append(i)
    if not rows:
        raise ValueError(f"{src}: no data rows after the column header (line {start})")
    return np.asarray(rows, np.float64), np.asarray(line_no), {"truncated_last_row": truncated, "bad_cells": bad_cells}


def unwrap_ticks(raw, modulus: int, max_jump: float):
    """Unwrap a wrapping counter / clock. raw (N,) float (NaN = unknown) -> (unwrapped (N,),
    keep (N,) bool, n_wraps). A decrease d is a wrap when d + modulus lies in [1, max_jump];
    any other non-increase (a repeated or out-of-order sample) and NaN is not kept."""
    raw = np.asarray(raw, np.float64)
    out = np.full(raw.shape, np.nan)
    keep = np.zeros(raw.shape, bool)
    offset, last, wraps = 0.0, None, 0
    for n, v in enumerate(raw):
        if not np.isfinite(v):
            continue
        if last is not None:
            d = v + offset - last
            if d <= 0:
                if 1 <= d + modulus <= max_jump:
                    offset += modulus
                    wraps += 1
                else:
                    continue
        out[n] = v + offset
        last = out[n]
        keep[n] = True
    return out, keep, wraps


def _orientations(kind, vals):
    """(n, k) columns -> (rot (n, 3, 3), ok (n,) bool)."""
    finite = np.isfinite(vals).all(-1) & (np.abs(vals) < 1e6).all(-1)  # no overflow in the checks below
    v = np.where(finite[:, None], vals, 0.0)
    if kind == "quat":
        norm = np.linalg.norm(v, axis=-1)
        ok = finite & (np.abs(norm - 1.0) < QUAT_NORM_TOL)
        v = np.where(ok[:, None], v, np.array([1.0, 0, 0, 0]))
        return rn.quat_to_matrix(v), ok
    if kind == "mat":
        R = v.reshape(-1, 3, 3)
        ok = finite & (rn.orthonormality_error(R) < ROT_TOL) & (np.linalg.det(R) > 0)
        R = np.where(ok[:, None, None], R, np.eye(3))
        return rn.orthonormalize(R), ok
    ok = finite & (np.abs(v) <= 360.0).all(-1)
    v = np.where(ok[:, None], v, 0.0)
    # Xsens Euler (x = roll, y = pitch, z = yaw): R = R_Z(yaw) R_Y(pitch) R_X(roll)
    return rn.euler_to_matrix(np.radians(v[:, ::-1]), "ZYX"), ok


def _clean(src, device, t_raw, rot, rot_ok, acc, acc_kind, rate, synced, info, time_col, up="z"):
    """Drop invalid samples, unwrap and sort time -> ``Recording``."""
    acc_ok = np.isfinite(acc).all(-1) & (np.abs(np.where(np.isfinite(acc), acc, 0.0)) <= MAX_ACC).all(-1)
    acc_ok &= np.linalg.norm(np.where(acc_ok[:, None], acc, 0.0), axis=-1) <= MAX_ACC
    zero_raw = (acc_kind == "raw") & np.all(acc == 0.0, -1)
    valid = rot_ok & acc_ok & ~zero_raw
    info.update(n_rows=int(len(valid)), dropped_bad_orientation=int((~rot_ok).sum()),
                dropped_bad_acceleration=int((rot_ok & ~acc_ok).sum()),
                dropped_zero_raw_acceleration=int((rot_ok & acc_ok & zero_raw).sum()))  # fmt: skip
    t_in = np.where(valid, t_raw, np.nan)
    modulus, scale = TIME_MODULI[time_col]
    scale = scale if scale is not None else 1.0 / rate
    max_jump = 10.0 / scale  # a wrap with at most 10 s missing
    ticks, keep, wraps = unwrap_ticks(t_in, modulus, max_jump)
    info.update(time_column=time_col, clock_wraps=wraps, dropped_repeated_or_backwards=int((valid & ~keep).sum()))
    if keep.sum() < 2:
        raise ValueError(f"{src}: fewer than 2 valid samples ({int(keep.sum())} of {len(valid)} rows); "
                         f"dropped: {_dropped_summary(info)}")  # fmt: skip
    t = ticks[keep] * scale  # seconds on the device clock
    dt = np.diff(t)
    info["median_dt_s"] = float(np.median(dt))
    info["missing_samples"] = int(np.maximum(np.round(dt * rate) - 1, 0).sum()) if rate else 0
    return Recording(source=str(src), device=device, time_s=t, rot=rot[keep], acc=acc[keep], acc_kind=acc_kind,
                     up=up, rate_hz=float(rate), synced=synced, info=info)  # fmt: skip


def _dropped_summary(info):
    keys = [k for k in info if k.startswith("dropped_") and info[k]]
    return ", ".join(f"{k[8:].replace('_', ' ')}: {info[k]}" for k in keys) or "none"


def _rate_from(text):
    m = re.search(r"([0-9]+(?:\.[0-9]+)?)\s*hz", text or "", re.I)
    return float(m.group(1)) if m else None


# ----------------------------------------------------------------------------------- Xsens


def _read_xsens(path, fmt):
    src = str(path)
    lines = _read_lines(path)
    header, col_line = {}, None
    for i, ln in enumerate(lines):
        s = ln.strip()
        cells = [c.strip() for c in re.split(r"[,\t;]", s)]
        if cells and cells[0].lower() == "packetcounter" or "sampletimefine" in s.lower():
            col_line = i
            break
        if s.startswith("//"):
            s = s[2:].strip()
        if ":" in s:
            k, v = s.split(":", 1)
            header[k.strip()] = v.strip().lstrip(",").strip()
    if col_line is None:
        raise ValueError(f"{src}: no column header line (a line starting with PacketCounter or holding "
                         f"SampleTimeFine); is this an Xsens {'DOT' if fmt == 'xsens-dot' else 'MT Manager'} export?")  # fmt: skip
    s = lines[col_line]
    delim = "\t" if "\t" in s else (";" if s.count(";") > s.count(",") else ",")
    looks_mt = delim == "\t" or any(ln.lstrip().startswith("//") for ln in lines[:col_line])
    looks_dot = "DeviceTag" in header or any(ln.strip().lower().startswith("sep=") for ln in lines[:col_line])
    if fmt == "xsens-mt" and looks_dot and not looks_mt:
        raise ValueError(f"{src}: this is an Xsens DOT export (DeviceTag / sep= header), not MT Manager text: "
                         "use --format xsens-dot")  # fmt: skip
    if fmt == "xsens-dot" and looks_mt and not looks_dot:
        raise ValueError(f"{src}: this is an MT Manager text export (// header, tab-separated), not a DOT CSV: "
                         "use --format xsens-mt")  # fmt: skip
    cols = [c.strip() for c in s.split(delim)]
    while cols and cols[-1] == "":
        cols.pop()
    vals, _, counts = _parse_rows(lines, col_line + 1, delim, len(cols), src)
    low = [c.lower() for c in cols]
    ori_kind, oi = _pick(cols, _ORI_VARIANTS, "orientation", src)
    acc_kind, ai = _pick(cols, _ACC_VARIANTS, "acceleration", src)
    rot, rot_ok = _orientations(ori_kind, vals[:, oi])
    acc = vals[:, ai]
    rate = _rate_from(header.get("OutputRate") or header.get("Update Rate"))
    stf = _find(low, ["SampleTimeFine"])
    pc = _find(low, ["PacketCounter"])
    if stf is not None and np.isfinite(vals[:, stf[0]]).sum() >= 2:
        time_col, t_raw = "SampleTimeFine", vals[:, stf[0]]
    elif pc is not None:
        time_col, t_raw = "PacketCounter", vals[:, pc[0]]
        if rate is None:
            raise ValueError(f"{src}: no SampleTimeFine values and no rate in the header (OutputRate / Update "
                             "Rate): the packet counter alone does not give the time")  # fmt: skip
    else:
        raise ValueError(f"{src}: neither SampleTimeFine nor PacketCounter has values")
    if rate is None:
        dt = np.diff(t_raw[np.isfinite(t_raw)]) * 1e-6
        dt = dt[dt > 0]
        if not len(dt):
            raise ValueError(f"{src}: cannot tell the sample rate (no header rate, no increasing SampleTimeFine)")
        rate = 1.0 / float(np.median(dt))
    if fmt == "xsens-dot":
        device = header.get("DeviceTag") or Path(src).stem
        synced = header.get("SyncStatus", "").lower() == "synced"
    else:
        m = re.search(r"([0-9A-F]{8})$", Path(src).stem, re.I)
        device = m.group(1) if m else Path(src).stem
        synced = True  # one MT Manager session: the Awinda master's clock
    info = {"format": fmt, "header": header, "orientation_columns": ori_kind, **counts}
    return _clean(src, device, t_raw, rot, rot_ok, acc, acc_kind, rate, synced, info, time_col)


def read_xsens_dot(path) -> Recording:
    """A Movella/Xsens DOT app CSV export (quaternion or Euler, free or raw acceleration)."""
    return _read_xsens(path, "xsens-dot")


def read_xsens_mt(path) -> Recording:
    """An Xsens MT Manager text export (e.g. MTw Awinda; rotation matrix, quaternion or Euler)."""
    return _read_xsens(path, "xsens-mt")


# ----------------------------------------------------------------------------------- generic CSV

CSV_TIME_COLUMNS = {"time": 1.0, "time_s": 1.0, "time_ms": 1e-3, "time_us": 1e-6}
CSV_QUAT = ("qw", "qx", "qy", "qz")
CSV_MAT = tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
CSV_ACC = ("ax", "ay", "az")


@dataclasses.dataclass(frozen=True)
class CsvOptions:
    """How to read the generic CSV (docs/sensors.md). acc: "free" (world/earth frame, gravity
    removed) | "raw" (sensor-frame specific force); acc_unit: "m/s2" | "g"; up: "z" (a Z-up earth
    frame such as ENU) | "y" (already the project's Y-up world); quat_order: "wxyz" | "xyzw" for
    columns q0..q3 (named columns qw, qx, qy, qz need none); rate_hz: nominal rate (None: from
    the median time step); synced: the timestamps of all sensors share one clock."""

    acc: str = "free"
    acc_unit: str = "m/s2"
    up: str = "z"
    quat_order: str | None = None
    rate_hz: float | None = None
    synced: bool = True

    def __post_init__(self):
        for name, allowed in (("acc", ("free", "raw")), ("acc_unit", ("m/s2", "g")), ("up", ("z", "y")),
                              ("quat_order", (None, "wxyz", "xyzw"))):  # fmt: skip
            if getattr(self, name) not in allowed:
                raise ValueError(f"csv option {name}: expected one of {allowed}, found {getattr(self, name)!r}")


def read_generic_csv(path, options: CsvOptions = CsvOptions(), gravity: float = 9.81) -> dict[str, Recording]:
    """The generic CSV: a header row, then one row per time and sensor -> {sensor id: Recording}.

    Columns (by name, any order, case-insensitive): ``time`` (s; or ``time_s``, ``time_ms``,
    ``time_us``), ``sensor`` (the id SENSORS.json refers to), the orientation as ``qw, qx, qy,
    qz``, or ``q0..q3`` in ``options.quat_order``, or the matrix ``r11 .. r33`` (row i, column j),
    sensor-to-earth; and ``ax, ay, az``. Lines starting with ``#`` are comments.
    """
    src = str(path)
    lines = [ln for ln in _read_lines(path)]
    start = next((i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")), None)
    if start is None:
        raise ValueError(f"{src}: empty file (expected a header row: time,sensor,qw,qx,qy,qz,ax,ay,az)")
    delim = "\t" if "\t" in lines[start] else ("," if "," in lines[start] else ";")
    cols = [c.strip().lower() for c in lines[start].split(delim)]
    tcol = next((c for c in cols if c in CSV_TIME_COLUMNS), None)
    if tcol is None or "sensor" not in cols:
        raise ValueError(f"{src}:{start + 1}: the header needs a time column ({', '.join(CSV_TIME_COLUMNS)}) "
                         f"and a 'sensor' column; found {cols}")  # fmt: skip
    qi = _find(cols, CSV_QUAT)
    if qi is None and _find(cols, ("q0", "q1", "q2", "q3")) is not None:
        if options.quat_order is None:
            raise ValueError(f"{src}: columns q0..q3 need the quaternion order (CLI: --quat-order wxyz|xyzw)")
        q = _find(cols, ("q0", "q1", "q2", "q3"))
        qi = q if options.quat_order == "wxyz" else [q[3], q[0], q[1], q[2]]
    ori_kind, oi = ("quat", qi) if qi is not None else ("mat", _find(cols, CSV_MAT))
    if oi is None:
        raise ValueError(f"{src}:{start + 1}: no orientation columns (qw,qx,qy,qz | q0..q3 | r11..r33); found {cols}")
    ai = _find(cols, CSV_ACC)
    if ai is None:
        raise ValueError(f"{src}:{start + 1}: no acceleration columns ax, ay, az; found {cols}")
    si, ti = cols.index("sensor"), cols.index(tcol)
    ids, rows = [], []
    for i, ln in enumerate(lines[start + 1:], start + 2):
        if not ln.strip() or ln.lstrip().startswith("#"):
            continue
        cells = ln.split(delim)
        if len(cells) < len(cols):
            if i == len(lines):  # a truncated last line
                continue
            raise ValueError(f"{src}:{i}: {len(cells)} fields, expected {len(cols)} as in the header")
        sid = cells[si].strip()
        if not sid:
            raise ValueError(f"{src}:{i}: empty sensor id")
        v = []
        for c in cells[: len(cols)]:
            try:
                v.append(_float(c))
            except ValueError:
                v.append(math.nan)
        ids.append(sid)
        rows.append(v)
    if not rows:
        raise ValueError(f"{src}: no data rows after the header")
    vals = np.asarray(rows, np.float64)
    ids = np.asarray(ids)
    scale = CSV_TIME_COLUMNS[tcol]
    unit = gravity if options.acc_unit == "g" else 1.0
    out = {}
    for sid in dict.fromkeys(ids.tolist()):
        sel = vals[ids == sid]
        t = sel[:, ti] * scale
        order = np.argsort(np.where(np.isfinite(t), t, np.inf), kind="stable")
        sel, t = sel[order], t[order]
        rot, rot_ok = _orientations(ori_kind, sel[:, oi])
        acc = sel[:, ai] * unit
        rate = options.rate_hz
        if rate is None:
            dt = np.diff(t[np.isfinite(t)])
            dt = dt[dt > 0]
            if not len(dt):
                raise ValueError(f"{src}: sensor '{sid}' has no increasing timestamps")
            rate = 1.0 / float(np.median(dt))
        info = {"format": "csv", "orientation_columns": ori_kind}
        ticks = np.round(t / 1e-6)  # µs ticks; the time column never wraps
        out[sid] = _clean(f"{src} (sensor {sid})", sid, ticks, rot, rot_ok, acc, options.acc, rate, options.synced,
                          info, "time", up=options.up)  # fmt: skip
    return out
