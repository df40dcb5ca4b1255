"""SMPL-24 forward/inverse kinematics against a numpy loop and analytic cases."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imuhoi_jax.model import body

TOL = 1e-5  # m


def numpy_fk(offsets, pose, root):
    """Reference: a plain loop over the parents in float64."""
    T = pose.shape[0]
    G = np.zeros((T, 24, 3, 3))
    P = np.zeros((T, 24, 3))
    for t in range(T):
        for j in range(24):
            par = body.SMPL_PARENTS[j]
            if par < 0:
                G[t, j], P[t, j] = pose[t, j], root[t]
            else:
                G[t, j] = G[t, par] @ pose[t, j]
                P[t, j] = P[t, par] + G[t, par] @ offsets[j]
    return G, P


@pytest.fixture(scope="module")
def motion():
    rng = np.random.default_rng(0)
    T = 16
    pose = Rotation.random(T * 24, random_state=1).as_matrix().reshape(T, 24, 3, 3)
    root = rng.standard_normal((T, 3))
    return body.default_offsets(1.8), pose, root


@pytest.fixture(scope="module")
def fk_jit():
    return jax.jit(body.forward_kinematics)


def test_tree_constants():
    assert len(body.JOINT_NAMES) == len(body.SMPL_PARENTS) == 24
    assert all(body.SMPL_PARENTS[j] < j for j in range(1, 24))
    assert body.JOINT_NAMES[20] == "left_wrist" and body.JOINT_NAMES[21] == "right_wrist"


def test_fk_matches_numpy_loop(motion, fk_jit):
    offsets, pose, root = motion
    G_ref, P_ref = numpy_fk(offsets.astype(np.float64), pose, root)
    G, P = fk_jit(offsets, pose.astype(np.float32), root.astype(np.float32))
    np.testing.assert_allclose(G, G_ref, atol=TOL)
    np.testing.assert_allclose(P, P_ref, atol=TOL)


def test_fk_analytic_elbow_bend(fk_jit):
    """A 90-degree elbow flexion about the vertical axis puts the wrist one forearm forward."""
    offsets = body.default_offsets(1.75)
    pose = np.tile(np.eye(3, dtype=np.float32), (24, 1, 1))
    le = body.JOINT_NAMES.index("left_elbow")
    pose[le] = Rotation.from_euler("y", -90, degrees=True).as_matrix()  # +x (left) -> +z (front)
    _, P = fk_jit(offsets, pose, offsets[0])
    P = np.asarray(P)
    forearm = np.linalg.norm(offsets[body.JOINT_NAMES.index("left_wrist")])
    np.testing.assert_allclose(P[20] - P[le], [0.0, 0.0, forearm], atol=TOL)
    # the upper arm is unaffected, and the elbow sits where the rest offsets put it
    np.testing.assert_allclose(P[le], offsets[0] + offsets[[3, 6, 9, 13, 16, 18]].sum(0), atol=TOL)


def test_ik_fk_round_trip(motion, fk_jit):
    offsets, pose, root = motion
    G, P = fk_jit(offsets, pose.astype(np.float32), root.astype(np.float32))
    local = body.inverse_kinematics(G)
    np.testing.assert_allclose(local, pose, atol=TOL)
    G2, P2 = fk_jit(offsets, local, root.astype(np.float32))
    np.testing.assert_allclose(G2, G, atol=TOL)
    np.testing.assert_allclose(P2, P, atol=TOL)


def test_fk_vmap_and_batch_shapes(motion, fk_jit):
    offsets, pose, root = motion
    pose = pose.astype(np.float32).reshape(4, 4, 24, 3, 3)
    root = root.astype(np.float32).reshape(4, 4, 3)
    G, P = fk_jit(offsets, pose, root)
    Gv, Pv = jax.vmap(body.forward_kinematics, in_axes=(None, 0, 0))(offsets, pose, root)
    assert P.shape == (4, 4, 24, 3) and G.shape == (4, 4, 24, 3, 3)
    np.testing.assert_allclose(Pv, P, atol=1e-6)


def test_default_body_proportions():
    for h in (1.5, 1.75, 1.95):
        o = body.default_offsets(h)
        _, P = body.forward_kinematics(o, np.tile(np.eye(3, dtype=np.float32), (24, 1, 1)), o[0])
        P = np.asarray(P)
        lowest = P[[10, 11], 1].min()
        assert 0.0 < lowest < 0.03 * h  # ball of the foot just above the floor
        assert 0.88 * h < P[15, 1] < 0.95 * h  # head joint (centre of the head) below the height
        np.testing.assert_allclose(np.linalg.norm(P[4] - P[1]), 0.245 * h, rtol=0.01)  # Winter thigh
        np.testing.assert_allclose(np.linalg.norm(P[20] - P[18]), 0.146 * h, rtol=0.01)  # forearm
        assert P[16, 0] > 0 > P[17, 0]  # left is +x
    np.testing.assert_allclose(body.default_offsets(1.5) / 1.5, body.default_offsets(1.95) / 1.95, atol=1e-6)


def test_fk_jit_twice_no_retrace(motion):
    traces = []

    def fk(o, p, r):
        traces.append(1)
        return body.forward_kinematics(o, p, r)

    f = jax.jit(fk)
    offsets, pose, root = motion
    f(offsets, pose.astype(np.float32), root.astype(np.float32))
    f(offsets + 0.01, pose.astype(np.float32) * 1.0, root.astype(np.float32) + 1.0)
    assert len(traces) == 1


def test_fk_gradient_finite(motion):
    offsets, pose, root = motion
    from imuhoi_jax.geometry import axis_angle_to_matrix

    def loss(aa):
        _, P = body.forward_kinematics(offsets, axis_angle_to_matrix(aa), jnp.zeros(3))
        return jnp.sum(P[20] ** 2)

    gr = jax.grad(loss)(jnp.zeros((24, 3)))
    assert np.all(np.isfinite(gr)) and np.abs(gr).sum() > 0
