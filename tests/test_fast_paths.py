"""The PyTorch twin (experiments/torch_twin.py) against model.run / the trainer, and the faster
JAX paths against the reference ones. Skips the torch parts cleanly when torch is missing."""

from __future__ import annotations

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from imuhoi_jax.motion import dataset
from imuhoi_jax.model import inputs, pipeline as model, nn
from imuhoi_jax import load_weights
from imuhoi_jax.train import loop as train

ROOT = Path(__file__).resolve().parents[1]
WEIGHTS = ROOT / "weights" / "imuhoi-synth-v1"
ATOL, RTOL = 1e-4, 1e-4  # twin vs JAX: float32 rounding of two libraries (issue 13: 1e-4)
TINY = dict(hand_vel_hidden=8, obj_vel_hidden=8, contact_hidden=8, global_hidden=8, poser_hidden=16, foot_hidden=8,
            trunk_hidden=8, fk_hidden=8, gate_hidden=8)  # fmt: skip  (layer counts as default: 2 where the model has 2)


@pytest.fixture(scope="module")
def tw():
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)  # 2 OpenMP threads on 2 busy cores were 14x slower here
    sys.path.insert(0, str(ROOT))
    from experiments import torch_twin

    return torch_twin


@pytest.fixture(scope="module")
def shipped_run():
    """The shipped weights on a real (synthetic) 2.5 s sequence: (params, cfg, seq, x, init, model.run outputs)."""
    params, cfg = load_weights(WEIGHTS)
    seq = dataset.make_sequence(3, 2.5)
    init = inputs.init_from_ground_truth(seq)
    x = inputs.prepare_inputs(seq, cfg, init)
    ref = jax.jit(model.run, static_argnums=1)(params, cfg, x, init).to_numpy()
    return params, cfg, seq, x, init, ref


def _close(got: dict, ref: dict, t=None):
    checked = 0
    for k, v in got.items():
        if k not in ref:
            continue
        r = ref[k] if t is None else ref[k][t]
        np.testing.assert_allclose(np.asarray(v).reshape(r.shape), r, atol=ATOL, rtol=RTOL, err_msg=k)
        checked += 1
    assert checked >= 25  # every output of Outputs the twin produces


def test_state_dict_converter_covers_the_pytree(tw):
    import torch

    params = model.init_params(jax.random.PRNGKey(1), model.ModelConfig(**TINY))
    sd = tw.state_dict_from_params(params)
    n_leaves = len(jax.tree.leaves(params))
    assert len(sd) == n_leaves
    twin = tw.TorchIMUHOI.from_params(params, model.ModelConfig(**TINY))  # strict load: names and shapes match
    assert set(twin.state_dict()) == set(sd)
    # one LSTM against our functional LSTM: torch's gate order and weight layout are ours
    p = params["stage2"]["legs_pose"]
    xs = np.random.default_rng(0).normal(size=(7, 3, 16)).astype(np.float32)
    want, _ = nn.lstm_scan(p["lstm"], jnp.asarray(xs), nn.lstm_zero_state(p["lstm"], (3,)))
    with torch.inference_mode():
        got, _ = twin.stage2.legs_pose.lstm(torch.from_numpy(xs))
    np.testing.assert_allclose(got.numpy(), np.asarray(want), atol=1e-6)


def test_twin_offline_equals_run_on_shipped_weights(tw, shipped_run):
    params, cfg, seq, x, init, ref = shipped_run
    twin = tw.TorchIMUHOI.from_params(params, cfg)
    _close(twin.run(x, init), ref)


def test_twin_per_frame_equals_run_on_shipped_weights(tw, shipped_run):
    import torch

    params, cfg, seq, x, init, ref = shipped_run
    twin = tw.TorchIMUHOI.from_params(params, cfg)
    frames = inputs.frames_from_arrays(seq)
    carry = twin.init_carry(init)
    for t in range(x.n_frames):
        f = inputs.Frame(**{k: torch.from_numpy(np.array(getattr(frames, k)[t])) for k in ("imu_acc", "imu_ori", "obj_acc", "obj_ori")})
        carry, out = twin.step(carry, f)
        _close(out, ref, t)


def test_twin_joint_loss_equals_the_trainer(tw):
    """torch_twin.joint_loss is train.stage_losses(stage="joint") (no augmentation) in torch."""
    import torch

    from imuhoi_jax.commands.bench import train_windows

    one_layer = dict(hand_vel_layers=1, obj_vel_layers=1, poser_layers=1, foot_layers=1, trunk_layers=1, fk_layers=1)
    cfg = model.ModelConfig(**TINY, **one_layer)  # the smallest program: this test compiles the trainer's loss
    params = model.init_params(jax.random.PRNGKey(2), cfg)
    batch = train_windows(2, 40)
    tcfg = train.TrainConfig(augment={})
    want = jax.jit(lambda p, b: train.stage_losses(p, cfg, tcfg, "joint", b, None)[0])(params, batch)
    twin = tw.TorchIMUHOI.from_params(params, cfg)
    tb = {k: torch.from_numpy(np.asarray(v)) for k, v in batch.items()}
    with torch.no_grad():
        got = tw.joint_loss(twin, tb, tcfg.weights)
    np.testing.assert_allclose(float(got), float(want), rtol=1e-4)
    step = tw.make_train_step(twin)
    l0 = float(step(tb))
    for _ in range(3):
        l1 = float(step(tb))
    assert np.isfinite(l1) and l1 < l0  # the optimiser moves Stage II / III downhill on this batch
    assert all(not p.requires_grad for p in twin.stage1.parameters())


def test_torch_bench_reports_each_figure_at_its_faster_thread_count():
    """`imuhoi bench --compare-torch` times torch with 1 and 2 threads and reports, per figure, the
    faster count's best and median (seconds per call given here, not timed)."""
    from imuhoi_jax.commands.bench import TorchBench

    tb = TorchBench.__new__(TorchBench)  # the timing lists alone, no model
    tb.T, tb.batch_sizes, tb.thread_counts, tb.train_frames = 10, (1, 64), [1, 2], 40
    tb.offline_times = {1: {1: [0.5, 0.4, 0.6], 64: [8.0, 9.0, 10.0]}, 2: {1: [0.7, 0.8, 0.9], 64: [5.0, 6.0, 4.0]}}
    tb.stream_times = {1: [0.010, 0.020, 0.030], 2: [0.004, 0.005, 0.050]}
    tb.train_times = {1: [2.0, 2.0], 2: [4.0, 1.0]}
    r = tb.result()
    assert r["threads"] == {"offline_1": 1, "offline_64": 2, "stream": 2, "train": 2}
    assert r["offline_frames_per_s"] == {"1": 10 / 0.4, "64": 640 / 4.0}
    assert r["offline_frames_per_s_median"] == {"1": 10 / 0.5, "64": 640 / 5.0}
    assert r["stream_ms_per_frame"] == pytest.approx(5.0) and r["stream_frames"] == 3
    assert r["train_frames_per_s"] == 40.0 and r["train_frames_per_s_median"] == pytest.approx(40 / 2.5)
    assert r["by_threads"]["1"]["offline_frames_per_s"]["64"] == 640 / 8.0


def test_bench_compare_torch_message_without_torch(monkeypatch, capsys):
    """`imuhoi bench --compare-torch` without torch: one line, exit 2, before any compilation."""
    import builtins

    from imuhoi_jax import cli

    real = builtins.__import__

    def no_torch(name, *a, **k):
        if name == "torch" or name.startswith("torch."):
            raise ImportError("No module named 'torch'")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_torch)
    assert cli.main(["bench", "--compare-torch"]) == 2
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and "needs PyTorch" in err[0] and cap.out == ""


# ------------------------------------------------------------------------------ faster JAX paths
@pytest.fixture(scope="module")
def tiny():
    cfg = model.ModelConfig(**TINY)
    params = model.init_params(jax.random.PRNGKey(3), cfg)
    seqs = [dataset.make_sequence(s, 1.5) for s in (4, 5)]
    T = min(s.imu_acc.shape[0] for s in seqs)
    inits = [inputs.init_from_ground_truth(s) for s in seqs]
    xs = [jax.tree.map(lambda a: a[:T], inputs.prepare_inputs(s, cfg, i)) for s, i in zip(seqs, inits)]
    return cfg, params, seqs[0], inputs.stack_trees(xs), inputs.stack_trees(inits), T


def _plain_batched_run(cfg, params, xb, ib):
    """Plain jit of vmapped model.run (no XLA options, no device split) -> numpy outputs."""
    return jax.jit(jax.vmap(lambda p, x, i: model.run(p, cfg, x, i), in_axes=(None, 0, 0)))(params, xb, ib).to_numpy()


@pytest.fixture(scope="module")
def tiny_ref(tiny):
    """The reference outputs on the tiny batch, compiled once for the tests that compare with it."""
    cfg, params, _, xb, ib, _ = tiny
    return _plain_batched_run(cfg, params, xb, ib)


def test_jit_run_with_xla_options_equals_plain_jit(tiny, tiny_ref):
    cfg, params, _, xb, ib, _ = tiny
    assert model.compiler_options() == model.XLA_CPU_OPTIONS  # the tests run on the CPU
    fast = model.jit_run(cfg)(params, xb, ib).to_numpy()
    for k, r in tiny_ref.items():
        np.testing.assert_allclose(fast[k], r, atol=1e-5, rtol=1e-5, err_msg=k)


def test_make_step_with_xla_options_equals_run(tiny, tiny_ref):
    cfg, params, seq, xb, ib, T = tiny
    init = jax.tree.map(lambda a: a[0], ib)
    ref = {k: v[0] for k, v in tiny_ref.items()}  # run on the first sequence of the batch (seq)
    f = model.make_step(params, cfg)
    carry = model.init_carry(params, cfg, init)
    frames = inputs.frames_from_arrays(seq)
    for t in range(T):
        carry, o = f(carry, jax.tree.map(lambda a: a[t], frames))
        for k in ("obj_pos", "root", "pose", "contact_prob", "gate_weights"):
            np.testing.assert_allclose(np.asarray(getattr(o, k)), ref[k][t], atol=1e-5, rtol=1e-5, err_msg=f"{k} t={t}")


def test_run_without_hoisted_lstm_inputs_equals_run(tiny, tiny_ref):
    """cfg.hoist_lstm_input=False (what jit_run uses for large split batches) = the default run."""
    import dataclasses

    cfg, params, _, xb, ib, _ = tiny
    got = _plain_batched_run(dataclasses.replace(cfg, hoist_lstm_input=False), params, xb, ib)
    for k, r in tiny_ref.items():
        np.testing.assert_allclose(got[k], r, atol=1e-5, rtol=1e-5, err_msg=k)


SPLIT_SCRIPT = """
import jax, numpy as np
from imuhoi_jax.motion import dataset
from imuhoi_jax.model import inputs, pipeline as model
assert len(jax.devices()) == 2, jax.devices()
model.MIN_ROWS_PER_DEVICE, model.IN_LOOP_MIN_ROWS = 1, 1  # a tiny batch takes the large-batch path
cfg = model.ModelConfig(**{tiny})
params = model.init_params(jax.random.PRNGKey(3), cfg)
seq = dataset.make_sequence(4, 1.0)
init = inputs.init_from_ground_truth(seq)
x = inputs.prepare_inputs(seq, cfg, init)
f = model.jit_run(cfg)
ref = jax.jit(model.run, static_argnums=1)(params, cfg, x, init).to_numpy()
for B in (2,):  # split, 1 row per device, hoist_lstm_input=False (its hoisted form: test above)
    assert f.split(B) and not f.config(B).hoist_lstm_input
    out = f(params, inputs.stack_trees([x] * B), inputs.stack_trees([init] * B))
    assert len(out.obj_pos.sharding.device_set) == 2
    for k, v in out.to_numpy().items():
        np.testing.assert_allclose(v, np.stack([ref[k]] * B), atol=1e-5, rtol=1e-5, err_msg=k)
print("ok")
"""


def test_jit_run_split_over_two_cpu_devices_equals_run():
    """jit_run with JAX_NUM_CPU_DEVICES=2 (its own process: the device count is fixed when JAX
    starts) splits the batch over both devices and gives run's numbers."""
    import os
    import subprocess

    env = dict(os.environ, JAX_NUM_CPU_DEVICES="2")
    r = subprocess.run([sys.executable, "-c", SPLIT_SCRIPT.replace("{tiny}", repr(TINY))], env=env,
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-3000:]
