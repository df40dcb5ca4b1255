"""Physics cues (issue 30): the rigid-body fit, the latched lever arm, zero-velocity integration,
and their use in the model (run vs step, warm start with zero new columns).

References are analytic: a rigid body with a known lever arm, a foot that steps known distances,
with accelerations made by the project's own synthesis (imu.synthesize_acceleration, the
smoothed second difference of DESIGN 3).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imuhoi_jax.motion import imu
from imuhoi_jax.model import inputs, pipeline as model, physics
from imuhoi_jax.train import loop as train
from tests.test_model import SMALL, assert_outputs_close, np_frames, random_sequence, stream

FPS = 30.0
LEVER_TOL = 3e-3  # m: the latched lever arm of an exactly rigid, well-excited hold
_cues = jax.jit(lambda a, o, oa, oo: physics.phys_sequence(FPS, a, o, oa, oo)[1])


def smooth_rotations(T, seed, rate=1.5):
    """(T, 3, 3) a rotation whose angular velocity (rad/s, ~rate) wanders about every axis."""
    rng = np.random.default_rng(seed)
    w = np.cumsum(rng.normal(0.0, 1.5, (T, 3)), 0)  # the axis wanders: every direction of r is observed
    w = rate * w / np.maximum(np.linalg.norm(w, axis=-1, keepdims=True), 1e-9)
    R = [np.eye(3)]
    for t in range(1, T):
        R.append(Rotation.from_rotvec(w[t] / FPS).as_matrix() @ R[-1])
    return np.stack(R)


def smooth_path(T, seed, scale=0.3):
    rng = np.random.default_rng(seed)
    t = np.arange(T)[:, None] / FPS
    f = rng.uniform(0.3, 1.2, (1, 3))
    return scale * np.sin(2 * np.pi * f * t + rng.uniform(0, 6, (1, 3))) + [0.0, 1.0, 0.0]


def scene(T=240, r=(0.04, -0.07, 0.05), hold=True, seed=0):
    """Raw IMU arrays: the left forearm IMU on a smooth path, the object rigid with it at lever arm
    r (object frame) when ``hold`` (else resting), the right forearm on another path.
    -> (imu_acc (T, 6, 3), imu_ori (T, 6, 3, 3), obj_acc (T, 3), obj_ori (T, 3, 3))."""
    R_O = smooth_rotations(T, seed)
    p_l, p_r = smooth_path(T, seed + 1), smooth_path(T, seed + 2) + [0.4, 0.0, 0.0]
    if hold:
        p_o = p_l + np.einsum("tij,j->ti", R_O, np.asarray(r))
    else:
        R_O = np.tile(np.eye(3), (T, 1, 1))
        p_o = np.tile([0.5, 0.8, 0.5], (T, 1))
    pos = np.zeros((T, 6, 3))
    pos[:, 4], pos[:, 5] = p_l, p_r
    acc = np.stack([imu.synthesize_acceleration(pos[:, i], FPS) for i in range(6)], 1)
    ori = np.tile(np.eye(3), (T, 6, 1, 1))
    ori[:, 4], ori[:, 5] = smooth_rotations(T, seed + 3), smooth_rotations(T, seed + 4)
    return (acc.astype(np.float32), ori.astype(np.float32), imu.synthesize_acceleration(p_o, FPS).astype(np.float32),
            R_O.astype(np.float32))  # fmt: skip


# ------------------------------------------------------------------------ the rigid-body cues
def test_rigid_hold_recovers_the_lever_arm_and_a_small_residual():
    r = np.array([0.04, -0.07, 0.05])
    c = {k: np.asarray(v) for k, v in _cues(*scene(r=r)).items()}
    late = slice(120, 230)  # after the latch filled, before the synthesis' end frames
    np.testing.assert_allclose(c["lever_arm"][late, 0], np.broadcast_to(r, (110, 3)), atol=LEVER_TOL)
    assert c["residual"][late, 0].max() < 0.02  # left carries it
    assert c["residual"][late, 1].min() > 0.3  # the right hand moves otherwise
    assert c["hold"][late, 0].min() > 0.9 and c["hold"][late, 1].max() < 0.5


def test_resting_object_while_the_arms_move_fits_no_hand():
    c = {k: np.asarray(v) for k, v in _cues(*scene(hold=False)).items()}
    late = slice(60, 230)
    assert c["residual"][late].min() > 0.7  # a_O = 0, a_W ≠ 0: nothing of it is explained
    assert c["hold"][late].max() < 0.1
    assert np.abs(c["lever_arm"][late]).max() < 1e-3  # no rotation: nothing accumulates


def test_lever_posterior_is_the_prior_without_evidence_and_the_fit_with_much():
    prior = jnp.array([0.1, 0.0, -0.05])
    got = physics.lever_posterior(jnp.zeros((3, 3)), jnp.zeros(3), prior)
    np.testing.assert_allclose(got, prior, atol=1e-7)
    r = jnp.array([0.02, 0.03, -0.04])
    M = 1e7 * jnp.eye(3)
    r_hat = jnp.linalg.solve(M + physics.LEVER_PRIOR * jnp.eye(3), M @ r)  # what the fit gives for b = M r
    np.testing.assert_allclose(physics.lever_posterior(M, r_hat, prior), r, atol=1e-6)


# ------------------------------------------------------------------------ zero-velocity integration
def walking_ankles(T=300, step=0.7, period=30, stance=12):
    """Two ankles stepping forward along +x alternately: each foot rests for ``stance`` frames then
    swings ``step`` m with a minimum-jerk profile; the other foot is half a period behind.
    -> (T, 2, 3) positions."""
    out = np.zeros((T, 2, 3))
    for f in range(2):
        x, t0 = 0.0, f * period // 2
        for t in range(T):
            ph = (t - t0) % period
            n_done = (t - t0) // period
            swing = period - stance
            if t < t0 or ph < stance:
                s = 0.0
            else:
                u = (ph - stance) / swing
                s = 10 * u**3 - 15 * u**4 + 6 * u**5
            x = step * (max(n_done, 0) + (s if t >= t0 else 0.0))
            out[t, f] = [x, 0.1, 0.1 * (2 * f - 1)]
    return out


def test_zero_velocity_integration_walks_the_feet_distance():
    T = 300
    ank = walking_ankles(T)
    acc = np.zeros((T, 6, 3), np.float32)
    for f in range(2):
        acc[:, 1 + f] = imu.synthesize_acceleration(ank[:, f], FPS)
    ori = np.tile(np.eye(3, dtype=np.float32), (T, 6, 1, 1))
    c = {k: np.asarray(v) for k, v in _cues(acc, ori, np.zeros((T, 3), np.float32), ori[:, 0]).items()}
    disp = np.cumsum(c["foot_vel"] / FPS, 0)[-1]  # (2, 3)
    true = ank[-1] - ank[0]
    # soft rests cut the smoothed acceleration's first and last frames of each swing: 4 % short here
    np.testing.assert_allclose(disp[:, 0], true[:, 0] * 0.96, rtol=0.01)
    assert c["foot_still"].mean() > 0.2  # the stances are found
    # the root (the feet's mean) covers the feet's mean distance
    np.testing.assert_allclose(np.cumsum(c["root_vel"][:, 0] / FPS)[-1], disp[:, 0].mean(), rtol=1e-4)
    assert np.abs(c["root_vel"][:, 1]).max() == 0.0  # the vertical stays with the learned branches
    first_rest = max(int(np.argmax(c["foot_still"][:, f] > 0)) for f in range(2))
    assert c["stride_ready"][:first_rest].max() == 0.0 and c["stride_ready"][first_rest:].min() == 1.0
    assert c["walking"][first_rest + physics.GAIT_WINDOW :].min() == 1.0  # every foot rests and swings
    # standing still on both feet is no gait: the inertial fusion leaves the learned root alone
    still = {k: np.asarray(v) for k, v in _cues(np.zeros_like(acc), ori, np.zeros((T, 3), np.float32), ori[:, 0]).items()}
    assert still["walking"].max() == 0.0 and np.abs(still["root_vel"]).max() == 0.0


# ------------------------------------------------------------------------ in the model
PHYS = dict(phys_contact=True, phys_fk_offset=True, phys_root=True)


@pytest.fixture(scope="module")
def phys_setup():
    cfg = model.ModelConfig(**SMALL, **PHYS)
    params = model.init_params(jax.random.PRNGKey(1), cfg)
    params["stage2"]["inertial_weight"] = jnp.asarray(0.6, jnp.float32)
    seq = random_sequence(90, seed=3)
    init = inputs.init_from_ground_truth(seq)
    jstep = jax.jit(model.step, static_argnums=1)
    return {
        "cfg": cfg, "params": params, "seq": seq, "init": init, "x": inputs.prepare_inputs(seq, cfg, init),
        "step": lambda p, c, f: jstep(p, cfg, c, f), "init_carry": jax.jit(model.init_carry, static_argnums=1),
    }  # fmt: skip


def test_physics_run_matches_step_with_every_switch(phys_setup):
    s = phys_setup
    out = jax.jit(model.run, static_argnums=1)(s["params"], s["cfg"], s["x"], s["init"])
    _, streamed = stream(s, np_frames(s["seq"]))
    assert_outputs_close(out, streamed, tol=2e-4)
    assert np.abs(np.asarray(out.root_vel) - np.asarray(out.root_vel_learned)).max() > 1e-3  # λ = 0.6 acts


def test_warm_start_with_zero_new_columns_keeps_the_model(phys_setup):
    """v3-shaped parameters warm-started into a model with the physics inputs and the inertial
    weight (zero columns, λ = 0) give the v3 model's outputs."""
    old_cfg = model.ModelConfig(**SMALL)
    old = model.init_params(jax.random.PRNGKey(2), old_cfg)
    new_cfg = dataclasses.replace(old_cfg, phys_contact=True, phys_root=True)
    target = model.init_params(jax.random.PRNGKey(3), new_cfg)
    warm = {k: train._warm_start(target[k], old[k], k) for k in old}
    assert warm["stage1"]["contact"]["linear1"]["w"].shape[1] == old["stage1"]["contact"]["linear1"]["w"].shape[1] + 10
    seq = random_sequence(60, seed=4)
    init = inputs.init_from_ground_truth(seq)
    a = model.run(old, old_cfg, inputs.prepare_inputs(seq, old_cfg, init), init)
    b = model.run(warm, new_cfg, inputs.prepare_inputs(seq, new_cfg, init), init)
    assert_outputs_close(a, b, tol=1e-6)
    with pytest.raises(ValueError, match="stage1/contact/linear1/b"):
        bad = dict(old["stage1"], contact=dict(old["stage1"]["contact"], linear1={"w": old["stage1"]["contact"]["linear1"]["w"], "b": jnp.zeros(3)}))
        train._warm_start(target["stage1"], bad, "stage1")


def test_train_only_freezes_all_but_the_named_subtree():
    labels = {"stage2": {"inertial_weight": "train", "trunk_vel": {"w": "train"}}, "stage1": {"x": "frozen"}}
    got = train._train_only(labels, ["stage2/inertial_weight"])
    assert got == {"stage2": {"inertial_weight": "train", "trunk_vel": {"w": "frozen"}}, "stage1": {"x": "frozen"}}
    with pytest.raises(ValueError, match="stage2/nothing"):
        train._train_only(labels, ["stage2/nothing"])
