"""BVH import checks at the precision the code reaches (issue 31 item 6): each test here fails
under a small change to the BVH retarget (imuhoi_jax/motion/retarget.py) that the rest of the suite let through (named per test).

References are independent of bvh.py's own FK: SMPL forward kinematics in a few lines of numpy
below, body.default_offsets' proportions, and the input motion itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imuhoi_jax.model import body
from imuhoi_jax.io import bvh, data
from imuhoi_jax import cli

FIXTURES = Path(__file__).parent / "fixtures" / "bvh"
BANDAI_FIXTURES = sorted(FIXTURES.glob("bandai_*_cut.bvh"))
# SMPL FK of a Bandai fixture's retarget vs the file's own joints (measured: 1.85e-7 m at most
# over the three fixtures, float64 rounding of cm and degrees through the rest solve)
BANDAI_FK_TOL_M = 1e-6
SMPL_DIR = body.default_offsets(1.75).astype(np.float64)  # SMPL's proportions (the fill-in's reference)


def _smpl_fk(offsets, pose, root):
    """Joints (T, 24, 3) of local rotations pose (T, 24, 3, 3), offsets (24, 3), root (T, 3)."""
    G = np.empty_like(pose)
    P = np.empty(pose.shape[:2] + (3,))
    for j, p in enumerate(body.SMPL_PARENTS):
        if p < 0:
            G[:, j], P[:, j] = pose[:, j], root
        else:
            G[:, j] = G[:, p] @ pose[:, j]
            P[:, j] = P[:, p] + G[:, p] @ offsets[j]
    return P


def _rig_joints(c, r):
    """The file's own joints (its FK, metres, Y up as the Bandai files are) of the SMPL joints the
    rig has, translated onto the result's pelvis at frame 0. -> (joint ids, (T, n, 3))."""
    assert r["fps"] == c.fps and r["info"]["up_axis"] == "y"  # no resampling, no axis change
    _, P = bvh.bvh_forward_kinematics(c)
    ids = [j for j, n in enumerate(body.JOINT_NAMES) if n in r["info"]["mapped"]]
    Q = np.stack([P[:, c.index(r["info"]["mapped"][body.JOINT_NAMES[j]])] for j in ids], 1) * r["info"]["scale_to_m"]
    return ids, Q - Q[0, 0] + r["joints"][0, 0]


@pytest.fixture(scope="module", params=BANDAI_FIXTURES, ids=lambda p: p.stem)
def bandai(request):
    c = bvh.read_bvh(request.param)
    return c, bvh.retarget(c)


def test_bandai_fixture_retargets_to_its_own_fk(bandai):
    """Every mapped joint of the SMPL result (numpy FK of pose, offsets, root) on the rig's own
    joint, every frame, within BANDAI_FK_TOL_M (was 1 cm in test_bvh.py)."""
    c, r = bandai
    ids, Q = _rig_joints(c, r)
    err = np.linalg.norm(_smpl_fk(r["offsets"], r["pose"], r["root"])[:, ids] - Q, axis=-1)
    assert err.max() < BANDAI_FK_TOL_M, err.max()
    assert r["info"]["fk_err_max_m"] < BANDAI_FK_TOL_M  # what the manifest records


def test_missing_hand_continues_the_forearm_at_smpl_proportions(bandai):
    """Kills: halving the inserted leaf bone in ``retarget._insert_missing`` (8.2 -> 4.1 cm). The Bandai
    rig has no hand joint: the inserted hand bone is SMPL's hand offset turned from SMPL's
    forearm onto the rig's and scaled by the forearm's length, so its length is the rig's forearm
    times SMPL's hand / forearm ratio (8.24 cm here) and it makes SMPL's angle with the forearm."""
    _, r = bandai
    assert {"left_hand", "right_hand"} <= set(r["info"]["interpolated"])
    off = r["offsets"]
    for hand, wrist in ((22, 20), (23, 21)):
        want = np.linalg.norm(off[wrist]) * np.linalg.norm(SMPL_DIR[hand]) / np.linalg.norm(SMPL_DIR[wrist])
        np.testing.assert_allclose(np.linalg.norm(off[hand]), want, rtol=1e-9)
        cos = lambda a, b: np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b)  # noqa: E731
        np.testing.assert_allclose(cos(off[hand], off[wrist]), cos(SMPL_DIR[hand], SMPL_DIR[wrist]), atol=1e-9)
    assert 0.07 < np.linalg.norm(off[22]) < 0.10  # an adult's hand (wrist to the middle knuckles)
    # the hand takes the wrist's rotation (a leaf: no motion of its own)
    np.testing.assert_allclose(r["pose"][:, 22:24], np.broadcast_to(np.eye(3), r["pose"][:, 22:24].shape), atol=1e-12)


def _smpl_motion(T, seed):
    rng = np.random.default_rng(seed)
    pose = Rotation.from_rotvec(rng.normal(0, 0.4, (T * 24, 3))).as_matrix().reshape(T, 24, 3, 3)
    off = body.default_offsets(1.7).astype(np.float64)
    return off, pose, np.cumsum(rng.normal(0, 0.02, (T, 3)), 0) + off[0]


def test_rest_auto_keeps_a_zero_tpose_exactly():
    """An SMPL export's zero pose is SMPL's T-pose: ``--rest auto`` keeps it, and the result is
    ``--rest zero``'s to the bit and the input motion to float64 rounding (was: within 1 degree)."""
    off, pose, root = _smpl_motion(T=20, seed=3)
    clip = bvh.smpl_clip(off, pose, root, 30.0)
    ra, rz = bvh.retarget(clip, rest="auto", floor=False), bvh.retarget(clip, rest="zero", floor=False)
    assert ra["info"]["rest"] == "auto: zero pose (a T-pose)"
    for k in ("pose", "global_rot", "root", "joints", "offsets"):
        np.testing.assert_array_equal(ra[k], rz[k], err_msg=k)
    np.testing.assert_allclose(ra["pose"], pose, atol=1e-12)
    np.testing.assert_allclose(ra["offsets"][1:], off[1:], atol=1e-12)
    np.testing.assert_allclose(ra["joints"] - ra["joints"][:1, :1] + root[:1, None], _smpl_fk(off, pose, root),
                               atol=1e-12)  # fmt: skip


def test_cli_convert_bvh_translation_is_obeyed(tmp_path, capsys):
    """``imuhoi convert bvh --translation``: forced "replace" on a Maya-style file (what auto
    detects) converts and records the choice as forced; forced "add" doubles the moving bones
    (bvh.read_bvh(translation="add")) and is refused in one line, nothing written."""
    src = tmp_path / "in"
    src.mkdir()
    (src / "walk.bvh").write_text((FIXTURES / "bandai_walk_normal_001_cut.bvh").read_text())
    base = ["convert", "bvh", "--root", str(src), "--objects", "none", "--quiet", "--noise", "clean"]
    assert cli.main(base + ["--out", str(tmp_path / "r"), "--translation", "replace"]) == 0
    clip = data.load_manifest(tmp_path / "r")["clips"]["walk"]
    assert clip["translation"] == "replace" and clip["translation_evidence"] == "forced (--translation)"
    assert clip["fk_err_max_m"] < BANDAI_FK_TOL_M
    capsys.readouterr()
    assert cli.main(base + ["--out", str(tmp_path / "a"), "--translation", "add"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "walk.bvh" in err and "(add, forced (--translation))" in err, err
    assert not (tmp_path / "a").exists()
