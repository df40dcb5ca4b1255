"""Issue 31, importer: the CMU MotionBuilder-friendly rig (zero-length bones) with the defaults,
``--rest auto`` on degenerate rigs (a recorded fallback or a one-line refusal, never a numeric
error), and the jump cut (a bind pose in frame 0, a spliced take, a glitch) recorded in
``manifest["clips"][name]["dropped_frames"]`` and printed by ``imuhoi convert bvh``."""

from __future__ import annotations

import dataclasses
import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from imuhoi_jax.model import body
from imuhoi_jax.io import bvh
from imuhoi_jax import cli
from imuhoi_jax.motion import rest_pose
from imuhoi_jax.io.convert import bvh as convert_bvh
from imuhoi_jax.io.convert.common import forward_kinematics_np
from imuhoi_jax.motion.synth_motion import angle_of
from test_bvh import _fk_err

FIXTURES = Path(__file__).parent / "fixtures" / "bvh"
CC = FIXTURES / "cmu_005_15_cut.bvh"
MB = FIXTURES / "cmu_mb_005_15_cut.bvh"
# the release's joints at their parent's place (the issue lists all but the thumbs)
MB_ZERO = {"LHipJoint", "RHipJoint", "LowerBack", "Neck", "LeftShoulder", "RightShoulder", "LeftFingerBase",
           "RightFingerBase", "LThumb", "RThumb"}
TARGET_FK_M = 1e-4  # the target: the MotionBuilder-style fixture within 1e-4 m of its own FK
ROOT_STEP_M = 0.3  # the target: no root step over 0.3 m per output frame


def _cli(capsys, *argv) -> tuple[int, str, str]:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning (0/0, an SVD on NaN) fails the test
        rc = cli.main(["convert", "bvh", "--quiet", *map(str, argv)])
    out = capsys.readouterr()
    return rc, out.out, out.err


def _manifest(out) -> dict:
    return json.loads((Path(out) / "manifest.json").read_text())


def _root_steps(out) -> float:
    steps = [np.linalg.norm(np.diff(np.load(p)["root"], axis=0), axis=-1).max() for p in Path(out).glob("*.npz")]
    return float(max(steps))


# ---------------------------------------------------------------- MotionBuilder-friendly CMU rig
def test_mb_fixture_is_in_the_release_layout():
    c = bvh.read_bvh(MB)
    joints = [n for n, e in zip(c.names, c.end_site) if not e]
    assert len(joints) == 31 and c.names[0] == "Hips" and c.fps == 120.0
    assert {n for n, e, o in zip(c.names, c.end_site, c.offsets) if not e and not np.any(o)} == MB_ZERO | {"Hips"}
    assert c.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
    assert all(ch == ("Zrotation", "Yrotation", "Xrotation") for ch, e in zip(c.channels[1:], c.end_site[1:]) if not e)
    assert bvh.detect_skeleton(c) == "cmu"
    r = bvh.retarget(c)
    assert r["info"]["units"].startswith("cmu")
    assert 1.4 < r["joints"][0, 15, 1] < 1.9  # the head joint of a standing adult, in metres


@pytest.mark.parametrize("extra", [(), ("--skeleton", "cmu")])
def test_mb_fixture_converts_with_the_defaults_within_1e4_m(tmp_path, capsys, extra):
    rc, out, err = _cli(capsys, "--root", MB, "--out", tmp_path / "o", *extra)
    assert rc == 0, err
    info = _manifest(tmp_path / "o")["clips"]["cmu_mb_005_15_cut"]
    assert info["rest"].startswith("auto: T-pose solved") and "rest_fallback" not in info
    assert info["rest_solve"]["zero_length"] == ["left_wrist", "right_wrist"]
    assert info["fk_err_max_m"] < TARGET_FK_M and info["dropped_frames"] == []
    # the package's JAX FK of the result against the BVH's own FK (independent of retarget)
    c = bvh.read_bvh(MB)
    assert _fk_err(c, bvh.retarget(c)) < TARGET_FK_M


def test_mb_fixture_gives_back_the_motion_it_was_made_from():
    """The fixture carries SMPL world rotations of the real clip (make_cmu_mb_fixture.py): the
    solved rest brings the legs and spine back; the wrists (merged with the forearm, their bone to
    the hand has no length) keep their rotation angle relative to the forearm exactly."""
    src = bvh.retarget(bvh.read_bvh(CC), skeleton="cc", fps=120.0)
    G0, _ = forward_kinematics_np(src["offsets"], src["pose"], src["root"])
    r = bvh.retarget(bvh.read_bvh(MB), fps=120.0)
    T = len(r["pose"])
    d = np.degrees(angle_of(np.swapaxes(G0[:T], -1, -2) @ r["global_rot"]))
    J = body.JOINT_NAMES.index
    for n in ("left_hip", "right_hip", "left_knee", "right_knee"):
        assert d[:, J(n)].max() < 1.0, (n, d[:, J(n)].max())
    for n in ("pelvis", "spine1", "spine2", "spine3", "neck", "head"):
        assert d[:, J(n)].max() < 3.0, (n, d[:, J(n)].max())
    for n in ("left_wrist", "right_wrist"):
        np.testing.assert_allclose(np.degrees(angle_of(r["pose"][:, J(n)])),
                                   np.degrees(angle_of(src["pose"][:T, J(n)])), atol=0.01)


# ------------------------------------------------------------------ --rest auto on degenerate rigs
def _mb_with(tmp_path, zero=(), name="degenerate.bvh"):
    c = bvh.read_bvh(MB)
    c.offsets = c.offsets.copy()
    for j in zero:
        c.offsets[c.index(j)] = 0.0
    return bvh.write_bvh(tmp_path / "in" / name, c)


def test_solve_tpose_names_the_joint_of_a_zero_length_limb():
    c = bvh.read_bvh(MB)
    c.offsets = c.offsets.copy()
    c.offsets[c.index("LeftHand")] = 0.0  # the left forearm has no length
    idx = bvh.resolve_map(c, bvh.SKELETONS["cmu"])
    with pytest.raises(rest_pose.RestSolveError, match="left_elbow") as e:
        rest_pose.solve_tpose(c, idx)
    assert e.value.joint == "left_elbow"


def test_rest_auto_falls_back_with_a_recorded_reason(tmp_path, capsys):
    _mb_with(tmp_path, ["LeftHand"])
    rc, out, err = _cli(capsys, "--root", tmp_path / "in", "--out", tmp_path / "o")
    assert rc == 0, err
    info = _manifest(tmp_path / "o")["clips"]["degenerate"]
    assert info["rest_fallback"].startswith("zero pose: the T-pose solve failed at left_elbow")
    assert info["rest"].startswith("auto: zero pose, a fallback")
    assert f"degenerate: --rest auto fell back to the {info['rest_fallback']}" in out
    # the zero pose still reproduces the rig's own joints
    c = bvh.read_bvh(tmp_path / "in" / "degenerate.bvh")
    assert _fk_err(c, bvh.retarget(c)) < TARGET_FK_M


def test_a_zero_length_link_through_a_rotating_joint_converts(tmp_path, capsys):
    """Neck -> Neck1 -> Head all at one place: the neck link (corrected towards the head where a
    rotating joint sits between, bvh.retarget step 3) has no length, so nothing to correct."""
    _mb_with(tmp_path, ["Neck1", "Head"])
    rc, out, err = _cli(capsys, "--root", tmp_path / "in", "--out", tmp_path / "o")
    assert rc == 0, err
    info = _manifest(tmp_path / "o")["clips"]["degenerate"]
    assert info["rest"].startswith("auto: T-pose solved") and info["fk_err_max_m"] < TARGET_FK_M


def test_rest_auto_refuses_a_rig_with_no_height_in_one_line(tmp_path, capsys):
    _mb_with(tmp_path, ["Spine", "Spine1", "Neck1", "Head", "LeftUpLeg", "RightUpLeg", "LeftLeg", "RightLeg",
                        "LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase"])
    rc, out, err = _cli(capsys, "--root", tmp_path / "in", "--out", tmp_path / "o")
    assert rc == 2 and err.strip().count("\n") == 0 and "Traceback" not in err
    assert "'Head' at the feet" in err and "degenerate.bvh:1:" in err
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------------------------ jump cuts
def _cc_variant(tmp_path, name, edit):
    """The real CC clip with its frames edited (``edit(frames, clip) -> frames``), written to in/."""
    c = bvh.read_bvh(CC)
    c.frames = edit(c.frames.copy(), c)
    return bvh.write_bvh(tmp_path / "in" / name, c)


def _bind_pose(frames, c):
    """An iClone / Character Creator export: the rig's T-pose at the origin in frame 0 (the shipped
    CC T-pose), the motion 2.43 m away from frame 1 on."""
    tpose, _ = bvh.rest_frame(c, "cc_tpose")
    frames[:, 0] += 150.0  # cm
    frames[:, 2] += 190.0
    return np.concatenate([tpose, frames])


def test_bind_pose_in_frame_0_is_cut_recorded_and_printed(tmp_path, capsys):
    _cc_variant(tmp_path, "bind.bvh", _bind_pose)
    rc, out, err = _cli(capsys, "--root", tmp_path / "in", "--out", tmp_path / "o")
    assert rc == 0, err
    m = _manifest(tmp_path / "o")
    assert list(m["clips"]) == ["bind"]
    info = m["clips"]["bind"]
    assert info["source_frames"] == [1, 80] and info["n_frames"] == 40
    [(first, last, why)] = info["dropped_frames"]
    assert (first, last) == (0, 0) and "cut at the start" in why and "moves 2.43 m between frames 0 and 1" in why
    assert f"bind: frames 1-80 of {tmp_path / 'in' / 'bind.bvh'} kept" in out
    assert "dropped frames 0-0: cut at the start" in out
    assert _root_steps(tmp_path / "o") < ROOT_STEP_M
    # what is kept is the clip without the bind pose: the same motion as the real file's
    [(clip, _)] = convert_bvh.clips_from_bvh(tmp_path / "in" / "bind.bvh")
    ref, _ = convert_bvh.clip_from_bvh(CC)
    np.testing.assert_allclose(clip.pose, ref.pose, atol=1e-9)
    np.testing.assert_allclose(clip.root, ref.root, atol=1e-9)


def test_spliced_take_splits_the_clip(tmp_path, capsys):
    def splice(frames, c):
        frames[40:, 0] += 100.0  # the second take starts 1 m to the side
        return frames

    _cc_variant(tmp_path, "splice.bvh", splice)
    rc, out, err = _cli(capsys, "--root", tmp_path / "in", "--out", tmp_path / "o")
    assert rc == 0, err
    m = _manifest(tmp_path / "o")
    assert m["splits"]["test"] == ["splice_part1", "splice_part2"]
    p1, p2 = m["clips"]["splice_part1"], m["clips"]["splice_part2"]
    assert p1["source_frames"] == [0, 39] and p2["source_frames"] == [40, 79]
    assert [d[:2] for d in p1["dropped_frames"]] == [[40, 79]] and [d[:2] for d in p2["dropped_frames"]] == [[0, 39]]
    assert "in splice_part2" in p1["dropped_frames"][0][2] and "between frames 39 and 40" in p1["dropped_frames"][0][2]
    assert "splice_part1: frames 0-39" in out and "splice_part2: frames 40-79" in out
    assert _root_steps(tmp_path / "o") < ROOT_STEP_M
    # each part is the retarget of its own frames
    c = bvh.read_bvh(CC)
    parts = convert_bvh.clips_from_bvh(tmp_path / "in" / "splice.bvh")
    for (clip, info), (a, b) in zip(parts, [(0, 39), (40, 79)]):
        ref = bvh.retarget(bvh.sub_clip(c, a, b), skeleton="cc")
        np.testing.assert_allclose(clip.pose, ref["pose"], atol=1e-9)
        np.testing.assert_allclose(clip.root, ref["root"], atol=1e-9)


def test_parts_keep_the_files_rest_frame(tmp_path):
    """--rest FRAME names a frame of the file, also for a part that does not hold it: the second
    take's rotations are those of the unspliced clip on the same rest (frame 5)."""
    def splice(frames, c):
        frames[40:, 0] += 100.0
        return frames

    p = _cc_variant(tmp_path, "splice.bvh", splice)
    parts = convert_bvh.clips_from_bvh(p, rest=5)
    whole = bvh.retarget(bvh.read_bvh(CC), rest=5)
    assert [i["rest"] for _, i in parts] == ["frame 5 of the file"] * 2
    np.testing.assert_allclose(parts[1][0].pose, whole["pose"][20:40], atol=1e-9)
    np.testing.assert_allclose(parts[0][0].pose, whole["pose"][:20], atol=1e-9)


def test_pose_glitch_in_the_middle_is_cut_and_an_end_bind_pose_too(tmp_path):
    """Frames 30-32 with the right upper arm turned 120 degrees (the hand jumps ~1 m in one frame
    and back), and the rig's T-pose at the origin after the last frame."""
    c = bvh.read_bvh(CC)
    k = c.channel_start[c.index("CC_Base_R_Upperarm")]

    def edit(frames, c):
        frames[30:33, k + 2] += 120.0  # its X rotation channel
        return np.concatenate([frames, bvh.rest_frame(c, "cc_tpose")[0]])

    p = _cc_variant(tmp_path, "glitch.bvh", edit)
    parts = convert_bvh.clips_from_bvh(p)
    assert [i["source_frames"] for _, i in parts] == [[0, 29], [33, 79]]
    drop = parts[0][1]["dropped_frames"]
    assert [d[:2] for d in drop] == [[30, 32], [33, 79], [80, 80]]
    assert drop[0][2].startswith("cut between two jumps: 3 frames")
    assert "relative to the pelvis between frames 29 and 30" in drop[0][2]
    assert "between frames 32 and 33" in drop[0][2]
    assert drop[2][2].startswith("cut at the end: 1 frame")


def test_root_bound_is_9_m_per_s():
    """Analytic: the root held still but for one step of 0.99x / 1.01x the bound between frames 40
    and 41 (60 fps: 0.15 m)."""
    c = bvh.read_bvh(CC)
    info = bvh.retarget(c)["info"]
    assert bvh.ROOT_SPEED_MAX_M_S == 9.0  # docs/real-motion.md
    step_cm = 9.0 * c.frame_time / info["scale_to_m"]
    for k, jumps in ((0.99, 0), (1.01, 1)):
        fr = c.frames.copy()
        fr[:, :3] = fr[0, :3]
        fr[41:, 0] += k * step_cm
        found = bvh.find_jumps(dataclasses.replace(c, frames=fr), info)
        assert [t for t, _ in found] == ([40] * jumps)


def test_no_jump_no_change():
    """A clip without jumps comes out exactly as before (the shipped library and the 46 CMU clips)."""
    [(clip, info)] = convert_bvh.clips_from_bvh(CC)
    ref, ref_info = convert_bvh.clip_from_bvh(CC)
    assert np.array_equal(clip.pose, ref.pose) and np.array_equal(clip.root, ref.root)
    assert info["dropped_frames"] == [] and info["source_frames"] == [0, 79]
    assert info == ref_info | {"dropped_frames": [], "source_frames": [0, 79]}


def test_a_clip_of_jumps_only_is_refused(tmp_path):
    def shake(frames, c):
        frames[::2, 0] += 100.0  # every other frame 1 m to the side
        return frames

    p = _cc_variant(tmp_path, "shake.bvh", shake)
    with pytest.raises(bvh.BVHError, match=r"shake.bvh:1: no part of the clip lasts 0.5 s between jumps"):
        convert_bvh.clips_from_bvh(p)
