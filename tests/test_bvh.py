"""BVH import: parser, Euler conventions (vs scipy), FK (vs an analytic case), retargeting to SMPL-24
(the project's own JAX FK of the result vs the BVH's own FK on real CMU files), round trips,
clean errors on bad files, and ``imuhoi convert bvh``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from imuhoi_jax import body, bvh
from imuhoi_jax.convert.common import Resampler

FIXTURE = Path(__file__).parent / "fixtures" / "bvh" / "cmu_005_15_cut.bvh"
SHARED_MOCAP = Path(__file__).resolve().parents[2] / "shared" / "mocap" / "cmu"
FK_TOL_M = 0.01  # the bound: SMPL FK of the result vs the BVH's own joints, every frame
ROUND_TRIP_TOL_M = 1e-4

TINY = """HIERARCHY
ROOT hip
{
  OFFSET 0 1 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT arm
  {
    OFFSET 1 0 0
    CHANNELS 3 Xrotation Zrotation Yrotation
    End Site
    {
      OFFSET 1 0 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
0 0 0 0 0 0 0 0 0
1 0 0 90 0 0 0 90 0
"""


_FK = jax.jit(lambda off, pose, root: body.forward_kinematics(off, pose, root)[1])


def _project_fk(r, bucket=1024):
    """Joints of a retarget result by the package's JAX FK (independent of bvh.py's numpy FK),
    jitted once per ``bucket`` of frames (clips are padded with identity frames) instead of
    compiling its operations for every clip length."""
    T = len(r["pose"])
    n = -(-T // bucket) * bucket
    pose = np.concatenate([r["pose"], np.broadcast_to(np.eye(3), (n - T, 24, 3, 3))])
    root = np.concatenate([r["root"], np.zeros((n - T, 3))])
    return np.asarray(_FK(r["offsets"], pose, root), np.float64)[:T]


def _bvh_joints(clip, r, fps=30.0):
    """The BVH's own FK of the mapped joints, on the output frames, in the result's frame:
    units, up axis and the result's translation (fitted: one offset for the whole clip)."""
    _, P = bvh.bvh_forward_kinematics(clip)
    P = Resampler(clip.n_frames, clip.fps, fps).positions(P)
    idx = [clip.index(r["info"]["mapped"][n]) for n in body.JOINT_NAMES]
    P = P[:, idx] * r["info"]["scale_to_m"]
    return P - (P[0, 0] - r["joints"][0, 0])


def test_parse_real_file():
    c = bvh.read_bvh(FIXTURE)
    assert c.names[0] == "CC_Base_Hip" and c.parents[0] == -1
    assert c.n_frames == 80 and c.fps == 60.0
    assert c.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
    assert sum(map(len, c.channels)) == c.frames.shape[1]
    assert all(len(ch) == 3 for ch, e in zip(c.channels[1:], c.end_site[1:]) if not e)
    for i, p in enumerate(c.parents):  # parents come first
        assert p < i


@pytest.mark.parametrize("order", ["ZYX", "XYZ", "YXZ", "ZXY", "XZY", "YZX"])
def test_euler_matches_scipy_intrinsic(order):
    rng = np.random.default_rng(0)
    ang = rng.uniform(-170, 170, (50, 3))
    ang[:, 1] = rng.uniform(-85, 85, 50)
    ref = Rotation.from_euler(order.upper(), ang, degrees=True).as_matrix()  # upper case: intrinsic
    np.testing.assert_allclose(bvh.euler_to_matrix(order, ang), ref, atol=1e-12)
    np.testing.assert_allclose(bvh.matrix_to_euler(order, ref), ang, atol=1e-8)


def test_fk_analytic():
    c = bvh.parse_bvh(TINY, "tiny.bvh")
    assert c.names == ["hip", "arm", "arm_end"]
    G, P = bvh.bvh_forward_kinematics(c)
    np.testing.assert_allclose(P[0], [[0, 1, 0], [1, 1, 0], [2, 1, 0]], atol=1e-12)
    # frame 1: root moved +1 in x and turned 90 deg about Z; the arm turned 90 deg about its Z
    # (channel order X Z Y): arm points up (+Y) from the root, its end site along -X from the arm
    np.testing.assert_allclose(P[1], [[1, 1, 0], [1, 2, 0], [0, 2, 0]], atol=1e-12)


def test_retarget_real_file_fk_within_1cm():
    c = bvh.read_bvh(FIXTURE)
    r = bvh.retarget(c)
    assert r["info"]["skeleton"] == "cc" and r["info"]["units"] == "cm" and r["info"]["up_axis"] == "y"
    assert r["pose"].shape == (40, 24, 3, 3)  # 60 -> 30 fps
    err = np.linalg.norm(_project_fk(r) - _bvh_joints(c, r), axis=-1)
    assert err.max() < FK_TOL_M, err.max(0)
    # SMPL conventions: feet at the floor, body facing +Z with its left at +X in the rest offsets
    assert abs(np.percentile(r["joints"][:, [7, 8, 10, 11], 1].min(1), 1) - 0.02) < 1e-6
    assert r["offsets"][1, 0] > 0.05 and r["offsets"][2, 0] < -0.05 and r["offsets"][10, 2] > 0.05
    R = r["pose"]
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-6)


@pytest.mark.skipif(not SHARED_MOCAP.is_dir(), reason="shared/mocap (the CMU clips) not beside the checkout")
def test_retarget_every_shared_clip_within_1cm():
    worst = 0.0
    for p in sorted(SHARED_MOCAP.glob("[0-9]*.bvh")):
        c = bvh.read_bvh(p)
        r = bvh.retarget(c)
        err = float(np.linalg.norm(_project_fk(r) - _bvh_joints(c, r), axis=-1).max())
        assert err < FK_TOL_M, (p.name, err)
        worst = max(worst, err)
    print(f"worst FK error over the shared clips: {1000 * worst:.2f} mm")


def _smpl_motion(T=12, seed=0):
    rng = np.random.default_rng(seed)
    aa = rng.normal(0, 0.4, (T, 24, 3))
    pose = Rotation.from_rotvec(aa.reshape(-1, 3)).as_matrix().reshape(T, 24, 3, 3)
    off = body.default_offsets(1.7).astype(np.float64)
    root = np.cumsum(rng.normal(0, 0.02, (T, 3)), 0) + off[0]
    return off, pose, root


@pytest.mark.parametrize("order", ["ZXY", "XYZ"])
def test_round_trip_smpl_export(tmp_path, order):
    off, pose, root = _smpl_motion()
    clip = bvh.smpl_clip(off, pose, root, fps=30.0, order=order)
    bvh.write_bvh(tmp_path / "m.bvh", clip, precision=8)
    back = bvh.read_bvh(tmp_path / "m.bvh")
    assert back.names == clip.names and back.channels == clip.channels
    np.testing.assert_allclose(back.frames, clip.frames, atol=1e-7)
    r = bvh.retarget(back, floor=False)
    assert r["info"]["skeleton"] == "smpl" and r["info"]["units"] == "m"
    ref = np.asarray(body.forward_kinematics(off, pose, root)[1])
    got = _project_fk(r) - r["joints"][0, 0] + ref[0, 0]
    np.testing.assert_allclose(got, ref, atol=ROUND_TRIP_TOL_M)
    np.testing.assert_allclose(r["pose"][:, 1:], pose[:, 1:], atol=1e-5)


def test_units_and_up_axis_detected(tmp_path):
    """The same motion written in centimetres in a Z-up world comes back as the Y-up metre motion."""
    off, pose, root = _smpl_motion(T=8, seed=1)
    Rx = Rotation.from_euler("x", 90, degrees=True).as_matrix()  # Y-up -> Z-up
    # a Z-up rig: every offset rotated into the Z-up frame, every rotation conjugated
    pz = Rx @ pose @ Rx.T
    clip = bvh.smpl_clip((off @ Rx.T) * 100.0, pz, (root @ Rx.T) * 100.0, fps=30.0)
    bvh.write_bvh(tmp_path / "z.bvh", clip, precision=8)
    r = bvh.retarget(bvh.read_bvh(tmp_path / "z.bvh"), floor=False)
    assert r["info"]["units"] == "cm" and r["info"]["up_axis"] == "z"
    ref = np.asarray(body.forward_kinematics(off, pose, root)[1])
    got = r["joints"] - r["joints"][0, 0] + ref[0, 0]
    np.testing.assert_allclose(got, ref, atol=ROUND_TRIP_TOL_M)


def test_resampling_to_other_rates():
    c = bvh.read_bvh(FIXTURE)
    r = bvh.retarget(c, fps=24.0)
    assert r["pose"].shape[0] == int((c.n_frames - 1) * 24 / 60) + 1
    err = np.linalg.norm(_project_fk(r) - _bvh_joints(c, r, fps=24.0), axis=-1)
    assert err.max() < FK_TOL_M


def test_user_joint_map_and_rest_frame(tmp_path):
    off, pose, root = _smpl_motion(T=6)
    clip = bvh.smpl_clip(off, pose, root, fps=30.0)
    clip.names = [n.upper() if not n.endswith("_end") else n for n in clip.names]
    bvh.write_bvh(tmp_path / "u.bvh", clip)
    m = {n: n.upper() for n in body.JOINT_NAMES}
    (tmp_path / "map.json").write_text(json.dumps(m, indent=1))
    r = bvh.retarget(bvh.read_bvh(tmp_path / "u.bvh"), skeleton=str(tmp_path / "map.json"), floor=False)
    ref = np.asarray(body.forward_kinematics(off, pose, root)[1])
    np.testing.assert_allclose(r["joints"] - r["joints"][0, 0] + ref[0, 0], ref, atol=1e-4)
    # rest = frame 0: frame 0 becomes the rest pose (all global rotations identity... up to the
    # canonical facing), later frames relative to it
    r0 = bvh.retarget(bvh.read_bvh(tmp_path / "u.bvh"), skeleton=str(tmp_path / "map.json"), rest=0, floor=False)
    G0 = r0["global_rot"][0]
    np.testing.assert_allclose(G0, np.broadcast_to(G0[0], G0.shape), atol=1e-5)
    np.testing.assert_allclose(r0["joints"] - r0["joints"][0, 0], r["joints"] - r["joints"][0, 0], atol=1e-4)


# ------------------------------------------------------------------------------- bad input
def _bad(tmp_path, text, name="bad.bvh"):
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(bvh.BVHError) as e:
        bvh.read_bvh(p)
    return str(e.value)


def test_errors_name_file_and_line(tmp_path):
    lines = TINY.splitlines()
    msg = _bad(tmp_path, "\n".join(lines[:-1]) + "\n")  # one frame line missing
    assert msg.startswith(f"{tmp_path / 'bad.bvh'}:") and "truncated" in msg
    msg = _bad(tmp_path, TINY.replace("1 0 0 90 0 0 0 90 0", "1 0 0 90 0 0 0 90"))
    assert ":20:" in msg and "8 values" in msg and "9 channels" in msg
    msg = _bad(tmp_path, TINY.replace("1 0 0 90 0 0 0 90 0", "1 0 0 90 0 zero 0 90 0"))
    assert ":20:" in msg and "'zero' is not a number" in msg
    msg = _bad(tmp_path, TINY.replace("Frame Time: 0.5", "Frame Time: 0"))
    assert ":18:" in msg and "Frame Time" in msg
    msg = _bad(tmp_path, TINY.replace("CHANNELS 3 Xrotation Zrotation Yrotation", "CHANNELS 3 Xrotation Zrotation"))
    assert ":10:" in msg and "unknown channel" in msg  # where the missing name was expected
    msg = _bad(tmp_path, TINY[: TINY.index("MOTION")])
    assert "ends early" in msg


def test_unknown_joint_in_map(tmp_path):
    off, pose, root = _smpl_motion(T=3)
    bvh.write_bvh(tmp_path / "m.bvh", bvh.smpl_clip(off, pose, root, 30.0))
    m = {n: n for n in body.JOINT_NAMES}
    m["left_wrist"] = "LeftHandTypo"
    (tmp_path / "map.json").write_text(json.dumps(m, indent=1))
    with pytest.raises(bvh.BVHError) as e:
        bvh.retarget(bvh.read_bvh(tmp_path / "m.bvh"), skeleton=str(tmp_path / "map.json"))
    line = 1 + next(i for i, s in enumerate(json.dumps(m, indent=1).splitlines()) if "left_wrist" in s)
    assert f"map.json:{line}:" in str(e.value) and "LeftHandTypo" in str(e.value)
    m = {n: n for n in body.JOINT_NAMES} | {"left_pinky": "x"}
    (tmp_path / "map.json").write_text(json.dumps(m))
    with pytest.raises(bvh.BVHError, match="'left_pinky' is not an SMPL joint"):
        bvh.load_joint_map(tmp_path / "map.json")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.integers(0, len(TINY) - 1), junk=st.sampled_from(["", "nan", "1e999", "#", "{", "}", "JOINT", "-"]))
def test_parser_never_crashes(cut, junk):
    """Truncated or corrupted files: a clean BVHError or a valid clip, never another exception."""
    text = TINY[:cut] + junk + TINY[cut + len(junk):] if junk else TINY[:cut]
    try:
        c = bvh.parse_bvh(text, "fuzz.bvh")
    except bvh.BVHError as e:
        assert str(e).startswith("fuzz.bvh:")
        return
    assert np.all(np.isfinite(c.frames)) and c.frames.shape[1] == sum(map(len, c.channels))


def test_cli_convert_bvh(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    (src / "clip.bvh").write_text(FIXTURE.read_text())
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "imuhoi_jax.cli", "convert", "bvh", "--root", str(src), "--out",
                        str(out), "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    from imuhoi_jax import data

    seq = data.load_sequence(out / "clip.npz")
    assert seq.n_frames == 40 and seq.contact.shape == (40, 2)
    assert data.load_manifest(out)["splits"]["test"] == ["clip"]
    # a bad file: one line naming file and line, exit 2, nothing written
    (src / "zbad.bvh").write_text(TINY.replace("Frame Time: 0.5", "Frame Time: 0"))
    out2 = tmp_path / "out2"
    r = subprocess.run([sys.executable, "-m", "imuhoi_jax.cli", "convert", "bvh", "--root", str(src), "--out",
                        str(out2), "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "zbad.bvh:18:" in r.stderr and "Traceback" not in r.stderr
    assert not out2.exists()
