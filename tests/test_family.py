"""The model-family interface (imuhoi_jax.model.family): both families implement all of it, IMU-HOI's
stage losses are the sum of the stages' terms computed straight from the model and losses
functions (and Stage I's against numpy formulas), and the training loop imports no baseline.

Sizes are tiny; the family's losses are jitted once per stage, the reference path once.
"""

import ast
import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from imuhoi_jax.model import family as F
from imuhoi_jax.model import inputs, pipeline as model
from imuhoi_jax.model import losses as L
from imuhoi_jax.model.baselines import BaselineConfig
from imuhoi_jax.commands.bench import train_windows
from imuhoi_jax.train.loop import TrainConfig

PKG = Path(F.__file__).parents[1]  # imuhoi_jax/
TINY_MODEL = dict(hand_vel_hidden=8, obj_vel_hidden=8, contact_hidden=8, global_hidden=8, poser_hidden=8,
                  foot_hidden=8, trunk_hidden=8, fk_hidden=8, gate_hidden=8, hand_vel_layers=1, obj_vel_layers=1,
                  fk_layers=1)  # fmt: skip
TINY_BASELINE = dict(tp_leaf_hidden=8, tp_all_hidden=8, tp_pose_hidden=8, tp_foot_hidden=8, tp_vel_hidden=8,
                     tp_layers=1, dip_hidden=8, obj_hidden=8, obj_layers=1)  # fmt: skip
MCFG = model.ModelConfig(**TINY_MODEL)
CONFIGS = {
    "imuhoi": [MCFG],
    "baseline": [BaselineConfig(backbone="transpose", variant="star", model=MCFG, **TINY_BASELINE),
                 BaselineConfig(backbone="dip", variant="plugin", model=MCFG, **TINY_BASELINE)],
}  # fmt: skip
TOL = 1e-5


@pytest.fixture(scope="module")
def batch():
    return {k: jnp.asarray(v) for k, v in train_windows(2, 20).items()}


@pytest.fixture(scope="module")
def params():
    return model.init_params(jax.random.PRNGKey(0), MCFG)


# ------------------------------------------------------------------------------ the interface
@pytest.mark.parametrize("name", sorted(F.FAMILIES))
def test_family_implements_the_whole_interface(name):
    fam = F.get(name)
    assert fam.name == name
    assert isinstance(fam.extra_weights, dict)
    for field in F.INTERFACE:
        if field not in ("name", "extra_weights"):
            assert callable(getattr(fam, field)), field
    for cfg in CONFIGS[name]:
        assert F.family_of(cfg) is fam
        meta = fam.meta_of(cfg)
        assert F.family_of_meta(meta) is fam and fam.config_from_meta(meta) == cfg  # the saved form round-trips
        tree = jax.eval_shape(lambda cfg=cfg: fam.init_params(jax.random.PRNGKey(0), cfg))
        stages = fam.stages(cfg)
        assert stages and set(fam.default_stages(cfg, {})) <= set(stages)
        for stage in stages:
            assert set(fam.stage_subtrees(cfg, stage)) <= set(tree), stage
        x, init = _one_sequence(cfg)
        s1, body, root, objects = jax.eval_shape(lambda p, cfg=cfg: _parts(fam, p, cfg, x, init), tree)
        assert sorted(objects) == sorted(fam.heads(cfg))  # objects(root) predicts exactly the heads it names
        assert all(o.shape == (20, 3) for o in objects.values()) and root.shape == (20, 3)
        assert body["joints_rel"].shape == (20, 24, 3) and body["global_rot"].shape == (20, 24, 3, 3)
        assert s1 is None or s1["contact_prob"].shape == (20, 2)


def test_imuhoi_eval_parts_are_evaluates_model_parts(params):
    """What ``evaluate.model_parts`` computes for IMU-HOI today (so it can become
    ``family_of(cfg).eval_parts``): Stage I, the body, the root and every head on a given root."""
    from imuhoi_jax.evaluation import evaluate as E

    x, init = _one_sequence(MCFG)
    root = jnp.asarray(init.root)[None].repeat(20, 0) + 0.1  # objects re-run on another root

    def both(p):
        fam = F.get("imuhoi")
        return [_parts_on(parts, root) for parts in (E.model_parts(p, MCFG, x, init), fam.eval_parts(p, MCFG, x, init))]

    got, want = jax.jit(both)(params)
    assert jax.tree.structure(got) == jax.tree.structure(want)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=TOL, atol=1e-6)


def _parts_on(parts, root):
    s1, body, root_pred, objects = parts
    return s1["contact_prob"], body["joints_rel"], body["global_rot"], root_pred, objects(root)


def _parts(fam, params, cfg, x, init):
    s1, body, root, objects = fam.eval_parts(params, cfg, x, init)
    return s1, {k: body[k] for k in ("joints_rel", "global_rot")}, root, objects(root)


def _one_sequence(cfg):
    b = train_windows(1, 20)
    init = inputs.InitState(pose=b["pose"][0, 0], root=b["root"][0, 0], offsets=b["offsets"][0], joints=b["joints"][0, 0],
                            joint_vel=np.zeros((24, 3), np.float32), obj_pos=b["obj_pos"][0, 0],
                            obj_rot=b["obj_imu_ori"][0, 0], obj_vel=np.zeros(3, np.float32))  # fmt: skip
    frames = inputs.Frame(imu_acc=b["imu_acc"][0], imu_ori=b["imu_ori"][0], obj_acc=b["obj_imu_acc"][0],
                          obj_ori=b["obj_imu_ori"][0])  # fmt: skip
    return inputs.make_inputs(frames, init, cfg.acc_scale), init


def test_families_are_found_by_config_and_by_saved_meta():
    assert F.family_of(MCFG).name == "imuhoi" and F.family_of(CONFIGS["baseline"][0]).name == "baseline"
    assert F.family_of_meta({"model": {}}).name == "imuhoi"
    assert F.family_of_meta({"model": {}, "baseline": {}}).name == "baseline"
    assert TrainConfig().model_family().name == "imuhoi"
    tc = TrainConfig(model=TINY_MODEL, baseline={"backbone": "dip", "variant": "plugin", **TINY_BASELINE})
    assert tc.model_family().name == "baseline" and tc.network_config() == CONFIGS["baseline"][1]
    with pytest.raises(ValueError, match="'nope' is not registered"):
        F.get("nope")
    with pytest.raises(ValueError, match="gravity"):  # a baseline-only loss weight is no IMU-HOI weight
        TrainConfig(weights={"gravity": 1.0})
    assert TrainConfig(baseline={"backbone": "globalpose"}, weights={"gravity": 2.0}).weights["gravity"] == 2.0


def test_shipped_weights_load_through_the_family():
    """checkpoint.load_weights picks the family from config.json: the shipped default is IMU-HOI's,
    with the ModelConfig its file holds and parameters of init_params' tree."""
    from imuhoi_jax.io import shipped
    from imuhoi_jax.io.checkpoint import load_weights

    name = shipped.default()
    params, cfg = load_weights(name)
    meta = json.loads((shipped.path(name) / "config.json").read_text())
    assert F.family_of_meta(meta).name == F.family_of(cfg).name == "imuhoi"
    assert cfg == model.ModelConfig.from_dict(meta["model"])
    abstract = jax.eval_shape(lambda: model.init_params(jax.random.PRNGKey(0), cfg))
    assert jax.tree.structure(params) == jax.tree.structure(abstract)
    assert all(a.shape == b.shape for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(abstract)))


# ------------------------------------------------------------------------------ IMU-HOI's losses
def _reference_parts(params, cfg, batch):
    """Stage I, II, III of each window straight from ``model`` (frame 0 as S0), stacked."""
    outs = []
    for b in range(batch["mask"].shape[0]):
        init = inputs.InitState(pose=batch["pose"][b, 0], root=batch["root"][b, 0], offsets=batch["offsets"][b],
                                joints=batch["joints"][b, 0], joint_vel=jnp.zeros((24, 3)), obj_pos=batch["obj_pos"][b, 0],
                                obj_rot=batch["obj_imu_ori"][b, 0], obj_vel=jnp.zeros(3))  # fmt: skip
        frames = inputs.Frame(imu_acc=batch["imu_acc"][b], imu_ori=batch["imu_ori"][b], obj_acc=batch["obj_imu_acc"][b],
                              obj_ori=batch["obj_imu_ori"][b])  # fmt: skip
        x = inputs.make_inputs(frames, init, cfg.acc_scale)
        s1 = model.run_stage1(params, cfg, x, init)
        s2, root = model.run_stage2(params, cfg, x, init, s1["phys"])
        s3 = model.run_stage3(params, cfg, x, init, s1, s2["joints_rel"], root)
        outs.append((s1, s2, root, s3))
    return jax.tree.map(lambda *a: jnp.stack(a), *outs)


@pytest.fixture(scope="module")
def reference(params, batch):
    return jax.jit(lambda p, b: _reference_parts(p, MCFG, b))(params, batch)


@pytest.fixture(scope="module")
def family_losses(params, batch):
    fam = F.get("imuhoi")
    tc = TrainConfig(augment={})
    both = jax.jit(lambda p, b: {st: fam.stage_loss(p, MCFG, tc, st, b, None) for st in ("1", "joint")})  # one program
    return tc, both(params, batch)


def _np_huber(d):
    a = np.abs(d)
    return np.where(a < 1.0, 0.5 * d**2, a - 0.5)


def test_imuhoi_stage1_loss_is_numpy_stage1_terms(family_losses, reference, batch):
    """Stage I's total: the weighted obj_vel / hand_vel Huber, focal contact, moving BCE,
    k-frame integral and stationarity terms, each written out in numpy."""
    tc, got = family_losses
    total, terms = got["1"]
    s1 = jax.tree.map(np.asarray, reference[0])
    b = {k: np.asarray(v, np.float64) for k, v in batch.items()}
    fps = MCFG.fps
    vel = lambda p: np.concatenate([np.zeros_like(p[:, :1]), np.diff(p, axis=1)], 1) * fps  # noqa: E731
    want = {
        "obj_vel": _np_huber(s1["obj_vel"] - vel(b["obj_pos"]))[:, 1:].mean(),
        "hand_vel": _np_huber(s1["hand_vel"] - vel(b["joints"][:, :, 20:22]))[:, 1:].mean(),
    }
    y, z = b["contact"], s1["contact_logits"].astype(np.float64)
    p = 1 / (1 + np.exp(-z))
    pt, at = np.where(y > 0, p, 1 - p), np.where(y > 0, tc.focal_alpha, 1 - tc.focal_alpha)
    want["contact"] = np.mean(-at * (1 - pt) ** tc.focal_gamma * np.log(pt))
    ym, zm = b["obj_moving"], s1["moving_logit"].astype(np.float64)
    want["moving"] = np.mean(np.maximum(zm, 0) - zm * ym + np.log1p(np.exp(-np.abs(zm))))
    k = tc.integral_k
    disp = np.stack([s1["obj_vel"][:, t - k + 1 : t + 1].sum(1) / fps for t in range(k, 20)], 1)
    want["integral"] = np.mean(np.sqrt(np.sum((disp - (b["obj_pos"][:, k:] - b["obj_pos"][:, :-k])) ** 2, -1)))
    g = np.clip(s1["stationarity"].astype(np.float64), 1e-4, 1 - 1e-4)
    want["stationarity"] = np.mean(-(ym * np.log(g) + (1 - ym) * np.log(1 - g)))
    assert set(terms) == set(want)
    for name, v in want.items():
        assert float(terms[name]) == pytest.approx(v, rel=1e-4, abs=1e-6), name
    assert float(total) == pytest.approx(sum(tc.weights[n] * v for n, v in want.items()), rel=1e-4)


def test_imuhoi_joint_loss_is_stage2_plus_stage3_terms(family_losses, reference, batch):
    """The joint stage: every Stage II and Stage III term of ``losses`` on the model's own
    outputs, weighted with the config's weights (and nothing of Stage I)."""
    tc, got = family_losses
    total, terms = got["joint"]

    def stage23_terms(ref, batch):
        _, s2, root, s3 = ref
        mask = batch["mask"]
        vmask = mask.at[:, 0].set(False)
        return {**L.stage2_terms(s2, root, batch, mask, vmask, MCFG.fps),
                **L.stage3_terms(s3, s2["joints_rel"], root, batch, mask, vmask, MCFG.fps)}  # fmt: skip

    want = jax.jit(stage23_terms)(reference, batch)
    assert set(terms) == set(want) and not set(terms) & {"obj_vel", "contact", "integral"}
    for name, v in want.items():
        assert float(terms[name]) == pytest.approx(float(v), rel=TOL, abs=1e-6), name
    assert float(total) == pytest.approx(sum(tc.weights[n] * float(v) for n, v in want.items()), rel=TOL)


def test_baseline_validation_is_each_stage_loss(batch):
    """The loop's validation of a baseline stage (one program for all its stages, weighted with
    the family's extra weights under the config's) equals that stage's own loss without
    augmentation; ``--stage`` runs the family's curriculum up to the stage."""
    from imuhoi_jax.commands.train import curriculum_until
    from imuhoi_jax.train.loop import _stage_fns, stage_losses

    bl = {"backbone": "transpose", "variant": "star", **TINY_BASELINE}
    tc = TrainConfig(model=TINY_MODEL, baseline=bl, augment={}, weights={"leaf_joints": 3.0},
                     stages={"backbone": {"steps": 1}, "obj_head": {"steps": 1}})  # fmt: skip
    bcfg = tc.network_config()
    assert bcfg == CONFIGS["baseline"][0] and curriculum_until(tc, "backbone") == ("backbone",)
    params = F.family_of(bcfg).init_params(jax.random.PRNGKey(1), bcfg)
    stages = ("backbone", "obj_head")
    own = jax.jit(lambda p, b: {st: stage_losses(p, bcfg, tc, st, b, None) for st in stages})(params, batch)
    assert float(own["backbone"][0]) > float(own["backbone"][1]["leaf_joints"]) * 3.0 > 0  # the override counts
    tj = json.dumps(tc.to_dict(), sort_keys=True)
    for st in stages:
        assert _stage_fns(bcfg, tj, st)[2](params, batch) == pytest.approx(float(own[st][0]), rel=1e-5), st


# ------------------------------------------------------------------------------ the loop knows no family
TRAINING_LOOP = ("train/loop.py", "train/config.py", "train/steps.py", "model/family.py")


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            yield "." * node.level + (node.module or ""), [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, []


@pytest.mark.parametrize("module", TRAINING_LOOP)
def test_training_loop_imports_no_baseline_and_does_not_branch_on_one(module):
    path = PKG / module
    for mod, names in _imports(path):
        assert "baselines" not in mod.split(".") and "baselines" not in names, (module, mod, names)
        assert "imuhoi_family" not in mod.split(".") or module == "train/loop.py", (module, mod)  # the loop re-exports names
    if module in ("train/loop.py", "train/steps.py"):  # the loop (train_config validates the config's baseline field)
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.If, ast.IfExp)):
                assert "baseline" not in ast.unparse(node.test), (module, ast.unparse(node.test))


def test_shipped_needs_nothing_of_checkpoint():
    """checkpoint -> shipped only (the import circle between them is gone); the error is one class."""
    from imuhoi_jax.io import checkpoint, shipped

    assert not [m for m, _ in _imports(PKG / "io" / "shipped.py") if m.split(".")[-1] == "checkpoint"]
    assert checkpoint.CheckpointError is shipped.CheckpointError
    with pytest.raises(checkpoint.CheckpointError, match="no shipped weights of that name"):
        shipped.path("no-such-weights")


def test_interface_fields_are_documented():
    doc = F.ModelFamily.__doc__
    assert all(f.name in doc for f in dataclasses.fields(F.ModelFamily))
