"""The retarget's small helpers against independent references (scipy rotations, hand-built
chains): the minimal rotation with its zero-length guard, the rigid-link test and the twist angle.
Written to kill the mutants `experiments/mutation_score.py retarget` found alive (docs/testing.md)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imuhoi_jax.io.bvh_clip import BVHClip
from imuhoi_jax.motion.retarget import ZERO_LEN_M, _min_rot_or_eye, _rigid_link, _twist_angle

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
