"""The retarget's small helpers against independent references (scipy rotations, hand-built
chains, SMPL's proportions): the minimal rotation with its zero-length guard, the rigid-link test,
the twist angle, and the insertion of the joints a sparse rig lacks.
Written to kill the mutants `experiments/mutation_score.py retarget` found alive (docs/testing.md)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imuhoi_jax.io.bvh_clip import BVHClip
from imuhoi_jax.model import body
from imuhoi_jax.motion.retarget import ZERO_LEN_M, _insert_missing, _min_rot_or_eye, _rigid_link, _twist_angle

TOL = 1e-9  # float64 rotation algebra


def _check_min_rot(R, u, v):
    """R u/|u| = v/|v|, and R turns about u x v only (the minimal rotation: angle = the angle u, v)."""
    uh, vh = u / np.linalg.norm(u), v / np.linalg.norm(v)
    np.testing.assert_allclose(R @ uh, vh, atol=TOL)
    rv = Rotation.from_matrix(R).as_rotvec()
    np.testing.assert_allclose(np.linalg.norm(rv), np.arccos(np.clip(uh @ vh, -1, 1)), atol=1e-7)
    np.testing.assert_allclose(np.cross(rv, np.cross(uh, vh)), 0.0, atol=1e-7)


def test_min_rot_or_eye_on_every_frame_kind():
    rng = np.random.default_rng(3)
    u, v = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    R = _min_rot_or_eye(u, v)  # every frame has length: min_rot throughout
    assert R.shape == (6, 3, 3)
    for f in range(6):
        _check_min_rot(R[f], u[f], v[f])
    u2, v2 = u.copy(), v.copy()
    u2[1] = 0.0  # no length in u
    v2[4] = [ZERO_LEN_M, 0.0, 0.0]  # exactly at the bound: no length either (strictly longer counts)
    u2[3] = [0.0, 0.0, ZERO_LEN_M]  # the same bound on u
    u2[5] = [0.0, 2 * ZERO_LEN_M, 0.0]  # just above it: a direction
    R2 = _min_rot_or_eye(u2, v2)
    for f in range(6):
        if f in (1, 3, 4):
            np.testing.assert_array_equal(R2[f], np.eye(3))
        else:
            _check_min_rot(R2[f], u2[f], v2[f])
    R3 = _min_rot_or_eye(np.zeros((2, 4, 3)), rng.normal(size=(2, 4, 3)))  # none has length; batch shape kept
    np.testing.assert_array_equal(R3, np.broadcast_to(np.eye(3), (2, 4, 3, 3)))


def _chain_clip(channels) -> BVHClip:
    """A chain 0 -> 1 -> 2 -> 3 -> 4 with the given channels per joint."""
    n = len(channels)
    return BVHClip(path="c.bvh", names=[f"j{i}" for i in range(n)], parents=[-1] + list(range(n - 1)),
                   offsets=np.ones((n, 3)), channels=[tuple(c) for c in channels], end_site=[False] * n,
                   frames=np.zeros((1, sum(map(len, channels)))), frame_time=1 / 30)  # fmt: skip


@pytest.mark.parametrize("between,rigid", [
    ([(), ()], True),  # no channels between: one rigid segment
    ([(), ("Zrotation", "Xrotation", "Yrotation")], False),  # a joint that rotates
    ([("Xposition",), ()], False),  # a joint that translates
    ([("Yrotation",), ("Zposition",)], False),
])  # fmt: skip
def test_rigid_link(between, rigid):
    rot = ("Zrotation", "Xrotation", "Yrotation")
    clip = _chain_clip([("Xposition", "Yposition", "Zposition") + rot, rot, *between, rot])
    assert _rigid_link(clip, 4, 1) is rigid
    assert _rigid_link(clip, 2, 1) is True  # a direct child: nothing between
    assert _rigid_link(clip, 4, 3) is True


def test_twist_angle_is_the_twist_of_swing_after_twist():
    """Q = S T, T a turn of theta about d, S a swing about an axis normal to d: the twist is theta,
    in (-pi, pi], whatever the quaternion's sign."""
    rng = np.random.default_rng(5)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    n = np.cross(d, rng.normal(size=3))
    n /= np.linalg.norm(n)
    theta = np.array([0.0, 0.3, -1.2, 2.5, -3.0, 3.1, np.pi - 1e-6])
    swing = np.array([0.0, 0.7, -1.1, 0.4, 2.0, -0.2, 0.9])
    Q = Rotation.from_rotvec(swing[:, None] * n).as_matrix() @ Rotation.from_rotvec(theta[:, None] * d).as_matrix()
    got = _twist_angle(Q, d)
    assert got.shape == theta.shape
    np.testing.assert_allclose(got, theta, atol=1e-6)
    np.testing.assert_allclose(_twist_angle(Q.reshape(7, 1, 3, 3), d), theta[:, None], atol=1e-6)  # batch dims
    big = Rotation.from_rotvec(np.array([[4.0]]) * d).as_matrix()[0]  # 4 rad: -(2 pi - 4)
    np.testing.assert_allclose(_twist_angle(big, d), 4.0 - 2 * np.pi, atol=1e-9)


# ------------------------------------------------------------------------------ sparse rigs
D_DEF = body.default_offsets(1.75).astype(np.float64)  # SMPL's proportions (what the insertion uses)
L = np.linalg.norm(D_DEF, axis=-1)


def _sparse(missing, P, seed=0, T=3):
    """_insert_missing's inputs for a rig whose rest joint positions are P (24, 3) and which lacks
    ``missing``: idx, nearest mapped ancestors, offsets from them, random global rotations."""
    idx = [None if j in missing else j for j in range(24)]
    rpar = [-1] * 24
    for j in range(1, 24):
        a = body.SMPL_PARENTS[j]
        while idx[a] is None:
            a = body.SMPL_PARENTS[a]
        rpar[j] = a
    off_red = np.array([np.zeros(3) if j == 0 or idx[j] is None else P[j] - P[rpar[j]] for j in range(24)])
    Gs = Rotation.random(T * 24, random_state=seed).as_matrix().reshape(T, 24, 3, 3)
    return Gs, off_red, idx, rpar


def _rest(seed=1):
    """Rig rest positions: SMPL's tree with each bone's length and direction perturbed."""
    rng = np.random.default_rng(seed)
    off = D_DEF * rng.uniform(0.8, 1.3, (24, 1)) + rng.normal(0, 0.01, (24, 3))
    P = np.zeros((24, 3))
    for j in range(1, 24):
        P[j] = P[body.SMPL_PARENTS[j]] + off[j]
    return P


def _rodrigues(axis, angle):
    return Rotation.from_rotvec(np.asarray(angle)[..., None] * axis).as_matrix()


def test_missing_joints_in_a_chain_sit_at_smpl_shares_and_share_the_twist():
    """Left elbow and wrist missing, shoulder and hand mapped: both sit on the shoulder-hand line at
    SMPL's length shares, and the hand's twist about that line relative to the shoulder is shared
    out in the same proportions (the only mapped joint hanging from them)."""
    P = _rest()
    Gs, off_red, idx, rpar = _sparse({18, 20}, P)
    d0 = (P[22] - P[16]) / np.linalg.norm(P[22] - P[16])
    theta0 = np.array([0.4, -1.1, 2.0])
    Gs[:, 22] = Gs[:, 16] @ _rodrigues(d0, theta0)  # the hand: a pure twist of the shoulder's frame
    G, off, names = _insert_missing(Gs, off_red, idx, rpar)
    assert names == ["left_elbow", "left_wrist"]
    f18 = L[18] / (L[18] + L[20] + L[22])
    f20 = L[20] / (L[20] + L[22])
    R18 = P[16] + f18 * (P[22] - P[16])
    R20 = R18 + f20 * (P[22] - R18)
    np.testing.assert_allclose(off[18], R18 - P[16], atol=TOL)
    np.testing.assert_allclose(off[20], R20 - R18, atol=TOL)
    np.testing.assert_allclose(off[22], P[22] - R20, atol=TOL)
    np.testing.assert_allclose(G[:, 18], Gs[:, 16] @ _rodrigues(d0, f18 * theta0), atol=1e-9)
    np.testing.assert_allclose(G[:, 20], Gs[:, 16] @ _rodrigues(d0, (f18 + f20 * (1 - f18)) * theta0), atol=1e-9)
    keep = [j for j in range(24) if j not in (18, 20)]
    np.testing.assert_array_equal(G[:, keep], Gs[:, keep])  # the mapped joints' rotations untouched


def test_missing_joints_carrying_several_mapped_joints_take_their_parents_rotation():
    """spine2 and spine3 missing: spine3 carries the neck and both collars, so neither may turn
    (any rotation would move a mapped joint); both sit on the spine1-neck line at SMPL's shares."""
    P = _rest(2)
    Gs, off_red, idx, rpar = _sparse({6, 9}, P)
    G, off, names = _insert_missing(Gs, off_red, idx, rpar)
    assert names == ["spine2", "spine3"]
    f6 = L[6] / (L[6] + L[9] + L[12])
    f9 = L[9] / (L[9] + L[12])
    R6 = P[3] + f6 * (P[12] - P[3])
    R9 = R6 + f9 * (P[12] - R6)
    np.testing.assert_allclose(off[6], R6 - P[3], atol=TOL)
    np.testing.assert_allclose(off[9], R9 - R6, atol=TOL)
    for k in (12, 13, 14):  # the mapped joints hanging from spine3 keep their rest positions
        np.testing.assert_allclose(off[k], P[k] - R9, atol=TOL)
    np.testing.assert_array_equal(G[:, 6], Gs[:, 3])
    np.testing.assert_array_equal(G[:, 9], Gs[:, 3])


def _continue(seg, seg_def, child_def):
    """A missing leaf's offset: SMPL's child offset turned from seg_def onto seg, scaled by |seg| / |seg_def|."""
    a, b = seg_def / np.linalg.norm(seg_def), seg / np.linalg.norm(seg)
    axis = np.cross(a, b) / np.linalg.norm(np.cross(a, b))
    return np.linalg.norm(seg) / np.linalg.norm(seg_def) * _rodrigues(axis, np.arccos(np.clip(a @ b, -1, 1))) @ child_def


def test_missing_leaf_after_a_zero_length_bone_continues_the_bone_above():
    """Left hand missing and the rig's forearm of zero length (wrist at the elbow): the hand
    continues the upper arm + forearm of SMPL turned onto the rig's elbow-less bone (shoulder to
    wrist), scaled by its length; it takes the wrist's rotation."""
    P = _rest(3)
    P[20] = P[18]
    P[22] = P[20]  # (unmapped anyway)
    Gs, off_red, idx, rpar = _sparse({22}, P)
    G, off, names = _insert_missing(Gs, off_red, idx, rpar)
    assert names == ["left_hand"]
    np.testing.assert_allclose(off[22], _continue(P[20] - P[16], D_DEF[20] + D_DEF[18], D_DEF[22]), atol=1e-9)
    np.testing.assert_array_equal(G[:, 22], Gs[:, 20])


def test_missing_leaf_with_no_length_above_is_one_error():
    P = _rest(4)
    for j in (3, 6, 9, 13, 16, 18, 20):  # every bone from the pelvis to the left wrist: no length
        P[j] = P[0]
    Gs, off_red, idx, rpar = _sparse({22}, P)
    with pytest.raises(ValueError, match="^left_hand: every bone above it has zero length$"):
        _insert_missing(Gs, off_red, idx, rpar)


def test_a_missing_block_of_leaves_continues_bone_by_bone():
    """Left wrist and hand missing: the wrist continues the forearm, the hand the inserted wrist."""
    P = _rest(5)
    Gs, off_red, idx, rpar = _sparse({20, 22}, P)
    G, off, names = _insert_missing(Gs, off_red, idx, rpar)
    assert names == ["left_wrist", "left_hand"]
    np.testing.assert_allclose(off[20], _continue(P[18] - P[16], D_DEF[18], D_DEF[20]), atol=1e-9)
    np.testing.assert_allclose(off[22], _continue(off[20], D_DEF[20], D_DEF[22]), atol=1e-9)
    np.testing.assert_array_equal(G[:, 20], Gs[:, 18])
    np.testing.assert_array_equal(G[:, 22], Gs[:, 18])


def test_zero_length_merges_reach_down_to_the_pelvis_and_count_the_bound_as_zero():
    """A missing left foot over a leg of no length merges the shin and thigh into the hip bone
    (pelvis to hip); a bone of exactly ZERO_LEN_M counts as no length."""
    P = _rest(6)
    P[4] = P[1]
    P[7] = P[1]
    Gs, off_red, idx, rpar = _sparse({10}, P)
    _, off, _ = _insert_missing(Gs, off_red, idx, rpar)
    np.testing.assert_allclose(off[10], _continue(P[7] - P[0], D_DEF[7] + D_DEF[4] + D_DEF[1], D_DEF[10]), atol=1e-9)
    P = _rest(4)
    P[[0, 3, 6, 9, 13, 16, 18]] = 0.0
    P[20] = [ZERO_LEN_M, 0.0, 0.0]  # the wrist exactly ZERO_LEN_M from everything above it
    Gs, off_red, idx, rpar = _sparse({22}, P)
    with pytest.raises(ValueError, match="^left_hand: every bone above it has zero length$"):
        _insert_missing(Gs, off_red, idx, rpar)
