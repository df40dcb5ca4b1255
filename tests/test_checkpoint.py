"""Checkpoints round-trip exactly, and every damaged or mismatched one is a clear error."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from imuhoi_jax.io.checkpoint import CheckpointError, TrainCheckpointer, load_params, save_weights
from imuhoi_jax.train.optim import make_optimizer


def toy_state():
    params = {"stage1": {"w": jnp.arange(6.0).reshape(2, 3)}, "stage2": {"w": jnp.ones(4)}, "stage3": {"beta": jnp.array(5.0)}}
    tx = make_optimizer(params, ["stage2"])
    return {"params": params, "opt_state": tx.init(params), "step": jnp.array(7, jnp.int32),
            "rng": jax.random.key_data(jax.random.PRNGKey(3))}  # fmt: skip


def test_train_state_round_trip(tmp_path):
    state = toy_state()
    ck = TrainCheckpointer(tmp_path / "ck")
    ck.save(7, state, {"sampler": {"epoch": 1, "position": 12}})
    abstract = jax.eval_shape(lambda: toy_state())
    restored, meta = ck.restore(abstract)
    assert meta["sampler"] == {"epoch": 1, "position": 12}
    for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(restored)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert jax.tree.structure(restored) == jax.tree.structure(state)


def test_no_checkpoint_returns_none(tmp_path):
    assert TrainCheckpointer(tmp_path / "empty").restore(jax.eval_shape(toy_state)) is None


def test_mismatched_shapes_are_an_error(tmp_path):
    ck = TrainCheckpointer(tmp_path / "ck")
    ck.save(1, toy_state(), {})
    abstract = jax.eval_shape(toy_state)
    abstract["params"]["stage2"]["w"] = jax.ShapeDtypeStruct((5,), jnp.float32)
    with pytest.raises(CheckpointError, match="cannot restore"):
        ck.restore(abstract)


def test_mismatch_names_the_leaf_and_both_shapes(tmp_path):
    ck = TrainCheckpointer(tmp_path / "ck")
    ck.save(1, toy_state(), {})
    abstract = jax.eval_shape(toy_state)
    abstract["params"]["stage1"]["w"] = jax.ShapeDtypeStruct((3, 2), jnp.float32)
    with pytest.raises(CheckpointError, match=r"saved \['params'\]\['stage1'\]\['w'\] float32 \(2, 3\), this run expects .* float32 \(3, 2\)"):
        ck.restore(abstract)
    abstract = jax.eval_shape(toy_state)
    abstract["extra"] = jax.ShapeDtypeStruct((1,), jnp.float32)
    with pytest.raises(CheckpointError, match="cannot restore"):
        ck.restore(abstract)


def test_state_is_packed_and_leaf_by_leaf_checkpoints_still_restore(tmp_path):
    """The packed format holds one array per dtype; a checkpoint written leaf by leaf (the format
    before it) restores to the same state through the same call."""
    import orbax.checkpoint as ocp

    from imuhoi_jax.io.checkpoint import tree_checksums

    state = toy_state()
    ck = TrainCheckpointer(tmp_path / "packed")
    ck.save(3, state, {"sampler": {"position": 1}})
    packed = ck.manager.restore(3, args=ocp.args.Composite(state=ocp.args.StandardRestore())).state
    assert sorted(packed) == ["float32", "int32", "uint32"]
    assert packed["float32"].size == sum(np.size(x) for x in jax.tree.leaves(state) if x.dtype == jnp.float32)

    legacy = ocp.CheckpointManager(tmp_path / "legacy", options=ocp.CheckpointManagerOptions(create=True))
    legacy.save(3, args=ocp.args.Composite(state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(
        {"sampler": {"position": 1}, "checksums": tree_checksums(state)})))  # fmt: skip
    legacy.wait_until_finished()
    legacy.close()
    abstract = jax.eval_shape(toy_state)
    for folder in ("packed", "legacy"):
        restored, meta = TrainCheckpointer(tmp_path / folder).restore(abstract)
        assert meta == {"sampler": {"position": 1}}
        assert jax.tree.structure(restored) == jax.tree.structure(state)
        for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(restored)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
            assert np.asarray(a).dtype == np.asarray(b).dtype


def _corrupt_largest_file(folder):
    files = [os.path.join(r, f) for r, _, fs in os.walk(folder) for f in fs]
    big = max(files, key=os.path.getsize)
    with open(big, "r+b") as f:
        data = bytearray(f.read())
        f.seek(0)
        f.write(bytes(b ^ 0xFF for b in data[: len(data) // 2]) + bytes(data[len(data) // 2 :]))
    return big


def test_weights_round_trip_and_corruption(tmp_path):
    params = toy_state()["params"]
    save_weights(tmp_path / "w", params, {"model": {"hidden": 4}}, extra_files={"metrics.json": {"obj_err_cm": 1.0}})
    assert json.loads((tmp_path / "w" / "config.json").read_text()) == {"model": {"hidden": 4}}
    abstract = jax.eval_shape(lambda: params)
    back = load_params(tmp_path / "w", abstract)
    np.testing.assert_array_equal(back["stage1"]["w"], params["stage1"]["w"])
    _corrupt_largest_file(tmp_path / "w" / "params")
    with pytest.raises(CheckpointError):
        load_params(tmp_path / "w", abstract)


def test_weights_truncated_and_missing(tmp_path):
    params = toy_state()["params"]
    save_weights(tmp_path / "w", params, {})
    abstract = jax.eval_shape(lambda: params)
    files = [os.path.join(r, f) for r, _, fs in os.walk(tmp_path / "w" / "params") for f in fs]
    big = max(files, key=os.path.getsize)
    with open(big, "r+b") as f:
        f.truncate(os.path.getsize(big) // 3)
    with pytest.raises(CheckpointError, match="params"):
        load_params(tmp_path / "w", abstract)
    with pytest.raises(CheckpointError, match="no 'params'"):
        load_params(tmp_path / "nothing", abstract)


def test_checksum_catches_silent_change(tmp_path):
    params = toy_state()["params"]
    save_weights(tmp_path / "w", params, {})
    sums = json.loads((tmp_path / "w" / "params.sha256.json").read_text())
    key = next(iter(sums))
    sums[key] = "0" * 64
    (tmp_path / "w" / "params.sha256.json").write_text(json.dumps(sums))
    with pytest.raises(CheckpointError, match="checksum"):
        load_params(tmp_path / "w", jax.eval_shape(lambda: params))


def test_orphaned_read_errors_dropped_main_program_errors_kept(monkeypatch):
    """The hooks installed around a restore drop exactly the "Event loop is closed" error that
    tensorstore's thread raises inside ``call_soon_threadsafe`` (printed through
    ``sys.excepthook``); the same error raised by the program itself is still printed."""
    import asyncio
    import sys
    import traceback

    from imuhoi_jax.io import checkpoint

    shown = []
    monkeypatch.setattr(sys, "excepthook", lambda t, v, tb: shown.append("".join(traceback.format_exception(t, v, tb))))
    monkeypatch.setattr(sys, "unraisablehook", lambda u: shown.append(repr(u.exc_value)))
    checkpoint._silence_orphaned_reads()
    checkpoint._silence_orphaned_reads()  # idempotent: the hooks are not stacked

    loop = asyncio.new_event_loop()
    loop.close()
    try:
        loop.call_soon_threadsafe(print)
    except RuntimeError as e:
        orphan = e
    # from a foreign thread the traceback starts inside asyncio (no Python caller frame)
    sys.excepthook(RuntimeError, orphan, orphan.__traceback__.tb_next)
    assert shown == []
    try:
        raise RuntimeError("Event loop is closed")
    except RuntimeError as e:
        sys.excepthook(RuntimeError, e, e.__traceback__)
    assert len(shown) == 1 and "test_checkpoint.py" in shown[0]
    sys.excepthook(ValueError, ValueError("x"), None)
    assert len(shown) == 2
