"""Differentiable analysis of the fusion (issue 9): gradients vs finite differences and vs the
model's own Stage III with β, τ substituted in the parameter tree, causal windowed sensitivity,
the β-τ sweep against a numpy gate, the ground-truth-prior counterfactual against a hand-built
numpy recurrence, and `imuhoi analyze` end to end (its figures, physics.png with the physics cues
beside the gate included).

One tiny model (hidden sizes 8, random init) and one 3 s synthetic sequence shared by all tests;
the CLI test uses the same config, window and sweep grid so it reuses the compiled programs.
"""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from imuhoi_jax.evaluation import analysis, metrics
from imuhoi_jax.motion import dataset
from imuhoi_jax.model import inputs, pipeline as model

TINY = dict(hand_vel_hidden=8, hand_vel_layers=1, obj_vel_hidden=8, obj_vel_layers=1, contact_hidden=8,
            global_hidden=8, poser_hidden=8, poser_layers=1, foot_hidden=8, foot_layers=1, trunk_hidden=8,
            trunk_layers=1, fk_hidden=8, fk_layers=1, gate_hidden=8)  # fmt: skip
WINDOW = 40  # 90 frames -> 3 windows, the last one padded
BETAS = (0.0, 1.0, 5.0)
TAUS = (0.5, 2.0, 5.0, 1000.0)
FD_RTOL = 1e-2  # float32 central differences, step 1e-2 (errors ~ 20 cm, rounding ~1e-5 cm)


@pytest.fixture(scope="module")
def setup():
    cfg = model.ModelConfig(**TINY)
    params = model.init_params(jax.random.PRNGKey(0), cfg)
    seq = dataset.make_sequence(0, 3.0)
    init = inputs.init_from_ground_truth(seq)
    x = inputs.prepare_inputs(seq, cfg, init)
    fx, aux = analysis.prepare(params, cfg, x, init, seq.obj_pos, return_aux=True)
    return {"cfg": cfg, "params": params, "seq": seq, "init": init, "x": x, "fx": fx, "aux": aux}


def _np_weights(fx, beta, tau, z=None, prior=None):
    """Paper Eq. (8) in float64 numpy."""
    z = np.asarray(fx.z, np.float64) if z is None else z
    prior = np.asarray(fx.prior, np.float64) if prior is None else prior
    lg = (z + beta * np.log(prior + 1e-6)) / tau
    e = np.exp(lg - lg.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


def _np_fuse(fx, w):
    """Paper Eq. (7) + (9) in float64 numpy: the fused recurrence from p0."""
    pl, pr, v = (np.asarray(a, np.float64) for a in (fx.p_left, fx.p_right, fx.obj_vel))
    p = np.asarray(fx.p0, np.float64)
    out = []
    for t in range(w.shape[0]):
        p = w[t, 0] * pl[t] + w[t, 1] * pr[t] + w[t, 2] * (p + v[t] * fx.dt)
        out.append(p)
    return np.stack(out)


def test_program_reproduces_model_fusion(setup):
    fx = setup["fx"]
    out = analysis.run(fx)
    assert fx.n_frames == 90
    np.testing.assert_allclose(np.asarray(out["obj_pos"]), np.asarray(fx.model_obj_pos), atol=1e-6)
    # and an independent float64 numpy version of Eq. 7-9 at the model's beta, tau
    w = _np_weights(fx, 5.0, 5.0)
    np.testing.assert_allclose(np.asarray(out["gate_weights"]), w, atol=1e-5)
    np.testing.assert_allclose(np.asarray(out["obj_pos"]), _np_fuse(fx, w), atol=1e-4)  # m


def test_obj_err_gradients_match_finite_differences(setup):
    fx = setup["fx"]
    val, gb, gt = (float(v) for v in analysis.obj_err_grad(fx, 5.0, 5.0))
    f = analysis._obj_err_jit  # the same program, jitted, no transformation
    h = 1e-2

    def e(b, t):
        return float(f(fx, jnp.float32(b), jnp.float32(t), None, None, None))

    assert val == pytest.approx(e(5.0, 5.0), rel=1e-6)
    fd_b = (e(5.0 + h, 5.0) - e(5.0 - h, 5.0)) / (2 * h)
    fd_t = (e(5.0, 5.0 + h) - e(5.0, 5.0 - h)) / (2 * h)
    assert abs(gb) > 1e-2 and abs(gt) > 1e-2  # the random model has a non-trivial dependence
    assert gb == pytest.approx(fd_b, rel=FD_RTOL, abs=1e-3)
    assert gt == pytest.approx(fd_t, rel=FD_RTOL, abs=1e-3)


def test_gradient_equals_gradient_through_model_param_tree(setup):
    """d(Obj Err)/d(beta, tau) of the analysis program = the gradient through model.run_stage3 with
    params['stage3']['beta'/'tau'] substituted (cfg.learn_beta_tau is False here)."""
    s, fx, aux = setup, setup["fx"], setup["aux"]
    assert not s["cfg"].learn_beta_tau

    @jax.jit
    def through_model(b, t):
        p = analysis.with_beta_tau(s["params"], b, t)
        o = model.run_stage3(p, s["cfg"], s["x"], s["init"], aux["stage1"], aux["joints_rel"], aux["root"])
        return metrics.masked_mean(*metrics.obj_err(o["obj_pos"], fx.gt_obj_pos))

    gb_m, gt_m = jax.grad(through_model, argnums=(0, 1))(jnp.float32(3.0), jnp.float32(2.0))
    _, gb, gt = analysis.obj_err_grad(fx, 3.0, 2.0)
    np.testing.assert_allclose([float(gb), float(gt)], [float(gb_m), float(gt_m)], rtol=1e-4, atol=1e-5)


def test_sensitivity_is_causal_and_matches_finite_difference(setup):
    fx = setup["fx"]
    S, J = analysis.sensitivity(fx, window=WINDOW, wrt="gate", return_jacobian=True)
    assert S.shape == (3, WINDOW, WINDOW) and J.shape == (3, WINDOW, WINDOW, 3)
    upper = np.triu(np.ones((WINDOW, WINDOW), bool), k=1)
    assert np.all(S[:, upper] == 0.0)  # t' > t: exactly zero
    assert S[:, ~upper].min() >= 0.0 and S[:, ~upper].max() > 1e-3
    full = analysis.assemble(S, fx.n_frames)
    assert full.shape == (90, 90) and np.isnan(full[50, 10]) and full[10, 50] == 0.0
    # one entry in the second window (frames 40-79), t > t', against a central difference of the
    # FULL-sequence program: a perturbation at t' >= 40 cannot reach the state at 39 the window
    # starts from, so the windowed derivative is exact there
    k = 1
    blk = np.where(upper.T & (np.arange(WINDOW)[:, None] > np.arange(WINDOW)[None, :] + 1), S[k], -1.0)
    i, j = np.unravel_index(int(np.argmax(blk)), blk.shape)
    t, tp = k * WINDOW + i, k * WINDOW + j
    h = 1e-2
    beta, tau = fx.beta, fx.tau
    fd = np.zeros(3)
    for c in range(3):
        dz = np.zeros((fx.n_frames, 3), np.float32)
        errs = []
        for sgn in (1.0, -1.0):
            dz[tp, c] = sgn * h
            p = analysis._run_jit(fx, beta, tau, jnp.asarray(dz), None, None)["obj_pos"]
            errs.append(float(analysis.frame_errors(p, fx.gt_obj_pos)[t]))
        fd[c] = (errs[0] - errs[1]) / (2 * h)
    np.testing.assert_allclose(J[k, i, j], fd, rtol=FD_RTOL, atol=1e-3 * np.abs(fd).max())
    assert S[k, i, j] == pytest.approx(np.linalg.norm(fd), rel=FD_RTOL)


def test_prior_sensitivity_is_beta_times_gate(setup):
    fx = setup["fx"]
    sg = analysis.sensitivity(fx, window=WINDOW, wrt="gate")
    sp = analysis.sensitivity(fx, window=WINDOW, wrt="prior")
    np.testing.assert_allclose(sp, float(fx.beta) * sg, rtol=1e-5, atol=1e-7)
    sc = analysis.sensitivity(fx, window=WINDOW, wrt="contact")
    assert sc.shape == sg.shape and np.all(sc[:, np.triu(np.ones((WINDOW, WINDOW), bool), 1)] == 0.0)


def test_sweep_shape_values_and_entropy_monotone_in_tau(setup):
    fx = setup["fx"]
    err, ent = analysis.sweep(fx, BETAS, TAUS)
    assert err.shape == ent.shape == (len(BETAS), len(TAUS))
    # one grid point against the single (non-vmapped) program and the numpy reference
    i, j = 2, 1
    assert err[i, j] == pytest.approx(float(analysis._obj_err_jit(fx, jnp.float32(BETAS[i]), jnp.float32(TAUS[j]),
                                                                    None, None, None)), rel=1e-5)  # fmt: skip
    gt = np.asarray(fx.gt_obj_pos, np.float64)
    for i, b in enumerate(BETAS):
        for j, t in enumerate(TAUS):
            w = _np_weights(fx, b, t)
            h = -(w * np.log(np.maximum(w, 1e-300))).sum(-1).mean()
            assert ent[i, j] == pytest.approx(h, abs=1e-4)
            ref = np.linalg.norm(_np_fuse(fx, w) - gt, axis=-1).mean() * 100
            assert err[i, j] == pytest.approx(ref, rel=1e-3)
        assert np.all(np.diff(ent[i]) > -1e-6), f"entropy not monotone in tau at beta={b}: {ent[i]}"
        assert ent[i, -1] == pytest.approx(math.log(3.0), abs=2e-3)  # tau = 1000: ~uniform
    with pytest.raises(ValueError, match="tau"):
        analysis.sweep(fx, BETAS, (1.0, 0.0))


def test_gt_prior_values():
    c = np.array([[1, 0], [0, 1], [1, 1], [0, 0]], bool)
    want = [[1, 0.01, 0.01], [0.01, 1, 0.01], [1, 1, 0.01], [0.01, 0.01, 1]]
    np.testing.assert_allclose(analysis.gt_prior(c, 0.01), want, atol=1e-7)
    with pytest.raises(ValueError, match="contact"):
        analysis.gt_prior(np.zeros((4, 3)))


def test_gt_prior_counterfactual_matches_hand_built_recurrence(setup):
    """z = 0 (δz = -z) and β = τ: w = (π_gt + 1e-6) / Σ, so with a left-contact prior [1, ε, ε]
    the fused position is (to 2ε) the left FK position, and without contact it follows the IMU."""
    fx = setup["fx"]
    T = fx.n_frames
    contact = np.zeros((T, 2), bool)
    contact[:50, 0] = True  # hand-built: left hand for 50 frames, then nothing
    eps = 0.01
    dz = -fx.z
    dl = analysis.gt_prior_delta(fx, contact, eps)
    out = analysis.run(fx, beta=2.0, tau=2.0, dz=dz, dlogpi=dl)
    pg = analysis.gt_prior(contact, eps).astype(np.float64) + 1e-6
    w = pg / pg.sum(-1, keepdims=True)
    np.testing.assert_allclose(np.asarray(out["gate_weights"]), w, atol=1e-5)
    p = np.asarray(out["obj_pos"], np.float64)
    np.testing.assert_allclose(p, _np_fuse(fx, w), atol=1e-5)
    pl = np.asarray(fx.p_left, np.float64)
    spread = np.linalg.norm(np.asarray(out["obj_pos_imu"]) - pl, axis=-1) + np.linalg.norm(
        np.asarray(fx.p_right) - pl, axis=-1)  # fmt: skip
    dev = np.linalg.norm(p - pl, axis=-1)
    assert w[:50, 0].min() > 0.98
    assert np.all(dev[:50] <= 0.0099 * spread[:50] + 1e-6)  # ~all weight on the left FK branch
    # the counterfactual entry uses the same program with the real ground-truth contact
    cf = analysis.counterfactuals(fx, setup["seq"].contact)
    ref = analysis.run(fx, dlogpi=analysis.gt_prior_delta(fx, setup["seq"].contact))["obj_pos"]
    assert cf["gt_prior"] == pytest.approx(float(metrics.obj_err_cm(ref, fx.gt_obj_pos)), rel=1e-5)
    assert cf["imu_only"] == pytest.approx(float(metrics.obj_err_cm(fx.obj_pos_imu_only, fx.gt_obj_pos)), rel=1e-6)
    assert set(cf) == {"fusion", "gt_prior", "fk_only", "imu_only", "fk_left", "fk_right", "imu_branch"}


def test_bad_input_is_a_clear_error(setup):
    fx = setup["fx"]
    with pytest.raises(ValueError, match="wrt"):
        analysis.sensitivity(fx, wrt="beta")
    with pytest.raises(ValueError, match="window"):
        analysis.sensitivity(fx, window=0)
    with pytest.raises(ValueError, match="obj_pos"):
        analysis.analyze(setup["params"], setup["cfg"], setup["seq"].replace(obj_pos=None))
    with pytest.raises(ValueError, match="gt_obj_pos"):
        analysis.prepare(setup["params"], setup["cfg"], setup["x"], setup["init"], np.zeros((5, 3)))


def test_prepare_from_model_run_outputs_equals_prepare(setup):
    """``imuhoi demo`` analyses the outputs of the model.run program its animations ran: the same
    Fixed (every field) and physics arrays as analysis's own Stage I-III program."""
    params, cfg, seq, init = setup["params"], setup["cfg"], setup["seq"], setup["init"]
    out = jax.jit(model.run, static_argnums=1)(params, cfg, setup["x"], init)
    fx, aux = analysis.prepare_from_outputs(params, cfg, out, init, seq.obj_pos, return_aux=True)
    ref = setup["fx"]
    for name in ("z", "contact_logits", "prior", "p_left", "p_right", "obj_vel", "p0", "gt_obj_pos",
                 "obj_pos_imu_only", "model_obj_pos", "beta", "tau"):  # fmt: skip
        np.testing.assert_allclose(np.asarray(getattr(fx, name)), np.asarray(getattr(ref, name)), atol=2e-6,
                                   err_msg=name)  # fmt: skip
    assert (fx.dt, fx.contact_cap) == (ref.dt, ref.contact_cap)
    pa, pa_ref = (analysis.physics_arrays(a, seq, cfg.fps) for a in (aux, setup["aux"]))
    assert set(pa) == set(pa_ref) and "phys_residual" in pa
    for k in pa_ref:
        np.testing.assert_allclose(pa[k], pa_ref[k], atol=2e-6, err_msg=k)
    fx2 = analysis.prepare_from_outputs(params, cfg, out.to_numpy(), init, seq.obj_pos)  # the numpy dict too
    np.testing.assert_array_equal(np.asarray(fx2.z), np.asarray(fx.z))
    with pytest.raises(ValueError, match="fusion head"):
        analysis.prepare_from_outputs(params, model.ModelConfig(**TINY, head="fk_only"), out, init, seq.obj_pos)
    with pytest.raises(ValueError, match="gt_obj_pos"):
        analysis.prepare_from_outputs(params, cfg, out, init, np.zeros((5, 3)))


def test_cli_analyze_end_to_end(setup, tmp_path):
    from PIL import Image

    from imuhoi_jax import cli
    from imuhoi_jax.io import data

    seq_path, cfg_path, out = tmp_path / "seq.npz", tmp_path / "cfg.json", tmp_path / "out"
    data.save_sequence(setup["seq"], seq_path)
    cfg_path.write_text(setup["cfg"].to_json())
    rc = cli.main(["analyze", "--config", str(cfg_path), "--input", str(seq_path), "--out", str(out),
                   "--window", str(WINDOW), "--sweep-beta", ",".join(map(str, BETAS)),
                   "--sweep-tau", ",".join(map(str, TAUS))])  # fmt: skip
    assert rc == 0
    res = json.loads((out / "analysis.json").read_text())
    for key in ("obj_err_cm", "beta", "tau", "gradients", "sensitivity", "sweep", "counterfactuals", "gate",
                "n_frames", "random_init"):  # fmt: skip
        assert key in res, key
    assert res["random_init"] is True and res["n_frames"] == 90
    assert set(res["sensitivity"]) == {"gate", "prior", "contact"}
    assert res["sensitivity"]["gate"]["n_windows"] == 3
    assert np.asarray(res["sweep"]["obj_err_cm"]).shape == (len(BETAS), len(TAUS))
    _, gb, gt = analysis.obj_err_grad(setup["fx"], 5.0, 5.0)
    assert res["gradients"]["d_obj_err_d_beta"] == pytest.approx(float(gb), rel=1e-5)
    assert res["gradients"]["d_obj_err_d_tau"] == pytest.approx(float(gt), rel=1e-5)
    assert res["model_obj_pos_max_abs_diff_m"] < 1e-5
    figures = ("weights.png", "branch_errors.png", "sensitivity.png", "sweep.png", "physics.png")
    assert res["files"] == ["analysis.json", "analysis.npz", *figures]
    for name in figures:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        with Image.open(out / name) as im:
            im.verify()
        with Image.open(out / name) as im:
            a = np.asarray(im.convert("L"), np.float32)
            assert im.size[0] > 300 and a.std() > 5.0, name  # drawn, not blank
    # physics.png's numbers: the cues beside the gate (DESIGN 13), summarised in the JSON
    ph = res["physics"]
    assert set(ph) >= {"residual", "hold", "lever_arm_len_m", "root_speed_mean_m_s", "stride_ready_share"}
    assert set(ph["residual"]["left"]) == {"gt_contact", "no_contact"}
    assert set(ph["root_speed_mean_m_s"]) == {"fused", "learned", "inertial", "gt"}
    with np.load(out / "analysis.npz") as z:
        assert z["sensitivity_gate"].shape == (3, WINDOW, WINDOW)
        assert z["gate_weights"].shape == (90, 3)
        for key, shape in (("phys_residual", (90, 2)), ("phys_hold", (90, 2)), ("phys_lever_arm", (90, 2, 3)),
                           ("phys_lever_arm_len", (90, 2)), ("contact_prob", (90, 2)), ("offset_len_gt", (90, 2)),
                           ("phys_root_vel", (90, 3)), ("root_vel", (90, 3)), ("root_vel_learned", (90, 3)),
                           ("root_vel_gt", (90, 3))):  # fmt: skip
            assert z[key].shape == shape and np.isfinite(z[key]).all(), key
        np.testing.assert_allclose(z["phys_lever_arm_len"], np.linalg.norm(z["phys_lever_arm"], axis=-1), atol=1e-6)
        # the true lever arm |R_O^T (p_O - p_wrist)| from the sequence itself (obj_ref_offset 0 or absent)
        sq = setup["seq"]
        ref = np.zeros(3) if sq.obj_ref_offset is None else np.asarray(sq.obj_ref_offset)
        p_imu = sq.obj_pos - np.einsum("tij,j->ti", sq.obj_rot, ref)
        for s, j in enumerate((20, 21)):
            r = np.einsum("tji,tj->ti", sq.obj_imu_ori, p_imu - sq.joints[:, j])
            np.testing.assert_allclose(z["offset_len_gt"][:, s], np.linalg.norm(r, axis=-1), atol=1e-5)
        np.testing.assert_allclose(z["root_vel_gt"][1:-1], (sq.root[2:] - sq.root[:-2]) * 15.0, atol=1e-4)
    assert cli.main(["analyze", "--config", str(cfg_path), "--input", str(tmp_path / "nope.npz"),
                     "--out", str(out)]) == 2  # fmt: skip


def test_analyze_without_contact_labels(setup, tmp_path):
    """No ground-truth contact: no gt_prior counterfactual, figures without the contact strip."""
    seq = setup["seq"].replace(contact=None)
    res, arrays = analysis.analyze(setup["params"], setup["cfg"], seq, window=WINDOW, betas=BETAS, taus=TAUS)
    assert "gt_prior" not in res["counterfactuals"]["obj_err_cm"] and "contact_gt" not in arrays
    assert res["counterfactuals"]["obj_err_cm"]["fusion"] == pytest.approx(res["obj_err_cm"], rel=1e-5)
    paths = analysis.write_figures(arrays, tmp_path)
    assert [p.name for p in paths] == ["weights.png", "branch_errors.png", "sensitivity.png", "sweep.png",
                                       "physics.png"]  # fmt: skip
    assert all(p.stat().st_size > 10_000 for p in paths)
    assert set(res["physics"]["residual"]["left"]) == {"all"} and "offset_len_gt" in arrays
