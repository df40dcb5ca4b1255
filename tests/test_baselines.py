"""Baselines (imuhoi_jax.model.baselines): shapes, causality, the shared building blocks against
independent references, and a few-step training + evaluation smoke test.

References: torch.nn.LSTM(bidirectional=True) (the stacked bidirectional LSTM), a numpy
banded-softmax attention (TIP's windowed attention), numpy forward kinematics over the SMPL
parents (every backbone's global rotations), numpy rotation maths (GlobalPose's gravity
alignment). Causality: outputs at frames <= t0 are bit-for-bit unchanged when the inputs after
t0 are replaced (DIP*: unchanged up to t0 - 5, its lookahead, and changed at t0 - 4). One jitted,
vmapped apply per backbone serves the shape and causality tests; sizes are tiny.
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import torch

from imuhoi_jax.model import body, inputs, pipeline as model
from imuhoi_jax.motion import dataset
from imuhoi_jax.evaluation import evaluate as E
from imuhoi_jax.model import baselines as B
from imuhoi_jax.model.baselines import common as C
from imuhoi_jax.model.baselines import globalpose, tip
from imuhoi_jax.train.optim import stage_labels
from imuhoi_jax.train.loop import TrainConfig, train

TOL = 1e-5  # float32 agreement of two implementations of the same maths
TINY_MODEL = dict(hand_vel_hidden=8, obj_vel_hidden=8, contact_hidden=8, global_hidden=8, poser_hidden=8,
                  foot_hidden=8, trunk_hidden=8, fk_hidden=8, gate_hidden=8, hand_vel_layers=1, obj_vel_layers=1,
                  fk_layers=1)  # fmt: skip
TINY = dict(dip_hidden=8, tp_leaf_hidden=8, tp_all_hidden=8, tp_pose_hidden=8, tp_foot_hidden=8, tp_vel_hidden=8,
            tp_layers=1, tip_dim=8, tip_heads=2, tip_mlp=16, tip_window=6, gp_leaf_hidden=8, gp_all_hidden=8,
            gp_pose_hidden=8, gp_contact_hidden=8, gp_vel_hidden=8, gp_layers=1, obj_hidden=8, obj_layers=1)  # fmt: skip
MCFG = model.ModelConfig(**TINY_MODEL)
T0 = 30  # inputs after this frame are replaced in the causality test


def bcfg(kind, variant="star", **kw):
    return B.BaselineConfig(backbone=kind, variant=variant, model=MCFG, **{**TINY, **kw})


@pytest.fixture(scope="module")
def seq():
    return dataset.make_sequence(11, 2.0)  # 60 frames


def _inputs(seq, T=None):
    init = inputs.init_from_ground_truth(seq)
    x = inputs.prepare_inputs(seq, MCFG, init)
    return x, init


def _perturbed(x, seed=0):
    """The same Inputs with every field after T0 replaced by another sequence's values."""
    rng = np.random.default_rng(seed)

    def f(a):
        a = np.array(a)
        if a.dtype == bool:
            return jnp.asarray(a)
        b = a.copy()
        b[T0 + 1 :] = a[T0 + 1 :][rng.permutation(a.shape[0] - T0 - 1)] + 0.3 * rng.standard_normal(b[T0 + 1 :].shape)
        return jnp.asarray(b.astype(a.dtype))

    return jax.tree.map(f, x)


@pytest.fixture(scope="module", params=B.KINDS)
def outputs(request, seq):
    """A kind's "*" model on the sequence and on its perturbed copy (one vmapped jit)."""
    cfg = bcfg(request.param)
    params = B.init_params(jax.random.PRNGKey(1), cfg)
    x, init = _inputs(seq)
    xs = inputs.stack_trees([x, _perturbed(x)])
    fn = jax.jit(jax.vmap(lambda x: B.apply(params, cfg, x, init), in_axes=0))
    out = jax.device_get(fn(xs))
    return request.param, cfg, x, init, out


# ----------------------------------------------------------------------------------- shapes
def _numpy_global(pose):
    """numpy FK of rotations over SMPL_PARENTS. pose (T, 24, 3, 3) -> (T, 24, 3, 3)."""
    G = np.zeros_like(pose, dtype=np.float64)
    for j, par in enumerate(body.SMPL_PARENTS):
        G[:, j] = pose[:, j] if par < 0 else G[:, par] @ pose[:, j]
    return G


def test_shapes_and_body_consistency(outputs):
    kind, cfg, x, init, out = outputs
    T = x.body.shape[0]
    o = jax.tree.map(lambda a: a[0], out)
    want = {"pose": (T, 24, 3, 3), "global_rot": (T, 24, 3, 3), "joints_rel": (T, 24, 3), "root": (T, 3),
            "joints": (T, 24, 3), "reduced_pose_6d": (T, 10, 6), "obj_pos": (T, 3), "obj_vel_star": (T, 3)}  # fmt: skip
    for k, shape in want.items():
        assert o[k].shape == shape, (kind, k, o[k].shape)
        assert np.isfinite(o[k]).all(), (kind, k)
    np.testing.assert_allclose(_numpy_global(o["pose"]), o["global_rot"], atol=1e-4)  # IK / FK consistent
    np.testing.assert_array_equal(o["joints_rel"][:, 0], 0.0)
    # the object head integrates from the ground-truth initial position: p(t) - p(t-1) = v(t) / fps
    np.testing.assert_allclose(o["obj_pos"][0], np.asarray(init.obj_pos) + o["obj_vel_star"][0] / cfg.fps, atol=TOL)
    np.testing.assert_allclose(np.diff(o["obj_pos"], axis=0), o["obj_vel_star"][1:] / cfg.fps, atol=1e-5)
    # the sensor joints take the IMU orientations (GlobalPose: up to its gravity correction of
    # the whole body, so the orientations relative to the pelvis)
    R = np.asarray(x.imu_ori)
    G = o["global_rot"][:, list(body.IMU_JOINTS_ORI)]
    if kind == "globalpose":
        rel_pred = np.swapaxes(G[:, :1], -1, -2) @ G
        np.testing.assert_allclose(rel_pred, np.swapaxes(R[:, :1], -1, -2) @ R, atol=1e-4)
    else:
        np.testing.assert_allclose(G, R, atol=1e-5)


def test_causality(outputs):
    kind, cfg, _, _, out = outputs
    a, b = jax.tree.map(lambda v: v[0], out), jax.tree.map(lambda v: v[1], out)
    look = cfg.dip_future if kind == "dip" else 0
    for k in ("global_rot", "joints", "root", "obj_pos"):
        np.testing.assert_array_equal(a[k][: T0 + 1 - look], b[k][: T0 + 1 - look], err_msg=f"{kind} {k}")
        assert np.abs(a[k][T0 + 1 - look :] - b[k][T0 + 1 - look :]).max() > 1e-4, (kind, k)  # the test can fail
    if kind == "dip":  # exactly `dip_future` frames of lookahead: frame T0 - 4 sees T0 + 1
        assert np.abs(a["global_rot"][T0 - look + 1] - b["global_rot"][T0 - look + 1]).max() > 1e-5


def test_dip_offline_mode_is_bidirectional(seq):
    cfg = bcfg("dip")
    params = B.init_params(jax.random.PRNGKey(1), cfg)
    x, init = _inputs(seq)
    f = jax.jit(lambda x: B.backbone_apply(params["backbone"], cfg, x, init, offline=True)["global_rot"])
    a, b = np.asarray(f(x)), np.asarray(f(_perturbed(x)))
    t = T0 - 2 * cfg.dip_future  # outside the sliding window's lookahead
    assert np.abs(a[t] - b[t]).max() > 1e-5  # the whole-sequence mode sees the far future


# ----------------------------------------------------------------------------------- references
def test_bilstm_matches_torch_and_mask_means_start_later():
    rng = np.random.default_rng(0)
    n_in, H, L, T, Bt = 5, 7, 2, 9, 3
    p = C.HostInit(jax.random.PRNGKey(3)).bilstm(n_in, H, L)
    xs = rng.standard_normal((T, Bt, n_in)).astype(np.float32)
    ref = torch.nn.LSTM(n_in, H, L, bidirectional=True)
    with torch.no_grad():
        for layer in range(L):
            for d, sfx in (("fwd", ""), ("bwd", "_reverse")):
                for name in ("w_ih", "w_hh", "b_ih", "b_hh"):
                    getattr(ref, f"{name.replace('w_', 'weight_').replace('b_', 'bias_')}_l{layer}{sfx}").copy_(
                        torch.from_numpy(np.array(p[f"l{layer}_{d}"][name])))
        want = ref(torch.from_numpy(xs))[0].numpy()
    got = np.asarray(C.bilstm_scan(p, jnp.asarray(xs)))
    np.testing.assert_allclose(got, want, atol=TOL)
    # a masked prefix and suffix = running on the unmasked middle only
    mask = np.zeros((T, Bt), bool)
    mask[2:7] = True
    got_m = np.asarray(C.bilstm_scan(p, jnp.asarray(xs), jnp.asarray(mask)))
    np.testing.assert_allclose(got_m[2:7], np.asarray(C.bilstm_scan(p, jnp.asarray(xs[2:7]))), atol=TOL)


def test_tip_windowed_attention_matches_numpy():
    rng = np.random.default_rng(1)
    T, nh, dh, W = 11, 2, 3, 4
    q, k, v = (rng.standard_normal((T, nh, dh)).astype(np.float32) for _ in range(3))
    bias = rng.standard_normal((nh, W)).astype(np.float32)
    got = np.asarray(tip.windowed_attention(*map(jnp.asarray, (q, k, v, bias)), W))
    want = np.zeros_like(q)
    for t in range(T):
        for h in range(nh):
            s = np.array([q[t, h] @ k[t - i, h] / np.sqrt(dh) + bias[h, i] for i in range(min(W, t + 1))])
            a = np.exp(s - s.max())
            a /= a.sum()
            want[t, h] = sum(a[i] * v[t - i, h] for i in range(len(a)))
    np.testing.assert_allclose(got, want, atol=TOL)


def test_globalpose_gravity_alignment():
    rng = np.random.default_rng(2)
    a = rng.standard_normal((6, 3))
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    b = rng.standard_normal((6, 3))
    b /= np.linalg.norm(b, axis=-1, keepdims=True)
    b[0] = a[0]  # identical vectors: the identity
    R = np.asarray(globalpose.align_rotation(jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32)), np.float64)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R, a), b, atol=1e-5)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)
    np.testing.assert_allclose(R[0], np.eye(3), atol=1e-6)
    # smallest rotation: its axis is perpendicular to both vectors
    ang = np.arccos(np.clip(np.sum(a * b, -1), -1, 1))
    np.testing.assert_allclose(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)), ang, atol=1e-4)


def test_config_round_trip_and_errors():
    cfg = bcfg("tip", "plugin")
    assert B.BaselineConfig.from_dict(json.loads(cfg.to_json())) == cfg
    assert cfg.heads == ("fusion", "fk_only", "imu_only") and bcfg("dip").heads == ("star",)
    with pytest.raises(ValueError, match="backbone"):
        B.BaselineConfig(backbone="vibe")
    with pytest.raises(ValueError, match="unknown key"):
        B.BaselineConfig.from_dict({"dip_size": 3})
    with pytest.raises(ValueError, match="tip_dim"):
        B.BaselineConfig(tip_dim=10, tip_heads=4)
    with pytest.raises(ValueError, match="head"):
        E.normalize_heads("fusion", bcfg("dip").heads)


# ----------------------------------------------------------------------------------- training
def _leaves(t):
    return [np.asarray(a) for a in jax.tree.leaves(t)]


@pytest.fixture(scope="module")
def star_run(tmp_path_factory):
    """TransPose* trained 2 + 2 steps on a tiny synthetic set (stages backbone, obj_head)."""
    work = tmp_path_factory.mktemp("star")
    cfg = TrainConfig(
        synth={"n_train": 3, "n_val": 1, "n_test": 1, "n_long": 0, "seed": 0}, model=TINY_MODEL, batch_size=2,
        window=60, stages={"backbone": {"steps": 2, "lr": 1e-3}, "obj_head": {"steps": 2, "lr": 1e-3}},
        baseline={"backbone": "transpose", "variant": "star", **TINY}, log_every=1, ckpt_every=2, val_every=2,
        val_batches=1,
    )  # fmt: skip
    after = {"init": train(cfg, work, stages=(), progress=False)}
    after["backbone"] = train(cfg, work, stages=("backbone",), resume=True, progress=False)
    after["obj_head"] = train(cfg, work, resume=True, progress=False)  # default stages: backbone (done), obj_head
    return cfg, work, after


@pytest.mark.slow  # trains a tiny TransPose*
def test_star_training_freezes_by_key(star_run):
    _, work, after = star_run
    for stage, prev, trained in (("backbone", "init", "backbone"), ("obj_head", "backbone", "obj_head")):
        for key in after[stage]:
            same = all(np.array_equal(a, b) for a, b in zip(_leaves(after[prev][key]), _leaves(after[stage][key])))
            assert same == (key != trained), (stage, key)
    recs = [json.loads(r) for r in (work / "log.jsonl").read_text().splitlines()]
    terms = {r["stage"]: set(r["terms"]) for r in recs if r.get("kind") == "train"}
    assert {"reduced_pose", "leaf_joints", "all_joints", "foot_contact", "root_vel_local", "root_trans"} <= terms["backbone"]
    assert terms["obj_head"] == {"obj_vel", "obj_trans", "hoi_offset", "integral"}
    assert all(np.isfinite(r["loss"]) for r in recs if "loss" in r)


@pytest.mark.slow  # trains a tiny TransPose*
def test_star_weights_load_and_evaluate(star_run):
    cfg, work, after = star_run
    params, bc = B.load_weights(work / "weights")
    assert bc == cfg.network_config()
    assert all(np.array_equal(a, b) for a, b in zip(_leaves(params), _leaves(after["obj_head"])))
    seqs = dataset.load_split(work / "data", "test")
    res = E.evaluate(params, bc, seqs, progress=False, pad_multiple=60)
    for p in ("with_root", "without_root"):
        m = res["protocols"][p]["star"]
        assert all(m[k] is not None and np.isfinite(m[k]) for k in ("obj_err_cm", "pos_err_cm", "ang_err_deg", "jitter_km_s3"))
        assert "contact_f1_left" not in m  # a "*" model predicts no contact
    assert res["protocols"]["without_root"]["star"]["trans_err_cm"] == 0.0
    # the object head does not depend on the root; the HOI error does (through the wrists)
    assert res["protocols"]["with_root"]["star"]["obj_err_cm"] == pytest.approx(res["protocols"]["without_root"]["star"]["obj_err_cm"])


def test_plugin_labels_and_stages():
    cfg = bcfg("dip", "plugin")
    params = jax.eval_shape(lambda: B.init_params(jax.random.PRNGKey(0), cfg))
    assert set(params) == {"backbone", "stage1", "stage3"}
    labels = stage_labels(params, ("stage3",))
    assert set(jax.tree.leaves(labels["stage3"])) == {"train"} and set(jax.tree.leaves(labels["backbone"])) == {"frozen"}
    assert B.default_stages(cfg) == ("1", "backbone", "3")
    assert B.default_stages(cfg, {"stage1": "w", "backbone": "b", "stage3": "w"}) == ("3",)
    assert B.default_stages(bcfg("dip")) == ("backbone", "obj_head")
    # DIP learns no root: its heuristic root is kept out of its training losses
    assert [B.pipeline.has_translation(bcfg(k)) for k in B.KINDS] == [k != "dip" for k in B.KINDS]
    with pytest.raises(ValueError, match="baseline"):
        TrainConfig(baseline={"backbone": "dip", "model": {}})
