"""OMOMO converter on a fixture in OMOMO's own format (tests/convert_fixtures.py), plus the
shared pieces it exercises: the Z-up -> Y-up turn, the contact heuristic, windows, splits."""

from __future__ import annotations

import json

import numpy as np
import pytest
from convert_fixtures import CARRY, OMOMO_FPS, fk_np, omomo_reference, rot_x, rot_z, write_omomo

from imuhoi_jax.model import body
from imuhoi_jax import cli
from imuhoi_jax.io import data
from imuhoi_jax.io.convert import common, omomo

TOL_POS = 1e-4  # m: float32 storage of metre-scale positions
TOL_ROT = 1e-5


@pytest.fixture(scope="module")
def conv(tmp_path_factory):
    root = tmp_path_factory.mktemp("omomo")
    seqs = write_omomo(root)
    out = root / "out"
    rc = cli.main(["convert", "omomo", "--root", str(root), "--out", str(out), "--quiet"])
    assert rc == 0
    m = data.load_manifest(out)
    loaded = {n: data.load_sequence(out / f"{n}.npz") for n in data.manifest_names(m)}
    return {"root": root, "out": out, "seqs": seqs, "manifest": m, "loaded": loaded}


def test_manifest_splits_by_subject(conv):
    m = conv["manifest"]
    assert m["name"] == "omomo" and m["fps"] == 30.0 and "created_by" in m and m["source"]
    s = m["splits"]
    assert sorted(s["test"]) == ["sub16_vacuum_000", "sub17_smallbox_000"]
    train_subjects = {"sub1_largebox_000", "sub2_monitor_000", "sub3_smallbox_001", "sub4_largebox_002",
                      "sub5_smallbox_003"}
    assert set(s["train"]) | set(s["val"]) == train_subjects
    assert len(s["val"]) == 1 and not set(s["val"]) & set(s["train"])
    assert set(conv["loaded"]) == train_subjects | set(s["test"])
    for n, seq in conv["loaded"].items():
        assert seq.fps == 30.0 and seq.dataset == "omomo" and seq.name == n
        assert seq.n_frames == conv["seqs"][n]["trans"].shape[0]
    assert m["sequences"]["sub3_smallbox_001"]["gender"] == "female"  # stored as a 0-d array
    assert m["object_meshes_missing"] == ["monitor"]
    assert conv["loaded"]["sub1_largebox_000"].subject == "sub1"
    assert conv["loaded"]["sub1_largebox_000"].object == "largebox"


def test_conversion_is_deterministic(conv, tmp_path):
    out2 = tmp_path / "again"
    omomo.convert(conv["root"], out2, common.ConvertOptions(progress=False))
    m2 = json.loads((out2 / "manifest.json").read_text())
    assert m2["splits"] == conv["manifest"]["splits"]
    assert m2["sha256"] == conv["manifest"]["sha256"]  # byte-identical files


def test_skeleton_matches_reference_fk(conv):
    for name, seq in conv["loaded"].items():
        ref = omomo_reference(conv["seqs"][name])
        np.testing.assert_allclose(seq.root, ref["root"], atol=TOL_POS)
        np.testing.assert_allclose(seq.joints, ref["joints"], atol=TOL_POS)
        rest = conv["seqs"][name]["rest_offsets"]
        np.testing.assert_allclose(seq.offsets[1:], rest[1:], atol=1e-6)
        # row 0: the rest pelvis stands above the floor, balls of the feet 2 cm up
        _, pr = fk_np(rest, np.tile(np.eye(3), (1, 24, 1, 1)), np.zeros((1, 3)))
        np.testing.assert_allclose(seq.offsets[0], [0, 0.02 - pr[0, :, 1].min(), 0], atol=1e-6)
        # FK-consistent: the project's FK of (offsets, pose, root) reproduces the joints
        g, j = body.forward_kinematics(seq.offsets, seq.pose, seq.root)
        np.testing.assert_allclose(np.asarray(j), seq.joints, atol=TOL_POS)
        np.testing.assert_allclose(np.asarray(g), ref["global_rot"], atol=1e-4)
        np.testing.assert_allclose(seq.pose[:, 22:], np.broadcast_to(np.eye(3), seq.pose[:, 22:].shape), atol=1e-6)


def test_z_up_to_y_up_keeps_handedness(conv):
    """The box circles counter-clockwise about source +Z; after the turn it must circle
    counter-clockwise (right-handed) about +Y, and its height becomes y."""
    seq = conv["loaded"]["sub3_smallbox_001"]
    src = conv["seqs"]["sub3_smallbox_001"]
    com = src["obj_com_pos"]
    np.testing.assert_allclose(seq.obj_pos, np.stack([com[:, 0], com[:, 2], -com[:, 1]], 1), atol=TOL_POS)
    np.testing.assert_allclose(seq.obj_pos[:, 1], 1.0, atol=TOL_POS)  # source height z = 1.0
    c = seq.obj_pos.mean(0)
    turn = np.cross(seq.obj_pos[:-1] - c, seq.obj_pos[1:] - c)
    assert np.all(turn[:, 1] > 0) and np.allclose(turn[:, [0, 2]], 0, atol=1e-4)
    # rotation increments are rotations about +Y by +w/fps
    world = np.einsum("tij,tkj->tik", seq.obj_rot[1:], seq.obj_rot[:-1])  # R_{t+1} R_t^T (world)
    ang = np.arctan2(world[:, 0, 2] - world[:, 2, 0], world[:, 0, 0] + world[:, 2, 2])
    np.testing.assert_allclose(ang, 2.0 / OMOMO_FPS, atol=1e-5)
    np.testing.assert_allclose(world[:, 1, 1], 1.0, atol=1e-6)
    C = common.up_axis_rotation("z")
    np.testing.assert_allclose(seq.obj_rot, C @ src["obj_rot"], atol=TOL_ROT)
    assert np.isclose(np.linalg.det(C), 1.0)


def test_object_imu_on_circle_is_centripetal(conv):
    seq = conv["loaded"]["sub3_smallbox_001"]
    w, r, f, n = 2.0, 0.3, OMOMO_FPS, 4
    t = np.arange(seq.n_frames) / f
    radial = np.stack([np.cos(w * t), np.zeros_like(t), -np.sin(w * t)], 1)  # (cos, sin) in Y-up
    # exact value of the n = 4 smoothed second difference on a circle
    expect = r * (2 * np.cos(w * n / f) - 2) * f**2 / n**2 * radial
    np.testing.assert_allclose(seq.obj_imu_acc[n:-n], expect[n:-n], atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(seq.obj_imu_acc[n:-n], axis=1), r * w**2, rtol=0.02)
    np.testing.assert_allclose(seq.obj_imu_ori, seq.obj_rot, atol=1e-6)


def test_body_imus_from_joints(conv):
    seq = conv["loaded"]["sub1_largebox_000"]
    f, n = seq.fps, 4
    p = seq.joints[:, list(body.IMU_JOINTS_POS)].astype(np.float64)
    a = (p[:-2 * n] + p[2 * n:] - 2 * p[n:-n]) * f**2 / n**2
    np.testing.assert_allclose(seq.imu_acc[n:-n], a, atol=0.02)  # float32 joints, f^2/n^2 = 56
    g, _ = body.forward_kinematics(seq.offsets, seq.pose, seq.root)
    np.testing.assert_allclose(seq.imu_ori, np.asarray(g)[:, list(body.IMU_JOINTS_ORI)], atol=1e-5)


def test_contact_labels_from_the_heuristic(conv):
    carry = conv["loaded"]["sub1_largebox_000"]
    a, b = CARRY
    want = np.zeros(carry.n_frames, bool)
    want[a + 1:b] = True  # the box starts moving at a + 1 (backward difference), stops after b - 1
    np.testing.assert_array_equal(carry.contact[:, 1], want)
    np.testing.assert_array_equal(carry.contact[:, 0], False)
    np.testing.assert_array_equal(carry.obj_moving, want)
    circle = conv["loaded"]["sub3_smallbox_001"]
    assert not circle.contact.any() and circle.obj_moving.all()
    # still body, sliding (not rotating) box: feet planted, box moving
    vac = conv["loaded"]["sub16_vacuum_000"]
    assert vac.obj_moving.all()
    assert conv["loaded"]["sub3_smallbox_001"].foot_contact.all()  # the standing body
    assert not carry.foot_contact.all()  # walking at 0.5 m/s: feet move > 8 mm / frame


def test_contact_heuristic_unit():
    T, fps = 30, 30.0
    t = np.arange(T)
    obj = np.stack([0.01 * t, np.ones(T), np.zeros(T)], 1)  # 1 cm / frame
    R = np.tile(np.eye(3), (T, 1, 1))
    wr = np.stack([obj + [5.0, 0, 0], obj + [0.05, 0, 0]], 1)  # left far, right rides along
    dist = np.linalg.norm(wr - obj[:, None], axis=-1)
    c, mv = common.contact_labels(wr, obj, R, dist, fps)
    assert mv.all() and c[:, 1].all() and not c[:, 0].any()
    # the same geometry with a static object: no contact
    still = np.tile(obj[:1], (T, 1))
    c, mv = common.contact_labels(wr, still, R, np.linalg.norm(wr - still[:, None], axis=-1), fps)
    assert not mv.any() and not c.any()
    # near but moving the other way: velocity similarity < 0 -> only the distance term (< 0.4)
    wr2 = np.stack([wr[:, 0], obj[::-1] + [0.05, 0, 0]], 1)
    d2 = np.full((T, 2), 0.05)
    c, _ = common.contact_labels(wr2, obj, R, d2, fps)
    assert not c[:, 1].any()
    # runs shorter than 3 frames are dropped
    m = np.zeros((10, 1), bool)
    m[2:4], m[5:8] = True, True
    np.testing.assert_array_equal(common.drop_short_segments(m, 3)[:, 0], np.isin(np.arange(10), [5, 6, 7]))
    # thresholds are per 30-fps frame: 0.6 mm / frame at 60 fps is 1.2 mm per 30-fps frame (moving)
    slow = np.stack([0.0006 * np.arange(20), np.zeros(20), np.zeros(20)], 1)
    assert common.object_moving(slow, np.tile(np.eye(3), (20, 1, 1)), 60.0).all()
    assert not common.object_moving(slow, np.tile(np.eye(3), (20, 1, 1)), 30.0).any()


def test_foot_contact_follows_the_ball_of_the_foot():
    # left foot at heel-off: the ankle rises and moves forward 2 cm / frame about a planted
    # ball-of-foot joint; right foot swinging: both its joints move 3 cm / frame
    T, fps = 20, 30.0
    J = np.zeros((T, 24, 3))
    t = np.arange(T)[:, None]
    J[:, 7] = [0.1, 0.1, 0.0] + 0.02 * t * np.array([0.0, 0.5, 1.0])
    J[:, 10] = [0.1, 0.02, 0.15]
    J[:, 8] = [-0.1, 0.1, 0.0] + 0.03 * t * np.array([0.0, 0.0, 1.0])
    J[:, 11] = J[:, 8] + [0.0, -0.08, 0.15]
    fc = common.foot_contact_labels(J, fps)
    assert fc[:, 0].all() and not fc[:, 1].any()
    # 60 fps: 5 mm / frame is 10 mm per 30-fps frame, above the 8 mm threshold
    slide = J.copy()
    slide[:, 10] += 0.005 * t * np.array([0.0, 0.0, 1.0])
    assert not common.foot_contact_labels(slide, 60.0)[:, 0].any()
    assert common.foot_contact_labels(slide, 30.0)[:, 0].all()
    # floor_margin: a still foot 10 cm above its lowest frames is not on the floor
    lift = J.copy()
    lift[T // 2:, 10, 1] += 0.10
    np.testing.assert_array_equal(common.foot_contact_labels(lift, fps)[:, 0], np.arange(T) != T // 2)
    fc = common.foot_contact_labels(lift, fps, floor_margin=0.08)
    np.testing.assert_array_equal(fc[:, 0], np.arange(T) < T // 2)


def test_up_axis_rotations_are_proper():
    for up in common.UP_AXES:
        C = common.up_axis_rotation(up)
        u = np.zeros(3)
        u["xyz".index(up[-1])] = -1.0 if up.startswith("-") else 1.0
        np.testing.assert_allclose(C @ u, [0, 1, 0])
        np.testing.assert_allclose(C.T @ C, np.eye(3))
        assert np.isclose(np.linalg.det(C), 1.0)
    np.testing.assert_allclose(common.up_axis_rotation("z"), rot_x(-np.pi / 2), atol=1e-12)
    np.testing.assert_allclose(common.up_axis_rotation("x"), rot_z(np.pi / 2), atol=1e-12)
    with pytest.raises(ValueError, match="up axis"):
        common.up_axis_rotation("w")


def test_crop_windows_cover_and_respect_lengths():
    for T in (100, 300, 301, 451, 1000, 3001):
        for seed in range(3):
            w = common.crop_windows(T, 30.0, common.stable_rng(seed, "x"), 5.0, 10.0)
            assert w[0][0] == 0 and w[-1][1] == T
            assert all(b0 == a1 for (_, b0), (a1, _) in zip(w[:-1], w[1:]))
            if T > 300:
                assert all(150 <= b - a <= 300 for a, b in w), (T, w)
            else:
                assert w == [(0, T)]
            assert w == common.crop_windows(T, 30.0, common.stable_rng(seed, "x"), 5.0, 10.0)


def test_pick_share_and_group_splits():
    names = [f"s{i}" for i in range(20)]
    keep, val = common.pick_share(names, 0.1, 0, "k")
    assert len(val) == 2 and set(keep) | set(val) == set(names) and not set(keep) & set(val)
    assert (keep, val) == common.pick_share(list(reversed(names)), 0.1, 0, "k")
    items = [common.Item(name=f"r{i}{p}", group=f"r{i}", load=list) for i in range(10) for p in ("", "_part2")]
    sp = common.assign_splits(items, common.ConvertOptions(), "t")
    for i in range(10):
        assert sp[f"r{i}"] == sp[f"r{i}_part2"]
    assert sum(v == "test" for v in sp.values()) == 4  # 2 of 10 groups, 2 recordings each


def test_bad_input_names_file_and_key(tmp_path):
    import joblib

    seq = {"seq_name": "sub1_box_000", "gender": "male", "betas": np.zeros((1, 16)), "trans": np.zeros((5, 3))}
    joblib.dump({0: seq}, tmp_path / "train_diffusion_manip_seq_joints24.p")
    with pytest.raises(ValueError, match=r"train_diffusion_manip_seq_joints24\.p.*missing keys.*root_orient"):
        omomo.convert(tmp_path, tmp_path / "o", common.ConvertOptions(progress=False))
    full = write_omomo(tmp_path / "full")["sub2_monitor_000"]
    full["pose_body"] = full["pose_body"][:, :60]
    joblib.dump({0: full}, tmp_path / "train_diffusion_manip_seq_joints24.p")
    with pytest.raises(ValueError, match=r"'pose_body' has shape \(40, 60\), expected \(40, 63\)"):
        omomo.convert(tmp_path, tmp_path / "o2", common.ConvertOptions(progress=False))
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no train_diffusion"):
        omomo.convert(tmp_path / "empty", tmp_path / "o3")


def test_body_model_places_imus_on_the_mesh(conv, tmp_path):
    """With --body-model the skeleton stays OMOMO's, the body IMUs move to mesh vertices that
    follow the skeleton's pelvis."""
    from convert_fixtures import reference_forward, write_body_models

    write_body_models(tmp_path, kinds=(("SMPLH_MALE.npz", "npz", 7),))
    seq_dict = conv["seqs"]["sub1_largebox_000"]
    meshes = omomo.load_object_parts(conv["root"] / "captured_objects", "largebox")
    mo = omomo.sequence_to_motion(seq_dict, "t", 30.0, meshes, with_model=True)
    seq, info = common.convert_motion(mo, common.ConvertOptions(floor="keep"), common.ModelCache(tmp_path))
    ref = conv["loaded"]["sub1_largebox_000"]
    assert info["body_imu_positions"] == "mesh vertices" and info["body_model"].endswith("SMPLH_MALE.npz")
    np.testing.assert_allclose(seq.joints, ref.joints, atol=1e-6)
    np.testing.assert_allclose(seq.imu_ori, ref.imu_ori, atol=1e-6)
    assert not np.allclose(seq.imu_acc, ref.imu_acc, atol=1e-3)
    # reference: the model posed on frames 26..34 (source Z-up frame), IMU vertices moved by the
    # skeleton-minus-model pelvis offset, turned to Y-up; acceleration at frame 30
    from imuhoi_jax.model import body_model

    model = body_model.load_body_model(tmp_path / "SMPLH_MALE.npz")
    fr = np.arange(26, 35)
    pose = np.zeros((9, 52, 3))
    pose[:, 0] = seq_dict["root_orient"][fr]
    pose[:, 1:22] = seq_dict["pose_body"][fr].reshape(9, 21, 3)
    v, j = reference_forward(model, seq_dict["betas"][0], pose, seq_dict["trans"][fr])
    skel_root = seq_dict["trans"][fr] - seq_dict["trans2joint"]
    p = (v[:, list(body.IMU_VERTICES)] + (skel_root - j[:, 0])[:, None]) @ omomo_reference(seq_dict)["C"].T
    acc = (p[0] + p[8] - 2 * p[4]) * 30.0**2 / 16
    np.testing.assert_allclose(seq.imu_acc[30], acc, atol=0.05)


def test_converted_sequences_run_through_eval(conv, tmp_path):
    """A converted dataset is evaluated end to end by `imuhoi eval` (tiny random-init model; the
    same config and padding as tests/test_evaluate.py, so the compiled program is shared)."""
    tiny = dict(hand_vel_hidden=8, obj_vel_hidden=8, contact_hidden=8, global_hidden=8, poser_hidden=8,
                foot_hidden=8, trunk_hidden=8, fk_hidden=8, gate_hidden=8, hand_vel_layers=1, obj_vel_layers=1,
                poser_layers=1, foot_layers=1, trunk_layers=1, fk_layers=1, fuse_heads=False)  # fmt: skip
    cfg = tmp_path / "model.json"
    cfg.write_text(json.dumps(tiny))
    out = tmp_path / "eval.json"
    rc = cli.main(["eval", "--config", str(cfg), "--data", str(conv["out"]), "--split", "test", "--out", str(out),
                   "--batch-size", "1", "--pad-multiple", "150", "--no-progress"])  # fmt: skip
    assert rc == 0
    res = json.loads(out.read_text())
    assert res["n_sequences"] == len(conv["manifest"]["splits"]["test"])
    for protocol in ("with_root", "without_root"):
        for head in ("fusion", "fk_only", "imu_only"):
            m = res["protocols"][protocol][head]
            assert np.isfinite(m["obj_err_cm"]) and np.isfinite(m["pos_err_cm"])
    assert res["protocols"]["without_root"]["fusion"]["trans_err_cm"] == 0.0
