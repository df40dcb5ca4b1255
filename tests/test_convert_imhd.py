"""IMHD² converter on a fixture in IMHD²'s pickle layout (tests/convert_fixtures.py): multi-part
recordings, end = -1, a gap, 60 -> 30 fps, per-date up axes, the real object IMU."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from convert_fixtures import (IMHD_RECORDINGS, imhd_up_rotation, lowpass121, mat_of, rot_x, rot_y,
                              rot_z, write_body_models, write_imhd)

from imuhoi_jax.io import data
from imuhoi_jax.io.convert import common, imhd

TOL_POS = 1e-4
OPTS = common.ConvertOptions(progress=False, crop=("train", "val", "test"))


@pytest.fixture(scope="module")
def conv(tmp_path_factory):
    root = tmp_path_factory.mktemp("imhd")
    written = write_imhd(root / "imhd")
    write_body_models(root / "models", kinds=(("smplh/neutral/model.npz", "npz", 5),))
    out = root / "out"
    m = imhd.convert(root / "imhd", out, OPTS, body_model=root / "models")
    loaded = {n: data.load_sequence(out / f"{n}.npz") for n in data.manifest_names(data.load_manifest(out))}
    return {"root": root, "out": out, "written": written, "manifest": m, "loaded": loaded}


def _concat(parts, key):
    return np.concatenate([p[key] for p in parts], 0)


def test_parts_concatenated_by_start_and_decimated(conv):
    w = conv["written"][("20230910", "20230910_af_bat", "swing1")]
    seq = conv["loaded"]["20230910_af_bat_swing1"]
    frames = _concat(w["parts"], "frames")
    assert w["parts"][0]["start"] == 0  # part 9 (starts at 0) before part 10, not in name order
    assert seq.n_frames == (len(frames) + 1) // 2 == 91
    assert seq.fps == 30.0
    C = imhd_up_rotation("z")
    dy = conv["manifest"]["sequences"]["20230910_af_bat_swing1"]["floor_shift_m"]
    src = _concat(w["parts"], "objectTrans")[::2]
    np.testing.assert_allclose(seq.obj_pos + [0, dy, 0], src @ C.T, atol=TOL_POS)
    np.testing.assert_allclose(seq.obj_rot, C @ mat_of(_concat(w["parts"], "objectRot")[::2]), atol=1e-5)
    assert conv["manifest"]["sequences"]["20230910_af_bat_swing1"]["up_axis"] == "z"  # detected
    assert seq.object == "baseball" and seq.subject == "af" and seq.activity == "swing1"  # bat -> baseball
    assert conv["manifest"]["sequences"]["20230910_af_bat_swing1"]["object_mesh"]


def test_real_object_imu_kept_in_y_up_without_gravity(conv):
    w = conv["written"][("20230910", "20230910_af_bat", "swing1")]
    seq = conv["loaded"]["20230910_af_bat_swing1"]
    C = imhd_up_rotation("z")
    assert conv["manifest"]["sequences"]["20230910_af_bat_swing1"]["object_imu"] == "real"
    np.testing.assert_allclose(seq.obj_imu_ori, C @ mat_of(_concat(w["parts"], "objectImuOri")[::2]), atol=1e-5)
    acc = lowpass121(_concat(w["parts"], "objectImuAcc"))[::2] @ C.T - [0, 9.81, 0]
    np.testing.assert_allclose(seq.obj_imu_acc, acc, atol=1e-4)
    # what remains is the circle's centripetal acceleration, horizontal, 0.25 * 1.5^2 m/s²
    np.testing.assert_allclose(seq.obj_imu_acc[1:-1, 1], 0.0, atol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(seq.obj_imu_acc[1:-1], axis=1), 0.25 * 1.5**2, rtol=0.01)


def test_synthesised_object_imu_switch(conv, tmp_path):
    root = conv["root"] / "imhd"
    rec = next(r for r in imhd.find_recordings(root) if r[1].parts[-1] == "swing1")
    (mo,) = imhd.read_recording(root, *rec, 60.0, root / "object_templates", {})
    models = common.ModelCache(conv["root"] / "models")
    seq, info = common.convert_motion(mo, common.ConvertOptions(synth_object_imu=True), models)
    assert info["object_imu"] == "synthesized"
    f, n = 30.0, 4
    p = seq.obj_pos.astype(np.float64)
    np.testing.assert_allclose(seq.obj_imu_acc[n:-n], (p[:-2 * n] + p[2 * n:] - 2 * p[n:-n]) * f**2 / n**2, atol=0.02)
    np.testing.assert_allclose(seq.obj_imu_ori, seq.obj_rot, atol=1e-6)
    ref = conv["loaded"]["20230910_af_bat_swing1"]
    np.testing.assert_allclose(seq.joints, ref.joints, atol=1e-6)  # only the object IMU changed


def test_x_up_date_detected_and_gap_splits(conv):
    m = conv["manifest"]["sequences"]
    C = imhd_up_rotation("x")
    for name in ("20230911_bz_pan_stir", "20230911_bz_pan_flip_s0", "20230911_bz_pan_flip_s1"):
        seq = conv["loaded"][name]
        assert m[name]["up_axis"] == "x"
        assert np.all(seq.joints[:, 15, 1] > seq.joints[:, 0, 1])  # upright: head above pelvis
        assert np.all(np.abs(seq.joints[:, 0, 1] - seq.joints[0, 0, 1]) < 1e-3)  # walks on the level
    w = conv["written"][("20230911", "20230911_bz_pan", "flip")]
    s0, s1 = conv["loaded"]["20230911_bz_pan_flip_s0"], conv["loaded"]["20230911_bz_pan_flip_s1"]
    assert (s0.n_frames, s1.n_frames) == (30, 35)  # 60 and 70 source frames, gap 60..79
    dy = m["20230911_bz_pan_flip_s1"]["floor_shift_m"]
    np.testing.assert_allclose(s1.obj_pos + [0, dy, 0], w["parts"][1]["objectTrans"][::2] @ C.T, atol=TOL_POS)
    assert m["20230911_bz_pan_flip_s0"]["split"] == m["20230911_bz_pan_flip_s1"]["split"]
    assert m["20230911_bz_pan_stir"]["object_imu"] == "synthesized"  # no imu_preprocessed files
    stir = IMHD_RECORDINGS[("20230911", "20230911_bz_pan", "stir")][0]
    assert stir[0][2] == -1 and conv["loaded"]["20230911_bz_pan_stir"].n_frames == 60


def test_split_and_manifest(conv):
    m = conv["manifest"]
    names = set(conv["loaded"])
    assert set(m["splits"]["train"]) | set(m["splits"]["val"]) | set(m["splits"]["test"]) == names
    assert m["splits"]["test"] and m["splits"]["train"]
    assert "long" not in m["splits"] or m["splits"]["long"] == []  # nothing longer than 10 s
    for seq in conv["loaded"].values():
        assert seq.fps == 30.0 and seq.dataset == "imhd"
        assert seq.contact.shape == (seq.n_frames, 2) and seq.foot_contact.shape == (seq.n_frames, 2)


def test_explicit_up_axis_matches_auto(conv, tmp_path):
    root = conv["root"] / "imhd"
    rec = next(r for r in imhd.find_recordings(root) if r[1].parts[-1] == "stir")
    (mo,) = imhd.read_recording(root, *rec, 60.0, None, {})
    models = common.ModelCache(conv["root"] / "models")
    seq, info = common.convert_motion(mo, common.ConvertOptions(up_axis="x"), models)
    assert info["up_axis"] == "x"
    np.testing.assert_allclose(seq.joints, conv["loaded"]["20230911_bz_pan_stir"].joints, atol=1e-6)


def test_detect_up_axis():
    for up, R in (("z", rot_x(np.pi / 2)), ("-z", rot_x(-np.pi / 2)), ("x", rot_z(-np.pi / 2)),
                  ("-x", rot_z(np.pi / 2)), ("y", np.eye(3)), ("-y", rot_x(np.pi))):
        Rs = R @ rot_y(np.linspace(0, 3, 20)) @ rot_x(0.2)  # turning, leaning forward 11°
        assert common.detect_up_axis(Rs) == up
    with pytest.raises(ValueError, match="--up-axis"):
        common.detect_up_axis(np.tile(rot_x(np.pi / 4), (5, 1, 1)))


def test_resampler():
    x = np.linspace(0, 1, 61)[:, None] * [1.0, 2.0, 3.0]  # 1 s at 60 fps, linear
    r = common.Resampler(61, 60.0, 30.0)
    assert r.step == 2 and r.n_dst == 31
    np.testing.assert_array_equal(r.positions(x), x[::2])
    r = common.Resampler(61, 60.0, 25.0)  # non-integer ratio: interpolation at i / 25 s
    t = np.arange(r.n_dst) / 25.0
    np.testing.assert_allclose(r.positions(x), t[:, None] * [1.0, 2.0, 3.0], atol=1e-12)
    R = rot_y(np.linspace(0, 1.2, 61))  # constant-rate turn: interpolation is exact
    np.testing.assert_allclose(r.rotations(R), rot_y(1.2 * t), atol=1e-5)
    from scipy.spatial.transform import Rotation

    Rr = Rotation.random(200, random_state=1).as_matrix()
    np.testing.assert_allclose(common.rotvec_to_matrix(common.matrix_to_rotvec(Rr)), Rr, atol=1e-12)
    np.testing.assert_allclose(common.quat_to_matrix_np(common.matrix_to_quat_np(Rr)), Rr, atol=1e-12)
    np.testing.assert_allclose(common.matrix_to_rotvec(rot_x(np.pi - 1e-7))[..., 0], np.pi - 1e-7, atol=1e-9)
    sig = np.sin(np.arange(40.0))[:, None]
    np.testing.assert_allclose(common.Resampler(40, 60.0, 30.0).signal(sig), lowpass121(sig)[::2], atol=1e-12)


def test_bad_input_and_missing_model(conv, tmp_path):
    with pytest.raises(ValueError, match=r"SMPLH_NEUTRAL\.pkl.*mano\.is\.tue\.mpg\.de"):
        imhd.convert(conv["root"] / "imhd", tmp_path / "o", OPTS)
    d = tmp_path / "bad" / "ground_truth" / "20230101" / "20230101_aa_box" / "lift"
    d.mkdir(parents=True)
    with open(d / "gt_0_0_-1.pkl", "wb") as f:
        pickle.dump({"smplPose": np.zeros((5, 66)), "smplShape": np.zeros((5, 16))}, f)
    with pytest.raises(ValueError, match=r"gt_0_0_-1\.pkl: missing keys \['smplTrans', 'objectRot', 'objectTrans'\]"):
        imhd.convert(tmp_path / "bad", tmp_path / "o2", OPTS, body_model=conv["root"] / "models")
    (d / "gt_x.pkl").write_bytes(b"")
    with pytest.raises(ValueError, match="gt_<part>_<start>_<end>"):
        imhd.find_recordings(tmp_path / "bad")
