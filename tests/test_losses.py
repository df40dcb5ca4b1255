"""Loss primitives against optax's reference implementations and hand-computed cases."""

import jax
import jax.numpy as jnp
import numpy as np
import optax

from imuhoi_jax.model import losses

RTOL = 1e-5


def test_huber_matches_optax():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((2, 40, 3)).astype(np.float32) * 2
    for delta in (0.1, 1.0):
        ref = optax.huber_loss(a, b, delta=delta).mean()
        np.testing.assert_allclose(losses.huber(a, b, delta=delta), ref, rtol=RTOL)


def test_focal_matches_optax():
    rng = np.random.default_rng(1)
    z = rng.standard_normal((50, 2)).astype(np.float32) * 3
    y = (rng.random((50, 2)) > 0.6).astype(np.float32)
    ref = optax.sigmoid_focal_loss(z, y, alpha=0.25, gamma=2.0).mean()
    np.testing.assert_allclose(losses.focal_loss(z, y, alpha=0.25, gamma=2.0), ref, rtol=RTOL)
    # gamma = 0, no alpha: plain binary cross-entropy
    np.testing.assert_allclose(losses.focal_loss(z, y, alpha=-1, gamma=0.0), losses.bce_with_logits(z, y), rtol=RTOL)
    np.testing.assert_allclose(losses.bce_with_logits(z, y), optax.sigmoid_binary_cross_entropy(z, y).mean(), rtol=RTOL)


def test_masked_mean_ignores_padding():
    x = jnp.array([[1.0, 1.0], [3.0, 3.0], [1e6, -1e6]])
    mask = jnp.array([True, True, False])
    np.testing.assert_allclose(losses.masked_mean(x, mask), 2.0)
    np.testing.assert_allclose(losses.mse(x, jnp.zeros_like(x), mask), 5.0)


def test_integral_consistency_zero_for_exact_velocity_and_known_otherwise():
    fps = 30.0
    t = np.arange(60) / fps
    pos = np.stack([t**2, np.sin(t), 0 * t], -1).astype(np.float32)
    # backward-difference velocity integrates exactly to the displacement
    vel = np.concatenate([np.zeros((1, 3)), np.diff(pos, axis=0) * fps], 0).astype(np.float32)
    np.testing.assert_allclose(losses.integral_consistency(vel, pos, fps, k=5), 0.0, atol=1e-5)
    # a constant velocity bias of 0.3 m/s along x gives a 0.3 * k / fps displacement error
    biased = vel + np.array([0.3, 0, 0], np.float32)
    np.testing.assert_allclose(losses.integral_consistency(biased, pos, fps, k=5), 0.3 * 5 / fps, rtol=1e-3)


def test_temporal_smoothness_hand_computed():
    x = jnp.array([[0.0], [1.0], [3.0], [6.0]])
    np.testing.assert_allclose(losses.temporal_smoothness(x), (1 + 4 + 9) / 3)


def test_fit_temperature_recovers_known_temperature():
    rng = np.random.default_rng(2)
    true_logit = rng.standard_normal(20000) * 2
    y = rng.random(20000) < 1 / (1 + np.exp(-true_logit))
    overconfident = 3.0 * true_logit  # calibrated at T = 3
    np.testing.assert_allclose(losses.fit_temperature(overconfident, y), 3.0, rtol=0.05)


def test_gate_branch_term_is_the_cross_entropy_to_the_holding_hand():
    """train.stage3_terms' ``gate_branch``: per valid frame, minus the log of the gate weight of the
    branch that follows the object (the holding hand; half each in a two-hand hold; the IMU
    branch when no hand holds), averaged over the valid frames (numpy); padded frames count for
    nothing, and a gate that weighs the right branch fully scores (almost) zero."""
    from imuhoi_jax.train.loop import stage3_terms

    rng = np.random.default_rng(0)
    B, T = 2, 7
    contact = rng.random((B, T, 2)) < 0.5
    contact[0, :4] = [[False, False], [True, False], [False, True], [True, True]]
    w = rng.dirichlet(np.ones(3), (B, T)).astype(np.float32)
    mask = np.ones((B, T), bool)
    mask[1, 5:] = False
    z = lambda *s: jnp.asarray(rng.normal(0.0, 1.0, s), jnp.float32)  # noqa: E731
    R = np.broadcast_to(np.eye(3, dtype=np.float32), (B, T, 3, 3))
    s3 = {"obj_pos": z(B, T, 3), "obj_pos_imu": z(B, T, 3), "offset_dir": z(B, T, 2, 3), "offset_len": z(B, T, 2),
          "obj_pos_fk_left": z(B, T, 3), "obj_pos_fk_right": z(B, T, 3), "gate_weights": jnp.asarray(w)}
    batch = {"obj_pos": z(B, T, 3), "contact": jnp.asarray(contact), "obj_imu_ori": jnp.asarray(R),
             "joints": z(B, T, 24, 3)}
    vmask = mask.copy()
    vmask[:, 0] = False

    terms = jax.jit(lambda s3_, jr, r, m, vm: stage3_terms(s3_, jr, r, batch, m, vm, 30.0)["gate_branch"])
    jr, root = z(B, T, 24, 3), z(B, T, 3)

    def term(s3_):
        return float(terms(s3_, jr, root, jnp.asarray(mask), jnp.asarray(vmask)))

    ce = np.empty((B, T))
    for b in range(B):
        for t in range(T):
            held = [s for s in range(2) if contact[b, t, s]]
            ce[b, t] = (-np.mean([np.log(w[b, t, s] + 1e-8) for s in held]) if held
                        else -np.log(w[b, t, 2] + 1e-8))  # fmt: skip
    np.testing.assert_allclose(term(s3), ce[mask].mean(), rtol=1e-5)
    # the right branch fully weighed (a two-hand hold: half each, the cross-entropy's minimum log 2)
    target = np.concatenate([contact, ~contact.any(-1, keepdims=True)], -1).astype(np.float32)
    target /= target.sum(-1, keepdims=True)
    best = -np.sum(target * np.log(target + 1e-8), -1)
    np.testing.assert_allclose(term(s3 | {"gate_weights": jnp.asarray(target)}), best[mask].mean(), atol=1e-5)
