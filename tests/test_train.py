"""Curriculum training on tiny data: every stage runs, frozen subtrees stay bit-identical, trainable
ones move, a killed run resumes to bit-identical parameters, and bad checkpoints are errors."""

import json
import shutil
from pathlib import Path

import jax
import numpy as np
import pytest

from imuhoi_jax.io.checkpoint import CheckpointError, load_weights
from imuhoi_jax.train.loop import STAGE_ORDER, TrainConfig, train

CONFIG = Path(__file__).parent.parent / "experiments" / "configs" / "tiny.json"
TRAINED = {"1": ("stage1",), "2": ("stage2",), "3": ("stage3",), "joint": ("stage2", "stage3")}


def leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def same(a, b):
    return all(np.array_equal(x, y) for x, y in zip(leaves(a), leaves(b)))


@pytest.fixture(scope="module")
def curriculum(tmp_path_factory):
    """Train the tiny config stage by stage in one workdir, keeping the params after each stage."""
    work = tmp_path_factory.mktemp("run")
    cfg = TrainConfig.load(CONFIG)
    after = {"init": train(cfg, work, stages=(), progress=False)}
    for i, stage in enumerate(STAGE_ORDER):
        after[stage] = train(cfg, work, stages=STAGE_ORDER[: i + 1], resume=True, progress=False)
    return cfg, work, after


@pytest.mark.slow  # a tiny curriculum: 4 stages compiled and trained
def test_every_stage_logged_and_plotted(curriculum):
    _, work, _ = curriculum
    recs = [json.loads(x) for x in (work / "log.jsonl").read_text().splitlines()]
    for stage in STAGE_ORDER:
        train_recs = [r for r in recs if r["stage"] == stage and r["kind"] == "train"]
        assert [r["step"] for r in train_recs] == [1, 2]
        assert all(np.isfinite(r["loss"]) for r in train_recs)
        assert any(r["stage"] == stage and r["kind"] == "val" for r in recs)
        assert (work / f"loss_{stage}.png").stat().st_size > 1000
    assert any(r["kind"] == "temperature" for r in recs)
    assert json.loads((work / "config.json").read_text()) == TrainConfig.load(CONFIG).to_dict()


@pytest.mark.slow  # a tiny curriculum: 4 stages compiled and trained
@pytest.mark.parametrize("stage", STAGE_ORDER)
def test_frozen_bit_identical_trainable_moved(curriculum, stage):
    _, _, after = curriculum
    before = after[STAGE_ORDER[STAGE_ORDER.index(stage) - 1]] if stage != "1" else after["init"]
    now = after[stage]
    for key in ("stage1", "stage2", "stage3"):
        if key in TRAINED[stage]:
            moved = [not np.array_equal(x, y) for x, y in zip(leaves(before[key]), leaves(now[key]))]
            # beta / tau are fixed by default (learn_beta_tau off), and the stationarity scalars
            # only see gradients through the gate: require most leaves to move, all to stay finite
            assert np.mean(moved) > 0.8, f"stage {stage}: {key} barely moved"
            assert all(np.all(np.isfinite(x)) for x in leaves(now[key]))
        elif not (stage == "1" and key == "stage1"):
            assert same(before[key], now[key]), f"stage {stage}: frozen {key} changed"


@pytest.mark.slow  # a tiny curriculum: 4 stages compiled and trained
def test_temperature_fitted_after_stage1(curriculum):
    _, _, after = curriculum
    t = float(after["1"]["stage1"]["temperature"])
    assert t > 0 and t != 1.0


@pytest.mark.slow  # a tiny curriculum: 4 stages compiled and trained
def test_weights_load_back(curriculum):
    _, work, after = curriculum
    params, mcfg = load_weights(work / "weights")
    assert same(params, after["joint"])
    assert mcfg.poser_hidden == 8


@pytest.mark.slow  # a tiny curriculum: 4 stages compiled and trained
def test_resume_after_kill_is_bit_identical(curriculum, tmp_path):
    cfg, work, after = curriculum
    shutil.copytree(work / "data", tmp_path / "data")  # same data, no regeneration
    killed = train(cfg, tmp_path, progress=False, stop_after=5)  # dies inside stage 3
    assert not same(killed, after["joint"])
    with pytest.raises(CheckpointError, match="resume"):
        train(cfg, tmp_path, progress=False)  # refuses to silently start over
    resumed = train(cfg, tmp_path, resume=True, progress=False)
    assert same(resumed, after["joint"])


@pytest.mark.slow  # a tiny curriculum: 4 stages compiled and trained
def test_resume_with_other_config_is_an_error(curriculum, tmp_path):
    cfg, work, _ = curriculum
    shutil.copytree(work, tmp_path / "w")
    other = TrainConfig.from_dict({**cfg.to_dict(), "seed": 1})
    with pytest.raises(CheckpointError, match="different training config"):
        train(other, tmp_path / "w", resume=True, progress=False)


@pytest.mark.slow  # a tiny curriculum: 4 stages compiled and trained
def test_corrupt_checkpoint_is_an_error_not_a_restart(curriculum, tmp_path):
    cfg, work, _ = curriculum
    shutil.copytree(work, tmp_path / "w")
    ck = tmp_path / "w" / "checkpoints" / "joint"
    latest = max((p for p in ck.iterdir() if p.name.isdigit()), key=lambda p: int(p.name))  # the one resume reads
    files = [p for p in latest.rglob("*") if p.is_file() and "state" in p.parts]
    big = max(files, key=lambda p: p.stat().st_size)
    big.write_bytes(big.read_bytes()[: big.stat().st_size // 3])
    with pytest.raises(CheckpointError):
        train(cfg, tmp_path / "w", resume=True, progress=False)


def test_unknown_config_keys_are_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown keys"):
        TrainConfig.from_dict({"sed": 1})
    with pytest.raises(ValueError, match="unknown loss"):
        TrainConfig.from_dict({"weights": {"obj_errr": 1.0}})


@pytest.mark.slow  # a tiny curriculum: 4 stages compiled and trained
def test_beta_tau_fixed_unless_learnable(curriculum):
    """learn_beta_tau is off by default: Stage III and the joint stage leave beta and tau at 5."""
    _, _, after = curriculum
    for stage in ("3", "joint"):
        assert float(after[stage]["stage3"]["beta"]) == 5.0 and float(after[stage]["stage3"]["tau"]) == 5.0


@pytest.mark.slow  # a tiny curriculum: 4 stages compiled and trained
def test_shared_validation_program_gives_each_stage_its_loss(curriculum):
    """The one validation program (every loss group) summed per stage equals the stage's own loss
    (``stage_losses`` without augmentation), for the Stage I group and the joint stage's groups."""
    from imuhoi_jax.motion import dataset
    from imuhoi_jax.train.loop import SAMPLER_KEYS, _stage_fns, _strip, stage_losses

    cfg, work, after = curriculum
    mcfg = cfg.network_config()
    batch = _strip(dataset.WindowSampler(dataset.load_split(work / "data", "val"), 2, cfg.window, seed=1,
                                         keys=SAMPLER_KEYS, shuffle=False).next_batch())  # fmt: skip
    cfg_json = json.dumps(cfg.to_dict(), sort_keys=True)
    params = after["joint"]
    for stage in ("1", "joint"):
        shared = _stage_fns(mcfg, cfg_json, stage)[2](params, batch)
        own = float(jax.jit(lambda p, b: stage_losses(p, mcfg, cfg, stage, b, None)[0])(params, batch))
        assert shared == pytest.approx(own, rel=1e-6), stage


def test_fused_init_noise_perturbs_only_training_starts(monkeypatch):
    """``fused_init_noise_m``: with a key (training), Stage III's fused recurrence starts each window
    from init's object position plus Gaussian noise of that standard deviation, per window and
    axis, a fresh draw per key; without a key (validation) or at 0, from init's position exactly.
    The model's stages are stand-ins that hand back the start they were given."""
    from types import SimpleNamespace
    from typing import NamedTuple

    import jax.numpy as jnp

    from imuhoi_jax.model import losses, pipeline as model
    from imuhoi_jax.train import loop as T

    try:
        from imuhoi_jax.model.imuhoi_family import group_terms
    except ImportError:  # before the model-family split (train._main_terms then)
        group_terms = T._main_terms

    class Init(NamedTuple):
        obj_pos: jnp.ndarray

    monkeypatch.setattr(model, "run_stage1", lambda p, c, x, i: {"phys": x})
    monkeypatch.setattr(model, "run_stage2", lambda p, c, x, i, q=None: ({"joints_rel": x}, x))
    monkeypatch.setattr(model, "run_stage3", lambda p, c, x, i, a, j, r, fused_init=None: {"start": fused_init})
    for mod in (T, losses):  # wherever the family looks the Stage III terms up
        monkeypatch.setattr(mod, "stage3_terms", lambda s3, *a: {"start": s3["start"]}, raising=False)
    B = 400
    init = Init(jnp.asarray(np.random.default_rng(0).normal(0.0, 1.0, (B, 3)), jnp.float32))

    def start(noise_m, key):
        tcfg = TrainConfig(fused_init_noise_m=noise_m)
        out = group_terms({}, SimpleNamespace(fps=30.0), tcfg, ("3",), jnp.zeros((B, 1)), init, {}, None, None, key)
        return np.asarray(out["3"]["start"]) - np.asarray(init.obj_pos)

    k1, k2 = jax.random.PRNGKey(1), jax.random.PRNGKey(2)
    for noise_m, key in ((0.05, None), (0.0, k1)):
        np.testing.assert_array_equal(start(noise_m, key), 0.0)
    d1, d2 = start(0.05, k1), start(0.05, k2)
    # 1200 draws: the sample sd within 10 % (its sd is 2 %), mean near 0, axes and windows independent
    assert abs(d1.std() / 0.05 - 1) < 0.1 and abs(d1.mean()) < 4 * 0.05 / np.sqrt(d1.size)
    assert np.abs(np.corrcoef(d1.T) - np.eye(3)).max() < 0.2
    assert np.abs(np.corrcoef(d1.ravel(), d2.ravel())[0, 1]) < 0.2
    np.testing.assert_array_equal(start(0.05, k1), d1)  # deterministic in the key
    np.testing.assert_allclose(start(0.1, k1), 2 * d1, atol=3e-7)  # scales with it (float32 of p0 + noise)
