"""Calibration (issue 14 item 2) on synthetic data: random sensor mountings up to 45° and a random
heading offset between the sensors' world and the body's. The calibration recovers mountings and
heading within 2°, and the shipped model's Pos Err with the recovered calibration is within 10 %
of its Pos Err with the ground-truth mounting."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from imuhoi_jax.io import calibration
from imuhoi_jax.motion import dataset
from imuhoi_jax.model import inputs, pipeline as model
from imuhoi_jax import load_weights
from imuhoi_jax.evaluation import metrics
from imuhoi_jax import rotations_np as rn

ROOT = Path(__file__).parents[1]
WEIGHTS = ROOT / "weights" / "imuhoi-synth-v1"
FPS = 30.0


def _mounts(rng):
    return calibration.random_mounts(rng)


def _still_clip(pose_name, mounts, heading, seconds=2.5, seed=0):
    return calibration.simulate_still_pose(pose_name, mounts, heading, seconds=seconds, fps=FPS, seed=seed)


@pytest.mark.parametrize("pose_name", ["tpose", "npose"])
def test_recovers_mounting_heading_and_bias(pose_name):
    rng = np.random.default_rng(7 if pose_name == "tpose" else 8)
    D = _mounts(rng)
    heading = rng.uniform(-np.pi, np.pi)
    clip, b = _still_clip(pose_name, D, heading, seed=1)
    c = calibration.load_calibration(calibration.calibrate(clip, pose=pose_name, obj_pos=[0.3, 0.0, 0.5]))
    err = rn.geodesic_deg(c["mounts"], D)
    assert err.max() < 2.0, err
    assert rn.geodesic_deg(c["world_from_import"], rn.axis_rotation("Y", -heading)) < 2.0
    np.testing.assert_allclose(c["acc_bias"], b, atol=0.03)
    # applied to the clip: the bones come out in the calibration pose, facing +Z
    cal = calibration.apply_calibration(clip, c)
    want = calibration.bone_rotations(pose_name)
    assert rn.geodesic_deg(cal["imu_ori"].mean(0), want).max() < 2.0
    assert np.abs(cal["imu_acc"].mean(0)).max() < 0.03


def test_moving_window_and_bad_files_are_clear_errors(tmp_path):
    D = _mounts(np.random.default_rng(0))
    clip, _ = _still_clip("tpose", D, 0.3)
    clip["imu_ori"] = clip["imu_ori"].copy()
    clip["imu_ori"][30:, 4] = rn.axis_rotation("X", 0.5) @ clip["imu_ori"][30:, 4]  # the left forearm turns 29°
    with pytest.raises(ValueError, match="sensor 'left_forearm' moved during the calibration window"):
        calibration.calibrate(clip)
    with pytest.raises(ValueError, match="does not fit"):
        calibration.calibrate(clip, seconds=10)
    (tmp_path / "c.json").write_text(json.dumps({"schema": "other"}))
    with pytest.raises(ValueError, match="c.json: 'schema' is 'other'"):
        calibration.load_calibration(tmp_path / "c.json")
    good = calibration.calibrate(clip, seconds=0.9)
    good["mounts"]["head"] = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]
    with pytest.raises(ValueError, match="'mounts.head' is not a 3x3 rotation"):
        calibration.load_calibration(good)
    with pytest.raises(ValueError, match="no object start position"):
        calibration.initial_state(calibration.calibrate(clip, seconds=0.9))


def _corrupt(seq, D, heading):
    """The sequence's IMUs as mounted with D and seen from a world turned by ``heading``."""
    W = rn.axis_rotation("Y", heading)
    return {"fps": FPS, "imu_ori": W @ seq.imu_ori.astype(np.float64) @ D, "imu_acc": seq.imu_acc @ W.T,
            "obj_imu_ori": W @ seq.obj_imu_ori.astype(np.float64), "obj_imu_acc": seq.obj_imu_acc @ W.T}  # fmt: skip


def test_pos_err_with_recovered_calibration_within_10_percent():
    params, cfg = load_weights(WEIGHTS)
    seq = dataset.make_sequence(11, 5.0)
    rng = np.random.default_rng(3)
    D, heading = _mounts(rng), rng.uniform(-np.pi, np.pi)
    clip, _ = _still_clip("tpose", D, heading, seed=4)
    c = calibration.load_calibration(calibration.calibrate(clip))
    recovered = calibration.apply_calibration(_corrupt(seq, D, heading), c, acc_bias=False)
    truth = {k: getattr(seq, k) for k in ("imu_ori", "imu_acc", "obj_imu_ori", "obj_imu_acc")}
    init = inputs.init_from_ground_truth(seq)
    f = jax.jit(model.run, static_argnums=1)
    errs = []
    for arrs in (truth, recovered):
        x = inputs.prepare_inputs({**arrs, "fps": FPS}, cfg, init)
        out = f(params, cfg, x, init)
        errs.append(float(metrics.pos_err_cm(out.joints, seq.joints)))
    uncal = {**recovered, **{k: v.astype(np.float32) for k, v in _corrupt(seq, D, heading).items() if k != "fps"}}
    x = inputs.prepare_inputs({**uncal, "fps": FPS}, cfg, init)
    err_uncal = float(metrics.pos_err_cm(f(params, cfg, x, init).joints, seq.joints))
    assert abs(errs[1] - errs[0]) <= 0.1 * errs[0], errs
    assert err_uncal > 1.5 * errs[0]  # the mountings matter: without calibration the error is much larger


def test_cli_calibrate_and_infer(tmp_path):
    from imuhoi_jax.io import data

    D = _mounts(np.random.default_rng(5))
    clip, _ = _still_clip("npose", D, 1.0, seconds=3.0)
    seq = data.sequence_from_arrays(clip)
    data.save_sequence(seq, tmp_path / "rec.npz")
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu")
    run = lambda *a: subprocess.run([sys.executable, "-m", "imuhoi_jax.cli", *a], capture_output=True, text=True,
                                    cwd=tmp_path, env=env, timeout=600)  # fmt: skip
    r = run("calibrate", "--input", "rec.npz", "--pose", "npose", "--seconds", "2", "--out", "calib.json",
            "--obj-pos", "0.2", "0.0", "0.4")  # fmt: skip
    assert r.returncode == 0, r.stderr
    c = calibration.load_calibration(tmp_path / "calib.json")
    assert rn.geodesic_deg(c["mounts"], D).max() < 2.0
    from tests.test_sensors import TINY

    (tmp_path / "tiny.json").write_text(json.dumps(TINY))
    r = run("infer", "--config", "tiny.json", "--input", "rec.npz", "--out", "pred.npz", "--calibration", "calib.json")
    assert r.returncode == 0, r.stderr
    with np.load(tmp_path / "pred.npz") as p:
        assert p["joints"].shape == (seq.n_frames, 24, 3) and np.isfinite(p["joints"]).all()
    r = run("calibrate", "--input", "rec.npz", "--seconds", "20", "--out", "bad.json")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "bad.json").exists()
