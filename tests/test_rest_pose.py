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

from imuhoi_jax.model import body
from imuhoi_jax.io import bvh
from imuhoi_jax.motion import rest_pose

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
    Q = Pr @ bvh.axis_to_y(up).T  # the rest in the Y-up frame the targets are given in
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


def _rotation_ok(R):
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(R) - 1.0) < 1e-12


def test_triad_turns_a_bone_frame_onto_the_target_frame():
    """`_triad(v1, v2, t1, t2)`: a rotation with R v1 along t1 and R v2 in the half plane of t1 and
    t2 (numpy: the angle of R v2 from t1 equals v2's from v1); a line with no direction is a
    `RestSolveError` naming the joint and which line, at the documented thresholds: the first line
    no longer than eps, the second's part across the first no longer than eps 1e-3 + 1e-12 |v2|."""
    rng = np.random.default_rng(0)
    for _ in range(5):
        v1, v2, t1, t2 = rng.normal(size=(4, 3))
        R = rest_pose._triad(v1, v2, t1, t2)
        _rotation_ok(R)
        np.testing.assert_allclose(_unit(R @ v1), _unit(t1), atol=1e-12)
        n = np.cross(t1, t2)  # R v2 lies in the plane of t1, t2, on t2's side of t1
        assert abs(np.dot(R @ v2, n)) < 1e-12 * np.linalg.norm(v2) * np.linalg.norm(n) + 1e-15
        assert np.dot(np.cross(t1, R @ v2), n) > 0
    x, y = np.eye(3)[:2]
    err = rest_pose.RestSolveError
    with pytest.raises(err, match="^left_knee: bone has zero length$"):
        rest_pose._triad(np.zeros(3), y, x, y, 1e-9, "left_knee")
    with pytest.raises(err, match=r"^pelvis: the second line of its bone \(it lies along the first\) has zero length$"):
        rest_pose._triad(2 * x, -3 * x, x, y, 0.0, "pelvis")
    with pytest.raises(err, match=r"^spine3: the second line of its target frame \(it lies along the first\)"):
        rest_pose._triad(x, y, y, 2 * y, 0.0, "spine3")
    # just above the thresholds: solved (a rig's nearly parallel lines still have a direction)
    eps = 1e-3
    _rotation_ok(rest_pose._triad(x, x + 2e-6 * y, x, y, eps, "j"))  # across: 2e-6 > eps 1e-3 = 1e-6
    _rotation_ok(rest_pose._triad(1.01 * eps * x, y, x, y, eps, "j"))
    with pytest.raises(err, match="^j: bone has zero length$"):
        rest_pose._triad(0.99 * eps * x, y, x, y, eps, "j")
    tiny = 1e-4 * (x + 1e-6 * y)  # |v2| 1e-4, across 1e-10: above 1e-12 |v2| = 1e-16
    _rotation_ok(rest_pose._triad(x, tiny, x, y, 0.0, "j"))


@pytest.mark.parametrize("n_frames", [90, 1250])
def test_rest_estimates_use_evenly_spaced_frames(n_frames):
    """The rest solver's estimates read at most MAX_FRAMES-ish frames, evenly spaced (every
    (T // MAX_FRAMES)-th frame): the rig's own FK of exactly those frames."""
    c = bvh.read_bvh(BANDAI_FIXTURES[1])
    reps = -(-n_frames // c.n_frames)
    c.frames = np.tile(c.frames, (reps, 1))[:n_frames]
    G, P = rest_pose._frames(c)
    stride = max(1, n_frames // rest_pose.MAX_FRAMES)
    G_ref, P_ref = bvh.bvh_forward_kinematics(c)
    assert P.shape[0] == len(range(0, n_frames, stride))
    np.testing.assert_allclose(P, P_ref[::stride], atol=1e-9)
    np.testing.assert_allclose(G, G_ref[::stride], atol=1e-12)


def test_up_axis_is_the_signed_axis_of_head_over_ankles():
    """`_up_axis`: the coordinate axis, with its sign, nearest the median head-over-ankles direction,
    whatever the body's size (a 0.5 m figure here) and skipping frames where the head is at the
    ankles; a `RestSolveError` naming the head when it is there in every frame."""
    rng = np.random.default_rng(1)
    idx = list(range(24))
    P = rng.normal(0.0, 0.01, (9, 24, 3))
    P[:, 7], P[:, 8] = (0.1, 0.0, 0.0), (-0.1, 0.0, 0.0)
    P[:, 15] = (0.05, 0.1, -0.5)  # a Z-down file, head 0.5 from the ankles' middle
    P[:3, 15] = (0.0, 0.0, 0.0)  # the head at the ankles' middle: no direction there
    np.testing.assert_array_equal(rest_pose._up_axis(idx, P), [0.0, 0.0, -1.0])
    P[3:, 15] = (0.0, 0.3, 0.1)
    np.testing.assert_array_equal(rest_pose._up_axis(idx, P), [0.0, 1.0, 0.0])
    P[:, 15] = 0.0
    with pytest.raises(rest_pose.RestSolveError, match="^head: the head is at the ankles in every frame: no up axis$"):
        rest_pose._up_axis(idx, P)


HINGE_RANGE_TOL_DEG = 1.0  # recorded range vs the bend angle's range from positions (measured <= 0.6)
_HINGE_BONES = (("left_elbow", 16, 18, 20), ("right_elbow", 17, 19, 21), ("left_knee", 1, 4, 7), ("right_knee", 2, 5, 8))


@pytest.mark.parametrize("path", BANDAI_FIXTURES, ids=lambda p: p.stem)
def test_hinge_range_is_the_bend_range_and_picks_the_axis_source(path):
    """The solve records each hinge's range of motion (degrees away from its straightest frame):
    it is the range of the angle between the two bones, from the rig's own joint positions; a
    hinge that moves HINGE_MIN_RANGE_DEG or more has its axis from the motion, one that hardly
    moves from the hip line."""
    c = bvh.read_bvh(path)
    idx = bvh.resolve_map(c, bvh.SKELETONS["bandai"])
    _, _, info = rest_pose.solve_tpose(c, idx)
    _, P = bvh.bvh_forward_kinematics(c)
    for name, a, b, tip in _HINGE_BONES:
        up, lo = _unit(P[:, idx[b]] - P[:, idx[a]]), _unit(P[:, idx[tip]] - P[:, idx[b]])
        bend = np.degrees(np.arccos(np.clip(np.sum(up * lo, -1), -1.0, 1.0)))
        h = info["hinges"][name]
        assert abs(h["range_deg"] - (bend.max() - bend.min())) < HINGE_RANGE_TOL_DEG, (name, h, bend.max() - bend.min())
        moved = bend.max() - bend.min() >= rest_pose.HINGE_MIN_RANGE_DEG
        owner = {"left_elbow": "left_shoulder", "right_elbow": "right_shoulder", "left_knee": "left_hip",
                 "right_knee": "right_hip"}[name]  # fmt: skip
        if moved:  # the Bandai rig hinges about its joints' y axes: every clip gets the same rest
            assert h["axis_from"] == f"motion, snapped to the {owner} frame's y axis", (name, h)
        else:
            assert h["axis_from"].startswith("hip line"), (name, h)


@pytest.mark.parametrize("path", BANDAI_FIXTURES, ids=lambda p: p.stem)
def test_feet_and_hands_stay_near_their_limb(path):
    """In the retargeted motion no ankle or wrist turns 90 degrees or more from its shin / forearm
    (measured at most 75 on the fixtures); a thigh or arm solved with a flipped flexion axis (the
    hip-line axis of a hinge that hardly moves, as the elderly wave's knees) leaves the foot
    turned about 180 degrees."""
    r = bvh.retarget(bvh.read_bvh(path))
    for j in (7, 8, 20, 21):
        ang = np.degrees(np.linalg.norm(Rotation.from_matrix(r["pose"][:, j]).as_rotvec(), axis=-1))
        assert ang.max() < 90.0, (body.JOINT_NAMES[j], ang.max())
