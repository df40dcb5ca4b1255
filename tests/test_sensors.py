"""Vendor IMU readers and the importer (issue 14 item 1), on files cut from real exports
(tests/fixtures/imu_exports, see its LICENSE) and on files written here in the same layouts.
References: scipy's Rotation for quaternions / Euler / matrices, the raw columns re-parsed with
plain string splitting, synthetic sequences for round trips."""

from __future__ import annotations

import json
import types
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from imuhoi_jax.io import data, sensors
from imuhoi_jax.motion import dataset
from imuhoi_jax import rotations_np as rn
from imuhoi_jax.io.sensors import readers

FIX = Path(__file__).parent / "fixtures" / "imu_exports"
DOT_RT = FIX / "xsens-dot-realtime"
DOT_OFF = FIX / "xsens-dot-offline"
MTW = FIX / "xsens-mtw-opensense"
M = sensors.ZUP_TO_YUP
SLOTS = sensors.SENSOR_SLOTS
DOT_MAP = {"pelvis": "Pelvis", "left_lower_leg": "LTibia", "right_lower_leg": "RTibia", "head": "RFemur",
           "left_forearm": "LFemur", "right_forearm": "RFemur", "object": "Pelvis"}  # fmt: skip


def _table(path, delim):
    """Header and rows of an export, by plain splitting (the test's own reader)."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    h = next(i for i, ln in enumerate(lines) if ln.startswith("PacketCounter"))
    cols = lines[h].split(delim)
    rows = [ln.split(delim) for ln in lines[h + 1 :] if ln.strip()]
    return cols, rows


def _col(cols, rows, name):
    i = cols.index(name)
    return np.array([float(r[i]) if r[i].strip() else np.nan for r in rows])


def test_rotation_helpers_against_scipy():
    rng = np.random.default_rng(0)
    R = Rotation.random(200, random_state=1)
    q = R.as_quat(scalar_first=True)
    np.testing.assert_allclose(rn.quat_to_matrix(q), R.as_matrix(), atol=1e-12)
    q2 = rn.matrix_to_quat(R.as_matrix())
    np.testing.assert_allclose(np.abs(np.sum(q2 * q, -1)), 1.0, atol=1e-12)
    for order in ("ZYX", "XYZ", "ZXY", "YXZ"):
        ang = rn.matrix_to_euler(R.as_matrix(), order)
        np.testing.assert_allclose(ang, R.as_euler(order, degrees=False), atol=1e-9)
        np.testing.assert_allclose(rn.euler_to_matrix(ang, order), R.as_matrix(), atol=1e-12)
    lock = Rotation.from_euler("ZYX", [[0.3, np.pi / 2, 0.2], [1.0, -np.pi / 2, -0.4]]).as_matrix()
    np.testing.assert_allclose(rn.euler_to_matrix(rn.matrix_to_euler(lock, "ZYX"), "ZYX"), lock, atol=1e-9)
    a = rng.random(200)
    ref = [Rotation.from_quat(np.stack([q[n], q[(n + 1) % 200]]), scalar_first=True) for n in range(200)]
    from scipy.spatial.transform import Slerp

    want = np.stack([Slerp([0, 1], r)(a[n]).as_matrix() for n, r in enumerate(ref)])
    got = rn.quat_to_matrix(rn.slerp(q, np.roll(q, -1, 0), a))
    np.testing.assert_allclose(got, want, atol=1e-9)
    yaw = rng.uniform(-3, 3, 50)
    S = Rotation.from_rotvec(np.c_[rng.normal(size=50), np.zeros(50), rng.normal(size=50)] * 0.4).as_matrix()
    np.testing.assert_allclose(rn.yaw_of(rn.axis_rotation("Y", yaw) @ S), yaw, atol=1e-9)
    assert np.linalg.det(M) == pytest.approx(1.0) and np.allclose(M @ M.T, np.eye(3))
    np.testing.assert_allclose(M @ [0, 0, 1], [0, 1, 0])  # ENU up -> world up


# ----------------------------------------------------------------------------------- real files


@pytest.mark.filterwarnings("ignore:one file feeds several slots")
def test_dot_realtime_quaternion_free_acc():
    seq, rep = sensors.import_imu("xsens-dot", DOT_RT, DOT_MAP)
    assert rep["align"] == "clock" and seq.fps == 30.0
    cols, rows = _table(DOT_RT / "Pelvis_20210820_202113_836.csv", ",")
    t = _col(cols, rows, "SampleTimeFine") * 1e-6
    q = np.stack([_col(cols, rows, c) for c in ("Quat_W", "Quat_X", "Quat_Y", "Quat_Z")], -1)
    fa = np.stack([_col(cols, rows, f"FreeAcc_{c}") for c in "XYZ"], -1)
    grid = rep["t0_device_s"] + np.arange(seq.n_frames) / 30.0
    for k in (0, 5, 20, 40):
        n = int(np.argmin(np.abs(t - grid[k])))  # the 60 Hz sample under this 30 Hz frame (within 1 µs)
        assert abs(t[n] - grid[k]) < 1e-4
        Rw = M @ Rotation.from_quat(q[n], scalar_first=True).as_matrix()
        np.testing.assert_allclose(seq.imu_ori[k, 0], Rw, atol=2e-4)
        if n > 0:  # mean of the linear interpolant over ±1 sample: (a[n-1] + 2 a[n] + a[n+1]) / 4
            np.testing.assert_allclose(seq.imu_acc[k, 0], M @ (fa[n - 1] + 2 * fa[n] + fa[n + 1]) / 4, atol=2e-3)
    # LFemur drops packets: exactly the frames inside a gap longer than 1.5 output frames are held
    cols, rows = _table(DOT_RT / "LFemur_20210820_202113_831.csv", ",")
    tl = _col(cols, rows, "SampleTimeFine") * 1e-6
    want = [any(tl[n] < g - 1e-9 and tl[n + 1] > g + 1e-9 and tl[n + 1] - tl[n] > 0.05 for n in range(len(tl) - 1))
            for g in grid]  # fmt: skip
    got = np.zeros(seq.n_frames, bool)
    for a, b in rep["sensors"]["left_forearm"]["held_ranges"]:
        got[a:b] = True
    assert want == got.tolist() and got.any()
    # a held frame repeats the sample before the gap
    k = int(np.flatnonzero(got)[0])
    n = int(np.searchsorted(tl, grid[k]) - 1)
    ql = np.stack([_col(cols, rows, c) for c in ("Quat_W", "Quat_X", "Quat_Y", "Quat_Z")], -1)
    np.testing.assert_allclose(seq.imu_ori[k, 4], M @ Rotation.from_quat(ql[n], scalar_first=True).as_matrix(), atol=1e-5)
    assert rep["sensors"]["left_forearm"]["missing_source_samples"] > 0


def test_dot_offline_euler_raw_acc_gravity_removed():
    m = {s: "bei" for s in SLOTS} | {"head": "yao", "object": "yao"}
    with pytest.warns(UserWarning, match="several slots"):
        seq, rep = sensors.import_imu("xsens-dot", DOT_OFF, m)
    assert rep["align"] == "start"  # no SyncStatus in the offline export: the device clocks differ
    r = rep["sensors"]["pelvis"]
    assert r["dropped"] == {"zero_raw_acceleration": 1} and r["acc_kind"] == "raw"
    cols, rows = _table(DOT_OFF / "bei_D4CA6EF17860_20210830_170505.csv", ",")
    eul = np.stack([_col(cols, rows, f"Euler_{c}") for c in "XYZ"], -1)[1:]
    f = np.stack([_col(cols, rows, f"Acc_{c}") for c in "XYZ"], -1)[1:]
    R = Rotation.from_euler("ZYX", eul[:, ::-1], degrees=True).as_matrix()  # Xsens: yaw, pitch, roll
    np.testing.assert_allclose(seq.imu_ori[0, 0], M @ R[0], atol=1e-5)
    # the sensor lies still: free acceleration = R f + g, with |f| = 9.64 (the DOT's own gravity scale)
    a = seq.imu_acc[:, 0]
    want_y = np.mean(np.linalg.norm(f, axis=1)) - 9.81
    assert abs(a[:, 1].mean() - want_y) < 0.01 and np.abs(a[:, [0, 2]].mean(0)).max() < 0.1  # 0.6° accelerometer-to-filter tilt
    with pytest.raises(ValueError, match="do not overlap in time.*--align start"):
        sensors.import_imu("xsens-dot", DOT_OFF, m, align="clock")


def test_mtw_matrix_columns_and_packet_counter_time():
    files = sorted(MTW.iterdir())
    ids = [f.stem.split("_")[-1] for f in files]
    m = dict(zip(SLOTS, (ids * 3)[:7]))
    with pytest.warns(UserWarning):
        seq, rep = sensors.import_imu("xsens-mt", MTW, m)
    r = rep["sensors"]["pelvis"]
    assert r["time_column"] == "PacketCounter" and r["rate_hz"] == 100.0 and r["orientation"] == "mat"
    assert seq.n_frames == 60  # 200 samples at 100 Hz = 1.99 s -> 60 frames at 30 fps
    cols, rows = _table(files[0], "\t")
    Mat = np.stack([_col(cols, rows, f"Mat[{i}][{j}]") for i in (1, 2, 3) for j in (1, 2, 3)], -1).reshape(-1, 3, 3)
    f = np.stack([_col(cols, rows, f"Acc_{c}") for c in "XYZ"], -1)
    np.testing.assert_allclose(seq.imu_ori[0, 0], M @ Mat[0], atol=1e-5)
    # Mat rotates sensor to earth: the specific force maps to +9.8 up, free acceleration ~ 0
    np.testing.assert_allclose(np.einsum("nij,nj->ni", Mat, f).mean(0), [0, 0, 9.8], atol=0.1)
    assert np.abs(seq.imu_acc[:, 0].mean(0)).max() < 0.1


# ----------------------------------------------------------------------------------- written files

DOT_HEADER = ("sep=,\nDeviceTag:,{tag}\nFirmwareVersion:,2.0.0\nSyncStatus:,Synced\nOutputRate:,60Hz\n"
              "\u00a9 Xsens Technologies B. V. 2005-2021\n\n"
              "PacketCounter,SampleTimeFine,Quat_W,Quat_X,Quat_Y,Quat_Z,FreeAcc_X,FreeAcc_Y,FreeAcc_Z,Status\n")  # fmt: skip


def _write_dot(path, tag, stf, pc, quat, acc):
    rows = [f"{int(c)},{int(s)},{q[0]:.6f},{q[1]:.6f},{q[2]:.6f},{q[3]:.6f},{a[0]:.6f},{a[1]:.6f},{a[2]:.6f},0"
            for c, s, q, a in zip(pc, stf, quat, acc)]  # fmt: skip
    Path(path).write_text(DOT_HEADER.format(tag=tag) + "\n".join(rows) + "\n", encoding="utf-8")


def _smooth_signals(n, seed, rate=60.0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    rv = np.stack([0.5 * np.sin(1.3 * t + rng.uniform(0, 6)), 0.4 * np.cos(0.7 * t), 0.3 * np.sin(0.9 * t)], -1)
    q = Rotation.from_rotvec(rv).as_quat(scalar_first=True)
    acc = np.stack([np.sin(2 * t), np.cos(3 * t), 0.5 * np.sin(t)], -1)
    return t, q, acc


def test_clock_wrap_and_counter_wrap(tmp_path):
    n = 120
    t, q, acc = _smooth_signals(n, 0)
    stf = (2**32 - 40 * 16667 + np.arange(n) * 16667) % 2**32  # SampleTimeFine wraps after 40 samples
    pc = (65500 + np.arange(n)) % 65536  # so does the 16-bit packet counter
    for s in ("a", "b"):
        _write_dot(tmp_path / f"{s}.csv", s, stf, pc, q, acc)
    m = {k: "a" for k in SLOTS} | {"object": "b"}
    with pytest.warns(UserWarning):
        seq, rep = sensors.import_imu("xsens-dot", tmp_path, m)
    assert rep["sensors"]["pelvis"]["clock_wraps"] == 1 and rep["held_frames_any"] == 0
    assert seq.n_frames == int((n - 1) * 16667e-6 * 30) + 1  # continuous across the wrap
    # frame k sits on sample 2k: orientation equals the written quaternion
    k = np.arange(seq.n_frames)
    np.testing.assert_allclose(seq.imu_ori[:, 0], M @ Rotation.from_quat(q[2 * k], scalar_first=True).as_matrix(), atol=2e-4)


def test_missing_block_hold_and_nan(tmp_path):
    n = 120
    t, q, acc = _smooth_signals(n, 1)
    stf = 1000 + np.arange(n) * 16667
    keep = np.ones(n, bool)
    keep[50:62] = False  # 12 packets lost (0.2 s)
    _write_dot(tmp_path / "full.csv", "full", stf, np.arange(n), q, acc)
    _write_dot(tmp_path / "lossy.csv", "lossy", stf[keep], np.arange(n)[keep], q[keep], acc[keep])
    m = {k: "full" for k in SLOTS} | {"right_forearm": "lossy"}
    with pytest.warns(UserWarning):
        seq, rep = sensors.import_imu("xsens-dot", tmp_path, m)
    r = rep["sensors"]["right_forearm"]
    assert r["missing_source_samples"] == 12
    grid = np.arange(seq.n_frames) / 30.0
    ts = (stf - stf[0]) * 1e-6  # the device clock
    inside = (grid > ts[49] + 1e-9) & (grid < ts[62] - 1e-9)
    assert r["held_ranges"] == [[int(np.flatnonzero(inside)[0]), int(np.flatnonzero(inside)[-1]) + 1]]
    held_R = M @ Rotation.from_quat(q[49], scalar_first=True).as_matrix()
    np.testing.assert_allclose(seq.imu_ori[inside, 5], np.broadcast_to(held_R, (inside.sum(), 3, 3)), atol=1e-5)
    np.testing.assert_allclose(seq.imu_ori[~inside, 5], seq.imu_ori[~inside, 0], atol=1e-5)  # same signal elsewhere
    with pytest.warns(UserWarning):
        seq2, _ = sensors.import_imu("xsens-dot", tmp_path, m, missing="nan")
    assert np.isnan(seq2.imu_ori[inside, 5]).all() and np.isfinite(seq2.imu_ori[~inside]).all()


def _write_generic(path, seq, rate_scale=1.0, ms_digits=4):
    """The synthetic sequence as the generic CSV: ENU earth frame, raw specific force in g,
    quaternion columns q0..q3 in x, y, z, w order, time in ms (``ms_digits`` decimals); rows
    interleaved by sensor."""
    T = seq.n_frames
    R = np.concatenate([seq.imu_ori, seq.obj_imu_ori[:, None]], 1).astype(np.float64)
    a = np.concatenate([seq.imu_acc, seq.obj_imu_acc[:, None]], 1).astype(np.float64)
    Re = M.T @ R  # world -> ENU
    ae = a @ M  # M.T @ a
    f = np.einsum("tsji,tsj->tsi", Re, ae + [0, 0, 9.81]) / 9.81  # specific force, sensor frame, g
    qe = Rotation.from_matrix(Re.reshape(-1, 3, 3)).as_quat().reshape(T, 7, 4)  # x, y, z, w
    lines = ["# written by test_sensors", "time_ms,sensor,q0,q1,q2,q3,ax,ay,az"]
    for t in range(T):
        for s in range(7):
            lines.append(f"{t * 1000 / 30:.{ms_digits}f},S{s}," + ",".join(f"{v:.9f}" for v in (*qe[t, s], *f[t, s])))
    Path(path).write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("ms_digits", [4, 0])  # whole milliseconds: 176 samples stay 176 frames (issue 31)
def test_generic_csv_round_trip(tmp_path, ms_digits):
    full = dataset.make_sequence(3, 2.0)
    k = full.n_frames - (full.n_frames - 2) % 3  # k = 2 mod 3: the last time, (k - 1) * 33.33 ms, rounds down
    seq = types.SimpleNamespace(n_frames=k, **{f: getattr(full, f)[:k] for f in
                                               ("imu_ori", "imu_acc", "obj_imu_ori", "obj_imu_acc")})  # fmt: skip
    _write_generic(tmp_path / "rec.csv", seq, ms_digits=ms_digits)
    m = {s: f"S{i}" for i, s in enumerate(SLOTS)}
    opts = sensors.CsvOptions(acc="raw", acc_unit="g", up="z", quat_order="xyzw")
    out, rep = sensors.import_imu("csv", tmp_path / "rec.csv", m, csv_options=opts)
    assert out.n_frames == seq.n_frames and rep["held_frames_any"] == 0
    # µs time ticks next to 16 m/s² steps; whole-ms ticks (up to 0.5 ms off) interpolate between frames
    ori_tol, acc_tol = (1e-5, 1e-3) if ms_digits else (2e-3, 0.5)
    np.testing.assert_allclose(out.imu_ori, seq.imu_ori, atol=ori_tol)
    np.testing.assert_allclose(out.imu_acc, seq.imu_acc, atol=acc_tol)
    np.testing.assert_allclose(out.obj_imu_ori, seq.obj_imu_ori, atol=ori_tol)
    np.testing.assert_allclose(out.obj_imu_acc, seq.obj_imu_acc, atol=acc_tol)
    with pytest.raises(ValueError, match="quat-order"):
        sensors.import_imu("csv", tmp_path / "rec.csv", m, csv_options=sensors.CsvOptions(acc="raw"))


@pytest.mark.filterwarnings("ignore:one file feeds several slots")
def test_sensor_map_errors(tmp_path):
    with pytest.raises(ValueError, match=r"missing slots \['object'\]"):
        sensors.load_sensor_map({s: "x" for s in SLOTS[:-1]})
    with pytest.raises(ValueError, match=r"unknown keys \['hips'\]"):
        sensors.load_sensor_map({s: "x" for s in SLOTS} | {"hips": "y"})
    (tmp_path / "bad.json").write_text("{pelvis: 1")
    with pytest.raises(ValueError, match="not valid JSON"):
        sensors.load_sensor_map(tmp_path / "bad.json")
    with pytest.raises(ValueError, match="'head' -> 'Neck' matches no file.*device tags"):
        sensors.import_imu("xsens-dot", DOT_RT, DOT_MAP | {"head": "Neck"})
    with pytest.raises(ValueError, match="matches 2 files"):
        sensors.import_imu("xsens-dot", DOT_OFF, {s: "bei" for s in SLOTS} | {"head": "20210830_170505"})


def _cli(*args, cwd):
    import os

    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parents[1]), JAX_PLATFORMS="cpu")
    return subprocess.run([sys.executable, "-m", "imuhoi_jax.cli", *args], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=600)  # fmt: skip


def test_cli_import_then_infer(tmp_path):
    (tmp_path / "S.json").write_text(json.dumps(DOT_MAP))
    r = _cli("import-imu", "--format", "xsens-dot", "--input", str(DOT_RT), "--map", "S.json", "--out", "seq.npz",
             cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "seq.import.json").read_text())
    # every trim and gap fill is said on the console, in seconds (not only in the report file)
    lf = rep["sensors"]["left_forearm"]
    assert f"trimmed {lf['trimmed_s'][1]:.2f} s at the end" in r.stdout and lf["trimmed_s"][1] > 1.0
    assert f"{lf['held_frames']} frames ({lf['held_frames'] / 30:.2f} s) held across gaps" in r.stdout
    seq = data.load_sequence(tmp_path / "seq.npz")  # strict schema-1 validation
    assert seq.pose is None and seq.n_frames == rep["n_frames"]
    (tmp_path / "tiny.json").write_text(json.dumps(TINY))
    r = _cli("infer", "--config", "tiny.json", "--input", "seq.npz", "--out", "pred.npz", "--calibrated-init",
             "--obj-pos", "0.3", "0", "0.5", cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    with np.load(tmp_path / "pred.npz") as p:
        assert p["joints"].shape == (seq.n_frames, 24, 3) and np.isfinite(p["joints"]).all()
    # errors: one line, exit 2, no output file
    bad = _cli("import-imu", "--format", "xsens-mt", "--input", str(DOT_RT), "--map", "S.json", "--out", "x.npz",
               cwd=tmp_path)  # fmt: skip
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "use --format xsens-dot" in bad.stderr
    (tmp_path / "S6.json").write_text(json.dumps({k: v for k, v in DOT_MAP.items() if k != "head"}))
    bad = _cli("import-imu", "--format", "xsens-dot", "--input", str(DOT_RT), "--map", "S6.json", "--out", "x.npz",
               cwd=tmp_path)  # fmt: skip
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [bad.stderr.strip()] and "'head'" in bad.stderr
    assert not (tmp_path / "x.npz").exists()


TINY = {"hand_vel_hidden": 8, "obj_vel_hidden": 8, "contact_hidden": 8, "global_hidden": 8, "poser_hidden": 8,
        "foot_hidden": 8, "trunk_hidden": 8, "fk_hidden": 8, "gate_hidden": 8, "hand_vel_layers": 1,
        "obj_vel_layers": 1, "poser_layers": 1, "foot_layers": 1, "trunk_layers": 1, "fk_layers": 1}  # fmt: skip


# ----------------------------------------------------------------------------------- properties

_PELVIS = (DOT_RT / "Pelvis_20210820_202113_836.csv").read_bytes()
_MT = (MTW / "MT_012005D6_009-001_00B421E6.txt").read_bytes()
_OFF = (DOT_OFF / "bei_D4CA6EF17860_20210830_170505.csv").read_bytes()
_SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _check_recording(rec):
    assert np.all(np.diff(rec.time_s) > 0)
    assert np.isfinite(rec.rot).all() and rn.orthonormality_error(rec.rot).max() < 1e-9
    assert np.isfinite(rec.acc).all() and np.linalg.norm(rec.acc, axis=1).max() <= readers.MAX_ACC


def _read_or_clean_error(raw: bytes, tmp_path, name, reader):
    p = tmp_path / name
    p.write_bytes(raw)
    try:
        rec = reader(p)
    except ValueError as e:
        assert str(p) in str(e)  # names the file
        return None
    _check_recording(rec)
    return rec


@_SETTINGS
@given(cut=st.integers(0, len(_PELVIS)), which=st.sampled_from(["dot", "mt", "off"]))
def test_property_truncated_files(tmp_path, cut, which):
    raw, reader = {"dot": (_PELVIS, readers.read_xsens_dot), "mt": (_MT, readers.read_xsens_mt),
                   "off": (_OFF, readers.read_xsens_dot)}[which]  # fmt: skip
    _read_or_clean_error(raw[: min(cut, len(raw))], tmp_path, f"cut_{which}.csv", reader)


_GARBAGE = st.sampled_from(["nan", "NaN", "inf", "-inf", "1e308", "-1e300", "abc", "", "0x1F", "1,5", "\u00e9", "9" * 400])


@_SETTINGS
@given(edits=st.lists(st.tuples(st.integers(0, 89), st.integers(0, 9), _GARBAGE), min_size=1, max_size=25),
       which=st.sampled_from(["dot", "mt"]))
def test_property_bad_cells(tmp_path, edits, which):
    raw, reader, delim = (_PELVIS, readers.read_xsens_dot, ",") if which == "dot" else (_MT, readers.read_xsens_mt, "\t")
    lines = raw.decode("utf-8").splitlines()
    h = next(i for i, ln in enumerate(lines) if ln.startswith("PacketCounter"))
    for row, col, val in edits:
        cells = lines[h + 1 + row].split(delim)
        c = col if which == "dot" else [0, 14, 15, 16, 17, 18, 19, 20, 24, 25][col]
        cells[c] = val
        lines[h + 1 + row] = delim.join(cells)
    rec = _read_or_clean_error("\n".join(lines).encode("utf-8"), tmp_path, f"bad_{which}.csv", reader)
    if rec is not None:
        assert len(rec.time_s) <= len(lines) - h - 1


@_SETTINGS
@given(values=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=9, max_size=9),
       rows=st.integers(2, 30))
def test_property_generic_csv_any_numbers(tmp_path, values, rows):
    """Any numbers (NaN, Inf, 1e308, subnormals) in the orientation / acceleration columns:
    a clean ValueError or a finite sequence, never garbage."""
    lines = ["time,sensor,r11,r12,r13,r21,r22,r23,r31,r32,r33,ax,ay,az"]
    rng = np.random.default_rng(len(lines))
    for t in range(rows):
        for s in range(7):
            R = Rotation.random(random_state=t * 7 + s).as_matrix().ravel()
            v = list(R) + [0.1, 0.2, 0.3]
            if (t + s) % 3 == 0:
                v[int(rng.integers(0, 12))] = values[(t + s) % 9]
            lines.append(f"{t / 30:.6f},S{s}," + ",".join(repr(float(x)) for x in v))
    p = tmp_path / "any.csv"
    p.write_text("\n".join(lines))
    m = {s: f"S{i}" for i, s in enumerate(SLOTS)}
    try:
        seq, _ = sensors.import_imu("csv", p, m, csv_options=sensors.CsvOptions(rate_hz=30.0))
    except ValueError as e:
        assert "any.csv" in str(e) or "overlap" in str(e) or "frames" in str(e)
        return
    for k in ("imu_acc", "imu_ori", "obj_imu_acc", "obj_imu_ori"):
        assert np.isfinite(getattr(seq, k)).all()
    assert math.isclose(seq.fps, 30.0)


def test_mt_quaternion_variant_and_packet_counter_wrap(tmp_path):
    """MT Manager layout with Quat_q0..q3 and FreeAcc_E/N/U, empty SampleTimeFine, CRLF, and the
    16-bit PacketCounter wrapping from 65535 to 0 mid-file."""
    n = 150
    t, q, acc = _smooth_signals(n, 2, rate=100.0)
    pc = (65536 - 60 + np.arange(n)) % 65536
    head = "// Start Time: Unknown\r\n// Update Rate: 100.0Hz\r\n// Filter Profile: human (46.1)\r\n"
    cols = "PacketCounter\tSampleTimeFine\tQuat_q0\tQuat_q1\tQuat_q2\tQuat_q3\tFreeAcc_E\tFreeAcc_N\tFreeAcc_U\r\n"
    rows = "".join(f"{c:05d}\t\t" + "\t".join(f"{v:.6f}" for v in (*qq, *aa)) + "\r\n" for c, qq, aa in zip(pc, q, acc))
    for s in ("00B40001", "00B40002"):
        (tmp_path / f"MT_0_{s}.txt").write_text(head + cols + rows, newline="")
    m = {k: "00B40001" for k in SLOTS} | {"object": "00B40002"}
    with pytest.warns(UserWarning):
        seq, rep = sensors.import_imu("xsens-mt", tmp_path, m)
    r = rep["sensors"]["pelvis"]
    assert r["clock_wraps"] == 1 and r["time_column"] == "PacketCounter" and r["orientation"] == "quat"
    assert seq.n_frames == int((n - 1) / 100 * 30) + 1 and rep["held_frames_any"] == 0
    k = np.arange(seq.n_frames)
    want = M @ Rotation.from_quat(q[np.round(k * 100 / 30).astype(int)], scalar_first=True).as_matrix()
    np.testing.assert_allclose(seq.imu_ori[::3, 0], want[::3], atol=1e-5)  # every 3rd frame is on a sample
