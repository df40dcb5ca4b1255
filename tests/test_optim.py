"""Curriculum freezing is bit-exact, and the two tempting recipes of DESIGN section 6 are not."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from imuhoi_jax.train.optim import STAGES, make_optimizer, stage_labels, step_decay


def toy_params():
    k = jax.random.split(jax.random.PRNGKey(0), 3)
    return {
        "stage1": {"w": jax.random.normal(k[0], (4, 3)), "b": jnp.ones(3)},
        "stage2": {"w": jax.random.normal(k[1], (3, 3))},
        "stage3": {"w": jax.random.normal(k[2], (3, 2)), "beta": jnp.array(5.0)},
    }


def loss(p, x):
    h = jnp.tanh(x @ p["stage1"]["w"] + p["stage1"]["b"])
    h = jnp.tanh(h @ p["stage2"]["w"])
    return jnp.sum((h @ p["stage3"]["w"] * p["stage3"]["beta"]) ** 2)


def run_steps(tx, params, n=5):
    x = jnp.linspace(-1, 1, 8 * 4).reshape(8, 4)
    state = tx.init(params)
    for _ in range(n):
        g = jax.grad(loss)(params, x)
        upd, state = tx.update(g, state, params)
        params = optax.apply_updates(params, upd)
    return params


@pytest.mark.parametrize("stage", list(STAGES))
def test_frozen_leaves_bit_identical_trainable_move(stage):
    p0 = toy_params()
    p1 = run_steps(make_optimizer(p0, STAGES[stage], lr=1e-2, weight_decay=1e-2), p0)
    for key in p0:
        for a, b in zip(jax.tree.leaves(p0[key]), jax.tree.leaves(p1[key])):
            if key in STAGES[stage]:
                assert not np.array_equal(np.asarray(a), np.asarray(b)), f"{key} should have moved"
            else:
                assert np.array_equal(np.asarray(a), np.asarray(b)), f"{key} must stay bit-identical"


def test_masked_adamw_does_not_freeze():
    """optax.masked passes the raw gradient through for masked-out leaves (why DESIGN forbids it)."""
    p0 = toy_params()
    mask = {"stage1": jax.tree.map(lambda _: False, p0["stage1"]),
            "stage2": jax.tree.map(lambda _: True, p0["stage2"]),
            "stage3": jax.tree.map(lambda _: False, p0["stage3"])}  # fmt: skip
    p1 = run_steps(optax.masked(optax.adamw(1e-2, weight_decay=1e-2), mask), p0)
    assert not np.array_equal(np.asarray(p0["stage1"]["w"]), np.asarray(p1["stage1"]["w"]))


def test_zeroing_gradients_before_adamw_still_decays():
    """chain(zero frozen grads, adamw): weight decay still moves the frozen leaves."""
    p0 = toy_params()
    labels = stage_labels(p0, ["stage2"])
    freeze = optax.partition({"train": optax.identity(), "frozen": optax.set_to_zero()}, labels)
    p1 = run_steps(optax.chain(freeze, optax.adamw(1e-2, weight_decay=1e-2)), p0)
    assert not np.array_equal(np.asarray(p0["stage1"]["w"]), np.asarray(p1["stage1"]["w"]))


def test_step_decay_schedule():
    s = step_decay(2e-3, milestones=(10, 20), factor=0.2)
    np.testing.assert_allclose([s(0), s(9), s(10), s(19), s(20)], [2e-3, 2e-3, 4e-4, 4e-4, 8e-5], rtol=1e-6)


def test_unknown_subtree_is_an_error():
    with pytest.raises(ValueError, match="backbone"):
        stage_labels(toy_params(), ["backbone"])
