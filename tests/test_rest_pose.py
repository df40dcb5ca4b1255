"""The T-pose `rest_pose.solve_tpose` builds for rigs whose zero pose is none (the Bandai Namco
fixtures): the arms' bone directions in the solved rest (SMPL's T-pose: along +-X), and their
twist, read from the motion itself: an elbow bends its forearm forward (towards the upper arm's
+Z in SMPL's T-pose frame), and the forearm's frame, which the forearm IMU rides on, has the upper
arm on its bend side. A twist of 180 degrees about the arm (a flipped flexion axis) keeps every joint
position and fails the last two."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imuhoi_jax import body, bvh, rest_pose

BANDAI_FIXTURES = sorted((Path(__file__).parent / "fixtures" / "bvh").glob("bandai_*_cut.bvh"))
# the solved rest puts each bone exactly onto its target (measured: 0.0 on the three fixtures)
REST_DIR_TOL = 1e-9
FLEXED_DEG = 20.0  # frames whose elbow bends more than this show which way it bends
# cosine of the forearm's bend direction with the upper arm's forward axis, every flexed frame of
# every fixture (measured minimum 0.868, the elderly wave's left arm; -0.87 with the axis flipped)
BEND_FORWARD_COS = 0.75
_X, _Y = np.eye(3)[:2]
# (bone owner, its chain child, SMPL's T-pose direction of the bone)
LIMBS = (("left_collar", 16, _X), ("right_collar", 17, -_X), ("left_shoulder", 18, _X), ("right_shoulder", 19, -_X),
         ("left_elbow", 20, _X), ("right_elbow", 21, -_X), ("left_hip", 4, -_Y), ("right_hip", 5, -_Y),
         ("left_knee", 7, -_Y), ("right_knee", 8, -_Y))
ARMS = (("left", 16, 18, 20), ("right", 17, 19, 21))  # (side, shoulder, elbow, wrist)


@pytest.fixture(scope="module", params=BANDAI_FIXTURES, ids=lambda p: p.stem)
def solved(request):
    c = bvh.read_bvh(request.param)
    return c, bvh.retarget(c)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.mark.parametrize("path", BANDAI_FIXTURES, ids=lambda p: p.stem)
def test_solved_tpose_lays_every_limb_bone_on_smpl_tpose(path):
    """FK of the rig at the solved rest, in the Y-up frame: collars, upper arms and forearms along
    +X (left) / -X (right), thighs and shins down, the head above the pelvis."""
    c = bvh.read_bvh(path)
    idx = bvh.resolve_map(c, bvh.SKELETONS["bandai"])
    _, Pr, _ = rest_pose.solve_tpose(c, idx)
    up = np.zeros(3)
    up["xyz".index(bvh.retarget(c)["info"]["up_axis"][-1])] = 1.0
    Q = Pr @ bvh._axis_to_y(up).T  # the rest in the Y-up frame the targets are given in
    for name, child, want in LIMBS:
        j = body.JOINT_NAMES.index(name)
        got = _unit(Q[idx[child]] - Q[idx[j]])
        np.testing.assert_allclose(got, want, atol=REST_DIR_TOL, err_msg=f"{path.stem} {name}")
    np.testing.assert_allclose(_unit(Q[idx[15]] - Q[idx[0]])[[0, 2]], 0.0, atol=0.15)  # head above pelvis


def test_solved_tpose_elbows_bend_forward(solved):
    """In every frame where an elbow bends (> FLEXED_DEG), the forearm leaves the upper arm's line
    towards the upper arm's forward axis (global_rot @ +Z, SMPL's T-pose front), and the elbow's
    local rotation is a positive angle about SMPL's flexion axis (-Y left, +Y right)."""
    c, r = solved
    g, J = r["global_rot"], r["joints"]
    n_flexed = 0
    for side, s, e, w in ARMS:
        up, lo = _unit(J[:, e] - J[:, s]), _unit(J[:, w] - J[:, e])
        flexed = np.degrees(np.arccos(np.clip(np.sum(up * lo, -1), -1.0, 1.0))) > FLEXED_DEG
        across = _unit(lo - np.sum(lo * up, -1, keepdims=True) * up)
        forward = g[:, s] @ np.array([0.0, 0.0, 1.0])
        cos = np.sum(across * forward, -1)[flexed]
        assert cos.min() > BEND_FORWARD_COS, (c.path, side, cos.min())
        axis = np.array([0.0, -1.0 if side == "left" else 1.0, 0.0])
        rv = Rotation.from_matrix(r["pose"][:, e]).as_rotvec()
        assert np.median(rv[flexed] @ axis) > np.radians(FLEXED_DEG) / 2, (c.path, side)
        n_flexed += flexed.sum()
    assert n_flexed >= 60  # the check saw bent elbows


def test_forearm_frame_follows_the_bend(solved):
    """The forearm's own rotation (what its IMU's orientation is made from): in a bent elbow the
    upper arm, seen from the forearm's frame, leans towards that frame's +Z (the forearm turned by
    the flexion angle about -Y / +Y from the upper arm's frame: (-cos, 0, sin) left)."""
    c, r = solved
    g, J = r["global_rot"], r["joints"]
    for side, s, e, w in ARMS:
        up, lo = _unit(J[:, e] - J[:, s]), _unit(J[:, w] - J[:, e])
        flexed = np.degrees(np.arccos(np.clip(np.sum(up * lo, -1), -1.0, 1.0))) > FLEXED_DEG
        back = np.einsum("fji,fj->fi", g[:, e], -up)  # elbow -> shoulder in the forearm's frame
        inward = -1.0 if side == "left" else 1.0
        assert np.all(back[flexed, 2] > 0), (c.path, side)
        # the forearm bone itself is the frame's +-X axis (the FK; twist-blind)
        along = np.einsum("fji,fj->fi", g[:, e], lo)
        np.testing.assert_allclose(along[:, 0], -inward, atol=1e-6)


@pytest.mark.parametrize("path", BANDAI_FIXTURES, ids=lambda p: p.stem)
def test_bandai_zero_pose_is_no_tpose(path):
    """The Bandai rig's zero pose lays every bone along its parent's X axis: the T-pose test says
    no, with its reason, and ``--rest auto`` solves one (the description says so)."""
    c = bvh.read_bvh(path)
    ok, why = rest_pose.zero_pose_is_tpose(c, bvh.resolve_map(c, bvh.SKELETONS["bandai"]))
    assert not ok and why.startswith("the ")
    assert bvh.retarget(c)["info"]["rest"] == f"auto: T-pose solved from the rig (zero pose: {why})"
