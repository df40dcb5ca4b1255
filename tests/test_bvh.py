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

from imuhoi_jax.model import body
from imuhoi_jax.io import bvh
from imuhoi_jax.io.bvh_file import _depth_first
from imuhoi_jax.io.convert.common import Resampler

FIXTURE = Path(__file__).parent / "fixtures" / "bvh" / "cmu_005_15_cut.bvh"
BANDAI_FIXTURES = sorted((Path(__file__).parent / "fixtures" / "bvh").glob("bandai_*_cut.bvh"))
BANDAI_WALK = Path(__file__).parent / "fixtures" / "bvh" / "bandai_walk_normal_001_cut.bvh"
SHARED_MOCAP = Path(__file__).resolve().parents[2] / "shared" / "mocap" / "cmu"
SHARED_BANDAI = SHARED_MOCAP.parent / "bandai"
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
    units, up axis and the result's translation (fitted: one offset for the whole clip). Joints
    the rig lacks (``info["interpolated"]``) are NaN."""
    _, P = bvh.bvh_forward_kinematics(clip)
    P = Resampler(clip.n_frames, clip.fps, fps).positions(P)
    out = np.full((P.shape[0], 24, 3), np.nan)
    for j, n in enumerate(body.JOINT_NAMES):
        if n in r["info"]["mapped"]:
            out[:, j] = P[:, clip.index(r["info"]["mapped"][n])] * r["info"]["scale_to_m"]
    ax = r["info"]["up_axis"]
    e = np.eye(3)["xyz".index(ax[-1])] * (-1.0 if ax.startswith("-") else 1.0)
    out = out @ bvh.axis_to_y(e).T
    return out - (out[0, 0] - r["joints"][0, 0])


def _fk_err(clip, r, fps=30.0):
    """Max distance between the project's JAX FK of the result and the BVH's own joints it maps."""
    return float(np.nanmax(np.linalg.norm(_project_fk(r) - _bvh_joints(clip, r, fps), axis=-1)))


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


def _convert(src, out, *args):
    """``imuhoi convert bvh --root src --out out --quiet *args`` in a subprocess."""
    return subprocess.run([sys.executable, "-m", "imuhoi_jax.cli", "convert", "bvh", "--root", str(src), "--out",
                           str(out), "--quiet", *args], capture_output=True, text=True, timeout=300)


def test_cli_convert_bvh(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    (src / "clip.bvh").write_text(FIXTURE.read_text())
    out = tmp_path / "out"
    r = _convert(src, out)
    assert r.returncode == 0, r.stderr
    from imuhoi_jax.io import data

    seq = data.load_sequence(out / "clip.npz")
    assert seq.n_frames == 40 and seq.contact.shape == (40, 2)
    assert data.load_manifest(out)["splits"]["test"] == ["clip"]
    # a bad file: one line naming file and line, exit 2, nothing written
    (src / "zbad.bvh").write_text(TINY.replace("Frame Time: 0.5", "Frame Time: 0"))
    out2 = tmp_path / "out2"
    r = _convert(src, out2)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "zbad.bvh:18:" in r.stderr and "Traceback" not in r.stderr
    assert not out2.exists()


# ------------------------------------------------------------ Maya-style and sparse rigs (issue 22)
def _rotvec(R):
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-2] + (3,))


def _six_channels(clip, mode):
    """Every joint with position channels: the Maya-style rig ("replace": the channels hold OFFSET
    below the root, the root's the absolute position) or the additive one ("add": zeros below)."""
    pos = ("Xposition", "Yposition", "Zposition")
    cols, chans = [], []
    for j, (k0, chs) in enumerate(zip(clip.channel_start, clip.channels)):
        if clip.end_site[j]:
            chans.append(())
            continue
        rot = [c for c in chs if c.endswith("rotation")]
        vals = {c: clip.frames[:, k0 + n] for n, c in enumerate(chs)}
        T = clip.n_frames
        if clip.parents[j] < 0:
            p = np.stack([vals[c] for c in pos], 1) + (clip.offsets[j] if mode == "replace" else 0.0)
        else:
            p = np.broadcast_to(clip.offsets[j] if mode == "replace" else np.zeros(3), (T, 3))
        cols.append(np.concatenate([p, np.stack([vals[c] for c in rot], 1)], 1))
        chans.append(pos + tuple(rot))
    return bvh.BVHClip(clip.path, clip.names, clip.parents, clip.offsets, chans, clip.end_site,
                       np.concatenate(cols, 1), clip.frame_time)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 10_000), mode=st.sampled_from(["replace", "add"]))
def test_translation_conventions_detected_and_read(tmp_path_factory, seed, mode):
    """The same motion written with either position-channel convention is detected and comes back
    as the same SMPL motion (bones not doubled)."""
    off, pose, root = _smpl_motion(T=5, seed=seed)
    p = tmp_path_factory.mktemp("tr") / "m.bvh"
    bvh.write_bvh(p, _six_channels(bvh.smpl_clip(off, pose, root, 30.0), mode), precision=8)
    c = bvh.read_bvh(p)
    assert c.translation == mode
    r = bvh.retarget(c, floor=False)
    ref = np.asarray(body.forward_kinematics(off, pose, root)[1])
    np.testing.assert_allclose(r["joints"] - r["joints"][0, 0] + ref[0, 0], ref, atol=ROUND_TRIP_TOL_M)
    assert r["info"]["translation"] == mode


def test_mixed_translation_conventions_refused(tmp_path):
    off, pose, root = _smpl_motion(T=4)
    clip = _six_channels(bvh.smpl_clip(off, pose, root, 30.0), "add")
    j = clip.index("left_knee")  # this joint's channels hold its OFFSET, every other joint's zeros
    k0 = clip.channel_start[j]
    clip.frames[:, k0:k0 + 3] = clip.offsets[j]
    bvh.write_bvh(tmp_path / "mixed.bvh", clip)
    with pytest.raises(bvh.BVHError) as e:
        bvh.read_bvh(tmp_path / "mixed.bvh")
    msg = str(e.value)
    line = 1 + next(i for i, ln in enumerate((tmp_path / "mixed.bvh").read_text().splitlines()) if "JOINT left_hip" in ln)
    assert msg.startswith(f"{tmp_path / 'mixed.bvh'}:{line}:") and "left_knee" in msg and "--translation" in msg
    # forced, it reads (the user decided)
    assert bvh.read_bvh(tmp_path / "mixed.bvh", translation="add").translation == "add"


def _drop_joints(clip, drop):
    """``clip`` without the joints named in ``drop`` (their local rotation must be identity): each
    dropped joint's children hang from its parent at OFFSET sums; a dropped leaf leaves an End Site."""
    keep = [i for i, n in enumerate(clip.names) if n not in drop and not (clip.end_site[i] and clip.names[clip.parents[i]] in drop)]
    new_parent, offs = [], []
    for i in keep:
        p, o = clip.parents[i], clip.offsets[i].copy()
        while p >= 0 and clip.names[p] in drop:
            o += clip.offsets[p]
            p = clip.parents[p]
        new_parent.append(-1 if p < 0 else keep.index(p))
        offs.append(o)
    cols = [clip.frames[:, k0:k0 + len(clip.channels[i])] for i, k0 in zip(range(len(clip.names)), clip.channel_start) if i in keep]
    names, ends, chans = [clip.names[i] for i in keep], [clip.end_site[i] for i in keep], [clip.channels[i] for i in keep]
    # a kept joint that lost all its children gets an End Site along its bone
    for i, n in enumerate(list(names)):
        if not ends[i] and i not in new_parent:
            names.append(f"{n}_end"), new_parent.append(i), offs.append(np.array([0.0, 0.05, 0.0]))
            ends.append(True), chans.append(())
    return _depth_first(bvh.BVHClip("<drop>", names, new_parent, np.asarray(offs), chans, ends,
                                    np.concatenate(cols, 1), clip.frame_time))


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 10_000), drop=st.sets(st.sampled_from(bvh.OPTIONAL_JOINTS), min_size=1))
def test_sparse_rig_joints_land_where_the_rig_puts_them(tmp_path_factory, seed, drop):
    """A rig lacking any of the optional joints (map entries null): every joint it has lands exactly
    where its own FK puts it; the missing ones sit on their segment (middle) or continue their
    parent's bone (leaves), with a pure twist share about the segment."""
    off, pose, root = _smpl_motion(T=6, seed=seed)
    for n in drop:
        pose[:, body.JOINT_NAMES.index(n)] = np.eye(3)
    clip = _drop_joints(bvh.smpl_clip(off, pose, root, 30.0), drop)
    p = tmp_path_factory.mktemp("sparse")
    bvh.write_bvh(p / "s.bvh", clip, precision=9)
    m = {n: (None if n in drop else n) for n in body.JOINT_NAMES}
    (p / "map.json").write_text(json.dumps(m, indent=1))
    c = bvh.read_bvh(p / "s.bvh")
    r = bvh.retarget(c, skeleton=str(p / "map.json"), rest="zero", floor=False)
    assert sorted(r["info"]["interpolated"]) == sorted(drop)
    assert _fk_err(c, r) < 1e-5
    rest = np.zeros((24, 3))
    for j in range(1, 24):
        rest[j] = rest[body.SMPL_PARENTS[j]] + r["offsets"][j]
    for n in drop:
        j = body.JOINT_NAMES.index(n)
        par = body.SMPL_PARENTS[j]
        local = r["pose"][:, j]
        kids = [k for k in range(24) if body.SMPL_PARENTS[k] == j]
        if kids and len([k for k in kids if body.JOINT_NAMES[k] not in drop]) == len(kids) == 1:
            seg = rest[kids[0]] - rest[par]  # on the segment between its neighbours
            np.testing.assert_allclose(np.cross(r["offsets"][j], seg), 0.0, atol=1e-9)
            assert 0 < np.dot(r["offsets"][j], seg) < np.dot(seg, seg)
            rv = _rotvec(local)  # only a twist about the segment
            np.testing.assert_allclose(np.cross(rv, seg / np.linalg.norm(seg)), 0.0, atol=1e-6)


def test_joint_map_null_entries_checked(tmp_path):
    off, pose, root = _smpl_motion(T=3)
    bvh.write_bvh(tmp_path / "m.bvh", bvh.smpl_clip(off, pose, root, 30.0))
    m = {n: n for n in body.JOINT_NAMES} | {"left_elbow": None}
    text = json.dumps(m, indent=1)
    (tmp_path / "map.json").write_text(text)
    line = 1 + next(i for i, s in enumerate(text.splitlines()) if "left_elbow" in s)
    with pytest.raises(bvh.BVHError, match=f"map.json:{line}: 'left_elbow' cannot be null"):
        bvh.load_joint_map(tmp_path / "map.json")
    # wrongly nested: the left collar mapped to a joint that is not below spine3
    m = {n: n for n in body.JOINT_NAMES} | {"left_collar": "left_hip", "left_hip": "left_collar"}
    text = json.dumps(m, indent=1)
    (tmp_path / "map.json").write_text(text)
    with pytest.raises(bvh.BVHError, match=r"map.json:\d+: .* is not below"):
        bvh.retarget(bvh.read_bvh(tmp_path / "m.bvh"), skeleton=str(tmp_path / "map.json"))


# ------------------------------------------------------------------- the Bandai Namco rig (fixtures)
@pytest.mark.parametrize("path", BANDAI_FIXTURES, ids=lambda p: p.stem)
def test_bandai_fixture_retargets_within_1cm(path):
    c = bvh.read_bvh(path)
    assert c.translation == "replace"  # channels hold the whole local translation
    r = bvh.retarget(c)
    info = r["info"]
    assert info["skeleton"] == "bandai" and info["units"] == "cm" and info["up_axis"] == "y"
    assert info["rest"].startswith("auto: T-pose solved") and set(info["interpolated"]) == {"spine2", "left_hand", "right_hand"}
    # its FK against the file's own: tests/test_mutation_kills.py (to 1e-6 m)
    J = r["joints"]
    assert 1.1 < J[0, 15, 1] < 1.7  # head joint of a standing adult, not a doubled skeleton
    assert abs(J[:, [7, 8, 10, 11], 1].min() - 0.02) < 0.005  # feet on the floor (2 cm sole)
    up = J[0, 15] - J[0, 0]
    assert np.degrees(np.arccos(up[1] / np.linalg.norm(up))) < 35.0  # upright (a run leans)


def test_bandai_walk_faces_forward_and_bends_knees_about_x():
    c = bvh.read_bvh(BANDAI_WALK)
    r = bvh.retarget(c)
    pose, g, root = r["pose"], r["global_rot"], r["root"]
    for j in (4, 5):  # knees: >= 90 % of the rotation about SMPL's knee axis
        rv = _rotvec(pose[:, j])
        assert np.abs(rv[:, 0]).sum() >= 0.9 * np.linalg.norm(rv, axis=-1).sum()
        assert np.median(rv[:, 0]) > 0  # flexion is positive about +X (the shin goes back)
    v = np.gradient(root, axis=0)[:, [0, 2]]
    fwd = (g[:, 0] @ np.array([0.0, 0.0, 1.0]))[:, [0, 2]]
    moving = np.linalg.norm(v, axis=-1) * 30 > 0.5
    cos = np.sum(v * fwd, -1)[moving] / np.linalg.norm(v[moving], axis=-1) / np.linalg.norm(fwd[moving], axis=-1)
    assert np.median(cos) > 0.95  # walks where the pelvis faces
    # the left hand on the body's left
    left = np.einsum("fji,fj->fi", g[:, 0], r["joints"][:, 20] - r["joints"][:, 0])
    assert np.median(left[:, 0]) > 0.1
    # the missing hand continues the forearm; spine2 on the spine1-spine3 segment
    np.testing.assert_allclose(np.cross(r["offsets"][22], r["offsets"][20]), 0.0, atol=1e-9)


def test_bandai_read_as_additive_is_refused_not_written():
    """Why the convention matters: forced to add the channels to OFFSET every moving bone is twice
    as long as the rest's; the retarget is refused with what does not fit, never written."""
    c = bvh.read_bvh(BANDAI_WALK, translation="add")
    _, P = bvh.bvh_forward_kinematics(c)
    k, a = c.index("LowerLeg_L"), c.index("Foot_L")
    np.testing.assert_allclose(np.linalg.norm(P[:, a] - P[:, k], axis=-1), 2 * np.linalg.norm(c.offsets[a]), rtol=1e-6)
    with pytest.raises(bvh.BVHError, match=r"misses the rig's own .* position-channel reading \(add"):
        bvh.retarget(c)


# --rest auto on a zero T-pose, and the Bandai zero pose refused as one: tests/test_mutation_kills.py,
# tests/test_rest_pose.py


def test_rest_auto_on_cc_lands_near_the_shipped_tpose():
    """The solved T-pose against a performer's real one (the shipped CC T-pose): pelvis and legs
    within 5 degrees (docs/real-motion.md has every joint over the 46 clips)."""
    c = bvh.read_bvh(FIXTURE)
    ra, rc = bvh.retarget(c, rest="auto"), bvh.retarget(c)
    assert _fk_err(c, ra) < FK_TOL_M
    ang = np.degrees(np.linalg.norm(_rotvec(np.swapaxes(ra["global_rot"][0], -1, -2) @ rc["global_rot"][0]), axis=-1))
    for n in ("pelvis", "left_hip", "right_hip", "left_knee", "right_knee"):
        assert ang[body.JOINT_NAMES.index(n)] < 5.0, (n, ang[body.JOINT_NAMES.index(n)])


def _cmu_mb_clip(T=10, seed=0, unit=bvh.CMU_UNIT_M):
    """A MotionBuilder-friendly CMU rig (LHipJoint, LowerBack, Neck1, LFingers, ... at zero) in CMU's
    1/0.45-inch unit, Y up, carrying SMPL motion."""
    off, pose, root = _smpl_motion(T=T, seed=seed)
    names = {"pelvis": "Hips", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1", "neck": "Neck",
             "head": "Head"}
    for side, S in (("left", "Left"), ("right", "Right")):
        names |= {f"{side}_hip": f"{S}UpLeg", f"{side}_knee": f"{S}Leg", f"{side}_ankle": f"{S}Foot",
                  f"{side}_foot": f"{S}ToeBase", f"{side}_collar": f"{S}Shoulder", f"{side}_shoulder": f"{S}Arm",
                  f"{side}_elbow": f"{S}ForeArm", f"{side}_wrist": f"{S}Hand", f"{side}_hand": f"{S}FingerBase"}
    clip = bvh.smpl_clip(off / unit, pose, root / unit, 30.0, names=[names[n] for n in body.JOINT_NAMES])
    return clip, off, pose, root


def test_cmu_unit_recognised(tmp_path):
    clip, off, pose, root = _cmu_mb_clip()
    bvh.write_bvh(tmp_path / "cmu.bvh", clip, precision=8)
    c = bvh.read_bvh(tmp_path / "cmu.bvh")
    r = bvh.retarget(c, floor=False)
    assert r["info"]["skeleton"] == "cmu" and r["info"]["units"].startswith("cmu")
    ref = np.asarray(body.forward_kinematics(off, pose, root)[1])
    np.testing.assert_allclose(r["joints"] - r["joints"][0, 0] + ref[0, 0], ref, atol=1e-4)
    # under another map the unit is not guessed: the error says what it would be
    m = {n: c.names[c.index(r["info"]["mapped"][n])] for n in body.JOINT_NAMES}
    (tmp_path / "map.json").write_text(json.dumps(m))
    with pytest.raises(bvh.BVHError, match=r"CMU's ASF unit \(1/0.45 inch\) it would be 1\.\d\d m"):
        bvh.retarget(c, skeleton=str(tmp_path / "map.json"))


@pytest.mark.skipif(not SHARED_BANDAI.is_dir(), reason="shared/mocap/bandai not beside the checkout")
def test_retarget_shared_bandai_clips_within_1cm():
    """Every 20th clip of ../shared/mocap/bandai (all 991: experiments/bvh_report.py)."""
    files = sorted(SHARED_BANDAI.glob("dataset-2_*.bvh"))
    assert len(files) == 991
    for p in files[::20]:
        c = bvh.read_bvh(p)
        r = bvh.retarget(c)
        assert r["info"]["skeleton"] == "bandai"
        assert _fk_err(c, r) < FK_TOL_M, p.name


def test_cli_convert_bvh_bandai_and_mixed(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    (src / "walk.bvh").write_text(BANDAI_WALK.read_text())
    out = tmp_path / "out"
    r = _convert(src, out, "--objects", "none")
    assert r.returncode == 0, r.stderr
    from imuhoi_jax.io import data

    clip = data.load_manifest(out)["clips"]["walk"]
    assert clip["skeleton"] == "bandai" and clip["translation"] == "replace"
    assert clip["rest"].startswith("auto") and clip["interpolated"] == ["spine2", "left_hand", "right_hand"]
    assert clip["fk_err_max_m"] < FK_TOL_M
    # a file with mixed conventions: one line naming file and line, exit 2, nothing written
    off, pose, root = _smpl_motion(T=3)
    mixed = _six_channels(bvh.smpl_clip(off, pose, root, 30.0), "add")
    j = mixed.index("head")
    mixed.frames[:, mixed.channel_start[j]:mixed.channel_start[j] + 3] = mixed.offsets[j]
    bvh.write_bvh(src / "zmixed.bvh", mixed)
    out2 = tmp_path / "out2"
    r = _convert(src, out2)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0
    assert "zmixed.bvh:" in r.stderr and "mixed position-channel conventions" in r.stderr and not out2.exists()
    # a rig without a joint that carries an IMU (the left forearm renamed away): refused, one line
    (src / "zmixed.bvh").unlink()
    (src / "walk.bvh").write_text(BANDAI_WALK.read_text().replace("LowerArm_L", "Elbow_L"))
    r = _convert(src, out2)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and not out2.exists()
    assert "walk.bvh:1:" in r.stderr and "'left_elbow'" in r.stderr and "LowerArm_L" in r.stderr


# ------------------------------------------------------------------------------ the module split
BVH_MODULES = ("io/bvh", "io/bvh_clip", "io/bvh_file", "io/bvh_translation", "io/bvh_kinematics", "io/skeletons",
               "motion/bvh_cuts", "motion/retarget", "motion/rest_pose")  # under imuhoi_jax/


def _private_uses(source: str) -> list:
    """``from .m import _x`` and ``m._x`` in ``source`` (a module reaching into another's privates)."""
    import ast

    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.module != "__future__":
            out += [f"line {node.lineno}: from {node.module} import {a.name}" for a in node.names
                    if a.name.startswith("_")]
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.attr.startswith("_") \
                and not node.attr.startswith("__") and node.value.id not in ("self", "np"):
            out.append(f"line {node.lineno}: {node.value.id}.{node.attr}")
    return out


def test_private_uses_reader():
    src = "from . import a\nfrom .b import _c, d\nx = a._e + a.f + np._g\ndef f(self):\n    return self._h\n"
    assert _private_uses(src) == ["line 2: from b import _c", "line 3: a._e"]


def test_bvh_modules_use_only_each_others_public_names():
    """The BVH modules (and rest_pose, which once took bvh's ``_axis_to_y`` and ``_fk_from_local``)
    import no private name from one another and reach into no module's privates."""
    root = Path(bvh.__file__).parents[1]
    found = {m: _private_uses((root / f"{m}.py").read_text()) for m in BVH_MODULES}
    assert not any(found.values()), {m: f for m, f in found.items() if f}
