"""BEHAVE converter on a fixture in BEHAVE's 30 fps params layout (tests/convert_fixtures.py),
with random SMPL-H model files in the real key layout (tests/body_model_fixtures.py)."""

from __future__ import annotations

import numpy as np
import pytest
from convert_fixtures import (BEHAVE_MISSING, BEHAVE_OBJ_LAG, BEHAVE_RECORDINGS, BOXSMALL_PLY_CENTER,
                              behave_object_track, box_mesh, frame_time_str, reference_forward,
                              write_behave, write_body_models)

from imuhoi_jax.model import body, body_model
from imuhoi_jax import cli
from imuhoi_jax.io import data
from imuhoi_jax.io.convert import behave, common

TOL_POS = 2e-4  # m: float32 model forward + storage
C_CAM = np.diag([1.0, -1.0, -1.0])  # 180° about x


@pytest.fixture(scope="module")
def conv(tmp_path_factory):
    root = tmp_path_factory.mktemp("behave")
    written = write_behave(root / "behave")
    models = write_body_models(root / "models")
    out = root / "out"
    rc = cli.main(["convert", "behave", "--root", str(root / "behave"), "--out", str(out),
                   "--body-model", str(root / "models"), "--quiet"])
    assert rc == 0
    m = data.load_manifest(out)
    loaded = {n: data.load_sequence(out / f"{n}.npz") for n in data.manifest_names(m)}
    return {"root": root, "out": out, "written": written, "models": models, "manifest": m, "loaded": loaded}




def reference(conv, name, idx):
    """Independent expectation for frames ``idx`` of recording ``name``: model forward on the raw
    parameters (source frame), then the 180° turn. -> (joints24, imu vertices, min height)."""
    w = conv["written"][name]
    f = conv["models"]["SMPLH_MALE.pkl" if w["gender"] == "male" else "SMPLH_FEMALE.npz"]
    model = body_model.load_body_model(f)
    v, j = reference_forward(model, w["betas"].mean(0), w["poses"][idx], w["trans"][idx])
    v, j = v @ C_CAM.T, j @ C_CAM.T
    return j[:, list(body_model.smpl24_joint_indices("smplh"))], v[:, list(body.IMU_VERTICES)], v[:, :, 1].min(1)


def test_needs_a_body_model(tmp_path, capsys):
    write_behave(tmp_path / "b", names=["Date03_Sub03_toolbox"])
    rc = cli.main(["convert", "behave", "--root", str(tmp_path / "b"), "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "SMPLH_MALE.pkl" in err and "mano.is.tue.mpg.de" in err and "--body-model" in err
    with pytest.raises(FileNotFoundError, match=r"SMPLH_FEMALE\.pkl.*mano\.is\.tue\.mpg\.de"):
        common.resolve_body_model_file(tmp_path, "smplh", "female", "BEHAVE")


def test_splits_parts_and_windows(conv):
    m, s = conv["manifest"], conv["manifest"]["splits"]
    assert m["name"] == "behave" and m["fps"] == 30.0
    split_of = {v["source_sequence"]: v["split"] for v in m["sequences"].values() if v["split"] != "long"}
    # split.json: boxsmall_hand train (its _part2 is not listed: inherits), chairwood test
    assert split_of["Date02_Sub02_chairwood_sit"] == "test"
    assert split_of["Date01_Sub01_boxsmall_hand"] in ("train", "val")
    assert split_of["Date01_Sub01_boxsmall_hand_part2"] == split_of["Date01_Sub01_boxsmall_hand"]
    assert {split_of[n] for n in ("Date03_Sub03_toolbox", "Date03_Sub04_boxsmall_lift")} <= {"train", "val"}
    assert len(s["val"]) >= 1
    # the missing object frame splits _part2 into two runs
    for k in (0, 1):
        assert f"Date01_Sub01_boxsmall_hand_part2_s{k}" in conv["loaded"]
    # the long test recording is cut into 5-10 s windows; the whole one is kept as 'long'
    whole = conv["loaded"]["Date02_Sub02_chairwood_sit_whole"]
    assert s["long"] == ["Date02_Sub02_chairwood_sit_whole"]
    a, b = BEHAVE_OBJ_LAG
    assert whole.n_frames == BEHAVE_RECORDINGS["Date02_Sub02_chairwood_sit"][0] - a - b
    wins = sorted(n for n in s["test"])
    assert len(wins) >= 2
    pos = 0
    for n in wins:
        w = conv["loaded"][n]
        meta = m["sequences"][n]
        assert meta["start"] == pos and 150 <= w.n_frames <= 300
        np.testing.assert_array_equal(w.joints, whole.joints[pos:pos + w.n_frames])
        np.testing.assert_array_equal(w.obj_imu_acc, whole.obj_imu_acc[pos:pos + w.n_frames])
        pos += w.n_frames
    assert pos == whole.n_frames
    for seq in conv["loaded"].values():
        assert seq.fps == 30.0 and seq.dataset == "behave"


def test_human_object_alignment_and_camera_frame(conv):
    name = "Date01_Sub01_boxsmall_hand"
    seq = conv["loaded"][name]
    w = conv["written"][name]
    a, b = BEHAVE_OBJ_LAG
    idx = np.arange(a, len(w["times"]) - b)  # the common frame times
    assert seq.n_frames == len(idx)
    dy = conv["manifest"]["sequences"][name]["floor_shift_m"]
    opos, orot = behave_object_track(w["times"][idx])
    np.testing.assert_allclose(seq.obj_pos + [0, dy, 0], opos @ C_CAM.T, atol=TOL_POS)
    np.testing.assert_allclose(seq.obj_rot, C_CAM @ orot, atol=1e-5)
    j24, iv, minh = reference(conv, name, idx)
    np.testing.assert_allclose(dy, np.percentile(minh, 1), atol=1e-4)  # floor: lowest vertex at y = 0
    np.testing.assert_allclose(seq.joints + [0, dy, 0], j24, atol=TOL_POS)
    np.testing.assert_allclose(seq.root + [0, dy, 0], j24[:, 0], atol=TOL_POS)
    # upright after the turn: the head is above the pelvis in every frame
    assert np.all(seq.joints[:, 15, 1] > seq.joints[:, 0, 1])
    # body IMU accelerations come from the mesh vertices
    f, n = 30.0, 4
    p = iv - [0, dy, 0]
    acc = (p[:-2 * n] + p[2 * n:] - 2 * p[n:-n]) * f**2 / n**2
    np.testing.assert_allclose(seq.imu_acc[n:-n], acc, atol=0.05)
    # the missing object frame: runs of common times 5..39 and 41..96
    s0, s1 = (conv["loaded"][f"Date01_Sub01_boxsmall_hand_part2_s{k}"] for k in (0, 1))
    miss = BEHAVE_MISSING["Date01_Sub01_boxsmall_hand_part2"]
    T2 = BEHAVE_RECORDINGS["Date01_Sub01_boxsmall_hand_part2"][0]
    assert (s0.n_frames, s1.n_frames) == (miss - a, T2 - b - miss - 1)
    w2 = conv["written"]["Date01_Sub01_boxsmall_hand_part2"]
    dy1 = conv["manifest"]["sequences"]["Date01_Sub01_boxsmall_hand_part2_s1"]["floor_shift_m"]
    opos1, _ = behave_object_track(w2["times"][miss + 1:T2 - b])
    np.testing.assert_allclose(s1.obj_pos + [0, dy1, 0], opos1 @ C_CAM.T, atol=TOL_POS)


def test_offsets_are_fk_consistent_and_genders_pick_models(conv):
    m = conv["manifest"]["sequences"]
    seq = conv["loaded"]["Date03_Sub03_toolbox"]
    g, j = body.forward_kinematics(seq.offsets, seq.pose, seq.root)
    np.testing.assert_allclose(np.asarray(j), seq.joints, atol=TOL_POS)
    np.testing.assert_allclose(seq.imu_ori, np.asarray(g)[:, list(body.IMU_JOINTS_ORI)], atol=1e-5)
    for name in ("Date01_Sub01_boxsmall_hand", "Date03_Sub03_toolbox"):
        gender = conv["written"][name]["gender"]
        assert m[name]["body_model"].endswith("SMPLH_MALE.pkl" if gender == "male" else "SMPLH_FEMALE.npz")
        assert m[name]["body_imu_positions"] == "mesh vertices"
    # rest offsets = the model's rest joints (shaped by the mean betas), child minus parent
    w = conv["written"]["Date03_Sub03_toolbox"]
    model = body_model.load_body_model(conv["models"]["SMPLH_FEMALE.npz"])
    betas = np.zeros(model.n_betas)
    betas[:10] = w["betas"].mean(0)
    _, jr = reference_forward(model, betas, np.zeros((1, 52, 3)), np.zeros((1, 3)))
    jr = jr[0, list(body_model.smpl24_joint_indices("smplh"))]
    off = conv["loaded"]["Date03_Sub03_toolbox"].offsets
    np.testing.assert_allclose(off[1:], jr[1:] - jr[list(body.SMPL_PARENTS[1:])], atol=1e-5)
    v_shaped = np.asarray(model.v_template, np.float64) + np.asarray(model.shapedirs, np.float64) @ betas
    np.testing.assert_allclose(off[0], [0, jr[0, 1] - v_shaped[:, 1].min(), 0], atol=1e-5)


def test_contact_foot_and_moving_labels_present(conv):
    seq = conv["loaded"]["Date01_Sub01_boxsmall_hand"]
    assert seq.contact.dtype == bool and seq.contact.shape == (seq.n_frames, 2)
    assert seq.obj_moving.all()  # the object track moves 0.2 m/s and turns 0.7 rad/s
    # labels follow the heuristic on the converted arrays (nearest vertex of the posed template)
    tmpl = behave.load_template(conv["root"] / "behave" / "objects", "boxsmall")
    parts = [common.ObjectPart(tmpl, seq.obj_rot, seq.obj_pos)]
    wr = seq.joints[:, list(body.HAND_JOINTS)]
    c, mv = common.contact_labels(wr, seq.obj_pos, seq.obj_rot, common.surface_distance(wr, parts), 30.0)
    np.testing.assert_array_equal(seq.contact, c)
    np.testing.assert_array_equal(seq.obj_moving, mv)
    np.testing.assert_array_equal(seq.foot_contact, common.foot_contact_labels(seq.joints, 30.0))


def test_layout_without_sequences_level(tmp_path):
    write_behave(tmp_path, sequences_level=False, names=["Date03_Sub03_toolbox"])
    dirs = behave.find_sequences(tmp_path)
    assert [d.name for d in dirs] == ["Date03_Sub03_toolbox"]
    (mo,) = behave.read_recording(dirs[0], tmp_path / "objects", None, {})
    a, b = BEHAVE_OBJ_LAG
    assert mo.n_frames == BEHAVE_RECORDINGS["Date03_Sub03_toolbox"][0] - a - b
    assert mo.smpl.gender == "female" and mo.smpl.pose.shape == (mo.n_frames, 52, 3)
    assert mo.up == "-y" and mo.parts == [] and mo.object == "toolbox" and mo.subject == "Sub03"


def test_template_centred_on_simplified_mesh(conv):
    objs = conv["root"] / "behave" / "objects"
    v, _ = box_mesh((0.1, 0.08, 0.12), BOXSMALL_PLY_CENTER)
    np.testing.assert_allclose(behave.load_template(objs, "boxsmall"), v - BOXSMALL_PLY_CENTER, atol=1e-6)
    chair = behave.load_template(objs, "chairwood")  # only the .obj: centred on itself
    np.testing.assert_allclose(chair.mean(0), 0.0, atol=1e-9)
    assert behave.load_template(objs, "toolbox") is None


def test_frame_times_parsing():
    np.testing.assert_allclose(behave.parse_frame_times(np.array([frame_time_str(3.0), "t0003.033"]), "x"),
                               [3.0, 3.033])
    np.testing.assert_allclose(behave.parse_frame_times(np.array([b"t0010.500"]), "x"), [10.5])
    np.testing.assert_allclose(behave.parse_frame_times(np.array([1.0, 2.0]), "x"), [1.0, 2.0])
    with pytest.raises(ValueError, match="frame_times"):
        behave.parse_frame_times(np.array(["frame3"]), "f.npz")
    assert common.contiguous_runs(np.array([0, 1, 2, 4, 5]) / 30.0, 30.0) == [(0, 3), (3, 5)]
    assert behave.base_name("Date01_Sub01_boxsmall_hand_part2") == "Date01_Sub01_boxsmall_hand"
