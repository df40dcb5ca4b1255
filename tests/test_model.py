"""The IMU-HOI model (issue 4): run vs step, vmap, gradients, the paper's formulas, bad input.

Small hidden sizes keep this fast; jitted functions are shared through module-scoped fixtures so
that each shape compiles once.
"""

from __future__ import annotations

import dataclasses
import json
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imuhoi_jax.model import body, inputs, pipeline as model, nn, stage1, stage2, stage3

TOL = 1e-5  # run vs step / vmap vs single: float32 rounding of different matmul shapes
# hidden sizes 8-16, one LSTM layer except the posers (2): few scans, fast compilation; fused heads
# (the default) are checked against separate ones in test_rnn_group_fused_equals_separate
SMALL = dict(hand_vel_hidden=8, hand_vel_layers=1, obj_vel_hidden=8, obj_vel_layers=1, contact_hidden=8,
             global_hidden=8, poser_hidden=16, foot_hidden=8, foot_layers=1, trunk_hidden=8, trunk_layers=1,
             fk_hidden=8, fk_layers=1, gate_hidden=8, fuse_heads=False, fuse_heads_offline=False)  # fmt: skip
T_MAIN = 200


def random_sequence(T, seed=0, height=1.7):
    """A random schema-1 sequence with ground truth: smooth random rotations, noisy accelerations."""
    rng = np.random.default_rng(seed)
    aa = np.cumsum(rng.normal(0.0, 0.05, (T, 7, 3)), 0)
    R = Rotation.from_rotvec(aa.reshape(-1, 3)).as_matrix().reshape(T, 7, 3, 3).astype(np.float32)
    pose = Rotation.from_rotvec(rng.normal(0.0, 0.2, (T * 24, 3))).as_matrix().reshape(T, 24, 3, 3)
    root = np.cumsum(rng.normal(0.0, 0.01, (T, 3)), 0) + [0.0, 1.0, 0.0]
    return {
        "imu_acc": rng.normal(0.0, 2.0, (T, 6, 3)).astype(np.float32), "imu_ori": R[:, :6],
        "obj_imu_acc": rng.normal(0.0, 2.0, (T, 3)).astype(np.float32), "obj_imu_ori": R[:, 6], "fps": 30.0,
        "pose": pose.astype(np.float32), "root": root.astype(np.float32), "offsets": body.default_offsets(height),
        "obj_pos": (np.cumsum(rng.normal(0.0, 0.01, (T, 3)), 0) + [0.3, 1.0, 0.3]).astype(np.float32),
        "obj_rot": R[:, 6],
    }  # fmt: skip


def frame_at(frames, t):
    """Frame t of a (numpy) Frame sequence (numpy slicing: no per-index compilation)."""
    return jax.tree.map(lambda a: a[t], frames)


def np_frames(seq):
    return jax.tree.map(np.asarray, inputs.frames_from_arrays(seq))


# velocities made by finite differences of positions (x fps): the position tolerance TOL (m)
# becomes TOL * fps (m/s) there
FD_FIELDS = ("trunk_joint_vel", "root_vel_stance", "root_vel")


def assert_outputs_close(a: model.Outputs, b: model.Outputs, tol=TOL, fps=30.0):
    for f in dataclasses.fields(a):
        x, y = np.asarray(getattr(a, f.name)), np.asarray(getattr(b, f.name))
        assert x.shape == y.shape, f.name
        t = tol * fps if f.name in FD_FIELDS else tol
        np.testing.assert_allclose(x, y, rtol=t, atol=t, err_msg=f.name)


@pytest.fixture(scope="module")
def setup():
    cfg = model.ModelConfig(**SMALL)
    params = model.init_params(jax.random.PRNGKey(0), cfg)
    seq = random_sequence(T_MAIN)
    init = inputs.init_from_ground_truth(seq)
    # the same jit wrapper as `imuhoi infer` offline, so the CLI test reuses that compilation
    jrun, jstep = jax.jit(model.run, static_argnums=1), jax.jit(model.step, static_argnums=1)
    return {
        "cfg": cfg, "params": params, "seq": seq, "init": init, "x": inputs.prepare_inputs(seq, cfg, init),
        "run": lambda p, x, i: jrun(p, cfg, x, i), "step": lambda p, c, f: jstep(p, cfg, c, f), "jstep": jstep,
        "init_carry": jax.jit(model.init_carry, static_argnums=1),
    }  # fmt: skip


@pytest.fixture(scope="module")
def main_out(setup):
    s = setup
    return s["run"](s["params"], s["x"], s["init"])


def stream(s, frames):
    carry = s["init_carry"](s["params"], s["cfg"], s["init"])
    outs = []
    for t in range(frames.imu_acc.shape[0]):
        carry, o = s["step"](s["params"], carry, frame_at(frames, t))
        outs.append(o)
    return carry, jax.tree.map(lambda *a: np.stack(a), *outs)


# ------------------------------------------------------------------------ run / step / vmap
def test_run_matches_step_loop(setup, main_out):
    carry, streamed = stream(setup, np_frames(setup["seq"]))
    assert_outputs_close(main_out, streamed)
    assert setup["jstep"]._cache_size() == 1  # one compilation for 200 frames
    assert np.isfinite(np.asarray(carry.root)).all()


def test_vmap_equals_per_sequence(setup, main_out):
    s = setup
    seq2 = random_sequence(T_MAIN, seed=5, height=1.9)
    init2 = inputs.init_from_ground_truth(seq2, velocities="backward", frame=3)
    x2 = inputs.prepare_inputs(seq2, s["cfg"], init2)
    single2 = s["run"](s["params"], x2, init2)
    batched = jax.jit(jax.vmap(lambda p, x, i: model.run(p, s["cfg"], x, i), in_axes=(None, 0, 0)))(
        s["params"], inputs.stack_trees([s["x"], x2]), inputs.stack_trees([s["init"], init2]))
    assert_outputs_close(jax.tree.map(lambda a: a[0], batched), main_out)
    assert_outputs_close(jax.tree.map(lambda a: a[1], batched), single2)


def test_rnn_group_fused_equals_separate():
    rng = np.random.default_rng(3)
    fill = lambda tree: jax.tree.map(lambda a: rng.uniform(-0.4, 0.4, a.shape).astype(np.float32), tree)
    ps = [fill(jax.eval_shape(lambda: nn.rnn_init(jax.random.PRNGKey(0), n, 4, 8, 2, n_init=5))) for n in (3, 6, 7)]
    xs = [rng.normal(size=(20, n)).astype(np.float32) for n in (3, 6, 7)]
    sts = [tuple(rng.normal(size=(2, 2, 8)).astype(np.float32)) for _ in ps]
    for step in (False, True):
        xx = [x[0] for x in xs] if step else xs
        sep, fused = jax.jit(lambda ps, xx, sts: [nn.rnn_group(ps, xx, sts, step, fuse=f) for f in (False, True)])(
            ps, xx, sts)  # fmt: skip
        for (ya, sa), (yb, sb) in zip(sep, fused):
            np.testing.assert_allclose(ya, yb, atol=1e-6)
            for a, b in zip(jax.tree.leaves(sa), jax.tree.leaves(sb)):
                np.testing.assert_allclose(a, b, atol=1e-6)


def test_step_traces_once(setup):
    s = setup
    frames = np_frames(random_sequence(5, seed=9))
    bad = frames.replace(imu_ori=frames.imu_ori.copy())
    bad.imu_ori[2, 3] = np.nan
    carry = s["init_carry"](s["params"], s["cfg"], s["init"])
    s["step"](s["params"], carry, frame_at(frames, 0))  # make sure it is compiled
    n0 = s["jstep"]._cache_size()
    for t in range(5):
        carry, _ = s["step"](s["params"], carry, frame_at(bad, t))
    assert s["jstep"]._cache_size() == n0 == 1  # new values, NaN frames: no recompilation


# ------------------------------------------------------------------------ outputs and structure
def test_output_shapes_T1(setup):
    s = setup
    seq = random_sequence(1, seed=2)
    init = inputs.init_from_ground_truth(seq)
    x = jax.eval_shape(lambda f, i: inputs.make_inputs(f, i, 30.0), inputs.frames_from_arrays(seq), init)
    check_shapes(jax.eval_shape(lambda p, x, i: model.run(p, s["cfg"], x, i), s["params"], x, init), 1, values=False)


def check_shapes(out, T, values=True):
    shapes = {"pose": (24, 3, 3), "global_rot": (24, 3, 3), "joints": (24, 3), "root": (3,), "wrists": (2, 3),
              "reduced_pose_6d": (10, 6), "joint_vel": (8, 3), "obj_pos": (3,), "obj_pos_fk_left": (3,),
              "obj_pos_fk_right": (3,), "obj_pos_imu": (3,), "gate_weights": (3,), "gate_logits": (3,),
              "contact_prob": (2,), "contact_prior": (3,), "foot_contact_prob": (2,), "obj_vel": (3,),
              "hand_vel": (2, 3), "offset_dir": (2, 3), "offset_len": (2,), "invalid_frame": ()}  # fmt: skip
    for k, tail in shapes.items():
        assert getattr(out, k).shape == (T, *tail), k
    for f in dataclasses.fields(out):
        assert getattr(out, f.name).shape[0] == T, f.name
        if not values:
            continue
        assert np.isfinite(np.asarray(getattr(out, f.name), np.float32)).all(), f.name


def test_params_tree(setup):
    p = setup["params"]
    assert set(p) == {"stage1", "stage2", "stage3"}
    assert p["stage3"]["beta"].shape == () and float(p["stage3"]["beta"]) == 5.0
    assert float(p["stage3"]["tau"]) == 5.0 and float(p["stage1"]["temperature"]) == 1.0
    paths = jax.tree_util.tree_flatten_with_path(p)[0]
    for path, leaf in paths:
        assert all(isinstance(k, jax.tree_util.DictKey) and isinstance(k.key, str) for k in path)
        assert isinstance(leaf, jax.Array) and leaf.dtype == jnp.float32
    # torch layout of an LSTM layer: w_ih (4H, in)
    assert p["stage2"]["legs_vel"]["lstm"]["l0"]["w_ih"].shape == (4 * 16, 16)


def test_config_round_trip():
    cfg = model.ModelConfig(**SMALL, head="fk_only", beta=2.0)
    assert model.ModelConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert model.ModelConfig.from_json(json.dumps({"model": cfg.to_dict()})) == cfg
    assert hash(cfg) == hash(model.ModelConfig.from_dict(cfg.to_dict()))
    with pytest.raises(ValueError, match="unknown key.*poser_size"):
        model.ModelConfig.from_dict({"poser_size": 3})
    with pytest.raises(ValueError, match="head"):
        model.ModelConfig(head="both")
    with pytest.raises(ValueError, match="poser_hidden"):
        model.ModelConfig(poser_hidden=0)


# ------------------------------------------------------------------------ gradients, long sequences
@pytest.fixture(scope="module")
def long_grad(setup):
    s = setup
    T = 3000
    seq = random_sequence(T, seed=3)
    init = inputs.init_from_ground_truth(seq)
    x = inputs.prepare_inputs(seq, s["cfg"], init)
    target = jnp.asarray(seq["obj_pos"])

    def loss(params):
        out = model.run(params, s["cfg"], x, init)
        return jnp.mean(jnp.sum((out.obj_pos - target) ** 2, -1)), out

    (val, out), grads = jax.jit(jax.value_and_grad(loss, has_aux=True))(s["params"])
    return val, out, grads, T


@pytest.mark.slow  # gradient through 3000 frames
def test_long_sequence_no_nan_gradient(long_grad):
    val, out, grads, T = long_grad
    assert np.isfinite(float(val))
    check_shapes(out, T)
    for path, g in jax.tree_util.tree_flatten_with_path(grads)[0]:
        assert np.isfinite(np.asarray(g)).all(), jax.tree_util.keystr(path)


@pytest.mark.slow  # gradient through 3000 frames
def test_fused_position_gradient_reaches_pose_and_gate(long_grad):
    _, _, grads, _ = long_grad
    arms = jax.tree.leaves(grads["stage2"]["arms_pose"])
    assert max(float(jnp.abs(g).max()) for g in arms) > 0.0  # differentiable FK: not cut as in the official code
    assert abs(float(grads["stage3"]["beta"])) > 0.0
    assert abs(float(grads["stage3"]["tau"])) > 0.0
    assert max(float(jnp.abs(g).max()) for g in jax.tree.leaves(grads["stage1"]["contact"])) > 0.0


# ------------------------------------------------------------------------ paper formulas
def test_fk_branch_position_eq6():
    rng = np.random.default_rng(0)
    wrist = rng.normal(size=(5, 3)).astype(np.float32)
    R = Rotation.random(5, random_state=1).as_matrix().astype(np.float32)
    out = rng.normal(size=(5, 4)).astype(np.float32)
    u, length = stage3.fk_offset(jnp.asarray(out))
    u_ref = out[:, :3] / np.linalg.norm(out[:, :3], axis=-1, keepdims=True)
    l_ref = np.log1p(np.exp(out[:, 3])) + 1e-4
    np.testing.assert_allclose(u, u_ref, atol=1e-6)
    np.testing.assert_allclose(length, l_ref, rtol=1e-6)
    p = stage3.fk_position(jnp.asarray(wrist), jnp.asarray(R), u, length)
    np.testing.assert_allclose(p, wrist + np.einsum("nij,nj->ni", R, u_ref * l_ref[:, None]), atol=1e-5)


def test_imu_branch_is_integration_when_gate_pinned():
    rng = np.random.default_rng(1)
    T, dt = 50, 1 / 30
    v = rng.normal(size=(T, 3)).astype(np.float32)
    p0 = np.array([0.5, 1.0, -0.2], np.float32)
    w = jnp.tile(jnp.array([0.0, 0.0, 1.0]), (T, 1))
    fk = jnp.asarray(rng.normal(size=(T, 3)) * 100, jnp.float32)  # must not leak in
    p, p_imu = stage3.fuse_sequence(jnp.asarray(p0), w, fk, -fk, jnp.asarray(v), dt)
    np.testing.assert_allclose(p, p0 + np.cumsum(v * dt, 0), atol=1e-5)
    np.testing.assert_allclose(p_imu, p, atol=1e-6)
    # a general gate: Eq. (7) then Eq. (9) frame by frame in numpy
    w = jax.nn.softmax(jnp.asarray(rng.normal(size=(T, 3)), jnp.float32), -1)
    p, _ = stage3.fuse_sequence(jnp.asarray(p0), w, fk, -fk, jnp.asarray(v), dt)
    ref, prev, wn, fkn = [], p0.astype(np.float64), np.asarray(w), np.asarray(fk)
    for t in range(T):
        prev = wn[t, 0] * fkn[t] - wn[t, 1] * fkn[t] + wn[t, 2] * (prev + v[t] * dt)
        ref.append(prev)
    np.testing.assert_allclose(p, np.array(ref), atol=1e-4)


def test_imu_only_output_is_cumsum(setup, main_out):
    fps = setup["cfg"].fps
    ref = np.asarray(setup["init"].obj_pos) + np.cumsum(np.asarray(main_out.obj_vel) / fps, 0)
    np.testing.assert_allclose(main_out.obj_pos_imu_only, ref, atol=1e-5)


def test_gate_follows_prior_when_z_zero():
    prior = jnp.array([0.98, 0.01, 0.01])
    w = stage3.gate_weights(jnp.zeros(3), prior, 5.0, 5.0)
    assert float(w[0]) > 0.9
    np.testing.assert_allclose(w, np.array([0.98, 0.01, 0.01]) + 1e-6 * 0, atol=1e-4)  # β = τ: w ∝ π
    # the general formula against numpy
    rng = np.random.default_rng(2)
    z, pi = rng.normal(size=(4, 3)), rng.dirichlet(np.ones(3), 4)
    lg = (z + 2.0 * np.log(pi + 1e-6)) / 0.7
    ref = np.exp(lg - lg.max(-1, keepdims=True))
    ref /= ref.sum(-1, keepdims=True)
    np.testing.assert_allclose(stage3.gate_weights(jnp.asarray(z), jnp.asarray(pi), 2.0, 0.7), ref, rtol=1e-5)
    # head switch: FK-only renormalises over L, R; IMU-only pins the IMU branch
    fk = np.asarray(stage3.gate_weights(jnp.asarray(z), jnp.asarray(pi), 2.0, 0.7, "fk_only"))
    e = np.exp(lg[:, :2] - lg[:, :2].max(-1, keepdims=True))
    np.testing.assert_allclose(fk[:, :2], e / e.sum(-1, keepdims=True), rtol=1e-5)
    assert (fk[:, 2] == 0).all()
    np.testing.assert_array_equal(stage3.gate_weights(jnp.asarray(z), jnp.asarray(pi), 2.0, 0.7, "imu_only"),
                                  np.tile([0.0, 0.0, 1.0], (4, 1)))  # fmt: skip


def _gate_ref(z, pi, beta, tau, head, cap=None):
    """Paper Eq. (8) per frame in numpy (the last axis), with the head switch and the contact cap."""
    lg = (z + beta * np.log(pi + 1e-6)) / max(tau, 1e-3)
    if head == "imu_only":
        return np.broadcast_to([0.0, 0.0, 1.0], z.shape)
    if head == "fk_only":
        e = np.exp(lg[..., :2] - lg[..., :2].max(-1, keepdims=True))
        return np.concatenate([e / e.sum(-1, keepdims=True), np.zeros_like(lg[..., :1])], -1)
    w = np.exp(lg - lg.max(-1, keepdims=True))
    w /= w.sum(-1, keepdims=True)
    if cap is not None:
        fk = w[..., :2] * cap
        w = np.concatenate([fk, 1.0 - fk.sum(-1, keepdims=True)], -1)
    return w


@pytest.mark.parametrize("head", ["fusion", "fk_only", "imu_only", "capped"])
def test_gate_weights_on_one_frame_and_on_batches(head):
    """The gate on one frame (``model.step``: shapes (3,)) and on a batch of sequences (B, T, 3)
    (training's vmap sees (T, 3), evaluation batches) equals the per-frame formula; tau below 1e-3
    is clipped there, never divided by; the dtype is the inputs'."""
    rng = np.random.default_rng(4)
    z, pi = rng.normal(0, 2, (2, 5, 3)), rng.dirichlet(np.ones(3), (2, 5))
    cap = rng.random((2, 5, 2)) if head == "capped" else None
    h = "fusion" if head == "capped" else head
    for beta, tau in ((2.0, 0.7), (1.5, 1e-5)):
        ref = _gate_ref(z, pi, beta, tau, h, cap)
        got = stage3.gate_weights(jnp.asarray(z), jnp.asarray(pi), beta, tau, h, None if cap is None else jnp.asarray(cap))
        np.testing.assert_allclose(np.asarray(got), ref, rtol=2e-5, atol=1e-6)
        one = stage3.gate_weights(jnp.asarray(z[1, 3]), jnp.asarray(pi[1, 3]), beta, tau, h,
                                  None if cap is None else jnp.asarray(cap[1, 3]))  # fmt: skip
        np.testing.assert_allclose(np.asarray(one), ref[1, 3], rtol=2e-5, atol=1e-6)
    # the weights keep the inputs' dtype (a bfloat16 model's scan carry stays bfloat16)
    bf = lambda a: None if a is None else jnp.asarray(a, jnp.bfloat16)  # noqa: E731
    assert stage3.gate_weights(bf(z), bf(pi), 2.0, 0.7, h, bf(cap)).dtype == jnp.bfloat16
    with pytest.raises(ValueError, match="head: expected one of .* found 'fk'"):
        stage3.gate_weights(jnp.asarray(z), jnp.asarray(pi), 1.0, 1.0, "fk")


def test_contact_prior_and_foot_weight():
    p = jnp.array([[0.9, 0.2], [0.1, 0.3], [0.5, 0.5]])
    np.testing.assert_allclose(stage1.contact_prior(p), [[0.9, 0.2, 0.1], [0.1, 0.3, 0.7], [0.5, 0.5, 0.5]], atol=1e-7)
    fp = jnp.array([[0.2, 0.3], [0.7, 0.1], [0.95, 0.99]])
    np.testing.assert_allclose(stage2.foot_weight(fp), [0.0, 0.5, 1.0], atol=1e-6)


def test_floor_constraint():
    cfg = model.ModelConfig(**SMALL)
    jr = jnp.asarray(body.forward_kinematics(body.default_offsets(1.8), jnp.tile(jnp.eye(3), (24, 1, 1)), jnp.zeros(3))[1])
    r = stage2.root_update(cfg, jnp.array([0.0, 0.5, 0.0]), jnp.array([0.3, -3.0, 0.0]), jr)  # pushed into the floor
    lowest = float(jnp.min(jr[list(stage2.FLOOR_JOINTS), 1] + r[1]))
    assert abs(lowest - cfg.floor_y) < 1e-6
    np.testing.assert_allclose(np.asarray(r)[[0, 2]], [0.3 / 30, 0.0], atol=1e-7)  # horizontal motion untouched
    r2 = stage2.root_update(cfg, jnp.array([0.0, 2.0, 0.0]), jnp.array([0.0, -3.0, 0.0]), jr)
    np.testing.assert_allclose(r2[1], 2.0 - 0.1, atol=1e-6)  # above the floor: plain integration
    off = stage2.root_update(dataclasses.replace(cfg, floor_constraint=False), jnp.array([0.0, 0.5, 0.0]),
                             jnp.array([0.0, -3.0, 0.0]), jr)  # fmt: skip
    np.testing.assert_allclose(off[1], 0.4, atol=1e-6)


def test_run_respects_floor_and_root_start(setup, main_out):
    feet = np.asarray(main_out.joints)[:, list(stage2.FLOOR_JOINTS), 1]
    assert feet.min(-1).min() >= setup["cfg"].floor_y - 1e-5  # (the clamping itself: test_floor_constraint)
    ref = np.asarray(setup["init"].root) + np.asarray(main_out.root_vel[0]) / setup["cfg"].fps
    np.testing.assert_allclose(np.asarray(main_out.root)[0, [0, 2]], ref[[0, 2]], atol=1e-6)  # r(0) = r(-1) + v(0) Δt
    np.testing.assert_allclose(main_out.joints, np.asarray(main_out.joints_rel) + np.asarray(main_out.root)[:, None], atol=1e-6)


def test_sensor_joints_take_imu_orientation(setup, main_out):
    g = np.asarray(main_out.global_rot)
    np.testing.assert_allclose(g[:, list(stage2.SENSOR_JOINTS)], setup["seq"]["imu_ori"], atol=1e-5)
    for j in stage2.COPY_JOINTS:
        np.testing.assert_allclose(g[:, j], g[:, body.SMPL_PARENTS[j]], atol=1e-6)
    # pose = IK of the global rotations; FK of it gives them back
    gr, jts = body.forward_kinematics(setup["init"].offsets, main_out.pose, main_out.root)
    np.testing.assert_allclose(gr, g, atol=2e-5)
    np.testing.assert_allclose(jts, main_out.joints, atol=2e-5)
    # the wrists feed Stage III: p_FK = p_H + R_O u l
    ref = np.asarray(main_out.wrists[:, 0]) + np.einsum("tij,tj->ti", setup["seq"]["obj_imu_ori"],
                                                        np.asarray(main_out.offset_dir[:, 0] * main_out.offset_len[:, 0, None]))  # fmt: skip
    np.testing.assert_allclose(main_out.obj_pos_fk_left, ref, atol=1e-5)


def test_weights_and_prior_consistent(main_out):
    w = np.asarray(main_out.gate_weights)
    np.testing.assert_allclose(w.sum(-1), 1.0, atol=1e-5)
    fused = w[:, :1] * main_out.obj_pos_fk_left + w[:, 1:2] * main_out.obj_pos_fk_right + w[:, 2:] * main_out.obj_pos_imu
    np.testing.assert_allclose(main_out.obj_pos, fused, atol=1e-5)
    prob = np.asarray(main_out.contact_prob)
    np.testing.assert_allclose(main_out.contact_prior[:, 2], 1 - prob.max(-1), atol=1e-6)


def test_root_override_reruns_stage3(setup, main_out):
    """The "without root translation" hook: Stage III re-run with ground-truth-root wrists
    (``run(..., root_override=)`` calls exactly this ``run_stage3``)."""
    s = setup
    gt_root = jnp.asarray(s["seq"]["root"])
    s1 = {k: getattr(main_out, k) for k in ("contact_prob", "contact_prior", "obj_vel")}
    s3 = jax.jit(lambda p, x, i, s1, jr, r: model.run_stage3(p, s["cfg"], x, i, s1, jr, r))(
        s["params"], s["x"], s["init"], s1, main_out.joints_rel, main_out.root)
    np.testing.assert_allclose(s3["obj_pos"], main_out.obj_pos, atol=1e-5)  # same inputs: same as run
    s3 = jax.jit(lambda p, x, i, s1, jr, r: model.run_stage3(p, s["cfg"], x, i, s1, jr, r))(
        s["params"], s["x"], s["init"], s1, main_out.joints_rel, gt_root)
    shift = np.asarray(gt_root - main_out.root)  # the wrists move with the root; u, l do not change
    assert np.abs(shift).max() > 1e-2
    np.testing.assert_allclose(np.asarray(s3["obj_pos_fk_left"] - main_out.obj_pos_fk_left), shift, atol=1e-5)
    np.testing.assert_allclose(s3["offset_dir"], main_out.offset_dir, atol=1e-6)


# ------------------------------------------------------------------------ initial state
def test_init_from_calibration():
    R = Rotation.from_euler("y", 70, degrees=True).as_matrix() @ Rotation.from_euler("x", 5, degrees=True).as_matrix()
    head = inputs.heading_rotation(R)
    np.testing.assert_allclose(head, Rotation.from_euler("y", 70, degrees=True).as_matrix(), atol=1e-6)
    init = inputs.init_from_calibration([0.4, 0.8, 0.5], height=1.6, heading=head, root_xz=(1.0, 2.0))
    off = body.default_offsets(1.6)
    np.testing.assert_allclose(init.root, [1.0, off[0, 1], 2.0], atol=1e-6)
    assert float(jnp.abs(init.joint_vel).max()) == 0.0 and float(jnp.abs(init.obj_vel).max()) == 0.0
    feet_y = np.asarray(init.joints)[list(stage2.FLOOR_JOINTS), 1]
    assert 0.0 < feet_y.min() < 0.05  # standing on the floor
    np.testing.assert_allclose(init.obj_rot, np.eye(3))
    with pytest.raises(ValueError, match="obj_pos"):
        inputs.init_from_calibration([0.0, np.nan, 0.0])


def test_init_from_ground_truth_velocities():
    seq = random_sequence(10, seed=4)
    init = inputs.init_from_ground_truth(seq, frame=4, velocities="backward")
    _, j = body.forward_kinematics(seq["offsets"], seq["pose"][3:5], seq["root"][3:5])
    np.testing.assert_allclose(init.joints, j[1], atol=1e-5)
    np.testing.assert_allclose(init.joint_vel, (np.asarray(j[1]) - np.asarray(j[0])) * 30, atol=1e-3)
    np.testing.assert_allclose(init.obj_vel, (seq["obj_pos"][4] - seq["obj_pos"][3]) * 30, atol=1e-4)
    assert float(jnp.abs(inputs.init_from_ground_truth(seq).joint_vel).max()) == 0.0
    no_gt = {k: v for k, v in seq.items() if k != "pose"}
    with pytest.raises(ValueError, match="'pose'"):
        inputs.init_from_ground_truth(no_gt)


# ------------------------------------------------------------------------ bad input
def corrupt(seq):
    bad = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in seq.items()}
    bad["obj_imu_acc"][17] = np.nan  # one bad object sample
    bad["imu_acc"][50:60, 4] = np.nan  # left forearm dropped for 10 frames
    bad["imu_ori"][50:60, 4] = np.nan
    bad["imu_ori"][120, 2] = 0.0  # a zero "rotation" from the right lower leg
    return bad


def test_invalid_input_error_names_frame_and_sensor(setup):
    bad = corrupt(setup["seq"])
    with pytest.raises(ValueError, match=r"frame 17: sensor 'object'"):
        inputs.prepare_inputs(bad, setup["cfg"], setup["init"])
    bad["obj_imu_acc"][17] = 0.0
    with pytest.raises(ValueError, match=r"frame 50: sensor 'left_forearm'"):
        inputs.check_inputs(bad)
    bad["imu_acc"][50:60, 4] = 0.0
    bad["imu_ori"][50:60, 4] = np.eye(3)
    with pytest.raises(ValueError, match=r"frame 120: sensor 'right_lower_leg'.*not a rotation"):
        inputs.check_inputs(bad)
    with pytest.raises(ValueError, match="imu_ori.*expected shape"):
        inputs.check_inputs({**bad, "imu_ori": bad["imu_ori"][:, :5]})
    with pytest.raises(ValueError, match="fps"):
        inputs.prepare_inputs({**setup["seq"], "fps": 60.0}, setup["cfg"], setup["init"])


def test_invalid_input_hold_offline_and_streaming(setup):
    s = setup
    bad = corrupt(s["seq"])
    x = inputs.prepare_inputs(bad, s["cfg"], s["init"], on_invalid="hold")
    out = s["run"](s["params"], x, s["init"])
    flagged = np.zeros(T_MAIN, bool)
    flagged[[17, 120]] = True
    flagged[50:60] = True
    np.testing.assert_array_equal(out.invalid_frame, flagged)
    for f in dataclasses.fields(out):
        assert np.isfinite(np.asarray(getattr(out, f.name), np.float32)).all(), f.name
    held = np.asarray(x.imu_ori)
    np.testing.assert_array_equal(held[50:60, 4], np.broadcast_to(s["seq"]["imu_ori"][49, 4], (10, 3, 3)))
    np.testing.assert_array_equal(np.asarray(x.obj_acc)[17], s["seq"]["obj_imu_acc"][16])
    # the streaming step holds the same samples and never lets NaN into its carry
    carry, streamed = stream(s, np_frames(bad))
    assert all(np.isfinite(np.asarray(a)).all() for a in jax.tree.leaves(carry))
    assert_outputs_close(out, streamed)
    # a sensor missing from frame 0 holds its rest orientation from S0 until it appears
    bad0 = {**s["seq"], "obj_imu_ori": s["seq"]["obj_imu_ori"].copy()}
    bad0["obj_imu_ori"][:3] = np.nan
    x0 = inputs.prepare_inputs(bad0, s["cfg"], s["init"], on_invalid="hold")
    np.testing.assert_allclose(np.asarray(x0.obj_ori)[:3], np.broadcast_to(s["init"].obj_rot, (3, 3, 3)))
    with pytest.raises(ValueError, match="on_invalid"):
        inputs.prepare_inputs(bad0, s["cfg"], s["init"], on_invalid="skip")


# ------------------------------------------------------------------------ the infer command
def test_infer_command_offline_and_stream(tmp_path, setup, capsys):
    from imuhoi_jax import cli

    seq = {**setup["seq"], "schema": 1, "imu_acc": setup["seq"]["imu_acc"].copy()}
    seq["imu_acc"][5, 1] = np.nan
    np.savez(tmp_path / "in.npz", **seq)
    cfg_path = tmp_path / "cfg.json"
    cfg_path.write_text(json.dumps({"model": setup["cfg"].to_dict()}))
    base = ["infer", "--input", str(tmp_path / "in.npz"), "--config", str(cfg_path)]
    assert cli.main(base + ["--out", str(tmp_path / "a.npz")]) == 2
    err = capsys.readouterr().err
    assert "frame 5" in err and "left_lower_leg" in err
    for extra, name in ((["--on-invalid", "hold"], "a"), (["--on-invalid", "hold", "--stream"], "b")):
        assert cli.main(base + ["--out", str(tmp_path / f"{name}.npz")] + extra) == 0
        assert "RANDOMLY INITIALISED" in capsys.readouterr().err
    a, b = np.load(tmp_path / "a.npz"), np.load(tmp_path / "b.npz")
    for k in ("pose", "root", "joints", "obj_pos", "obj_pos_fk_left", "obj_pos_fk_right", "obj_pos_imu", "gate_weights",
              "contact_prob", "contact_prior", "foot_contact_prob", "obj_vel"):  # fmt: skip
        assert k in a.files and a[k].shape[0] == T_MAIN, k
        np.testing.assert_allclose(a[k], b[k], rtol=TOL, atol=TOL, err_msg=k)
    assert a["invalid_frame"][5] and a["invalid_frame"].sum() == 1
    assert cli.main(base + ["--out", str(tmp_path / "c.npz"), "--calibrated-init"]) == 2
    assert "--obj-pos" in capsys.readouterr().err


def test_fused_init_shifts_only_the_fused_recurrence(setup, main_out):
    """run_stage3(fused_init=p0 + d), fusion head: Eq. 7 carries the shift d through the IMU branch
    only, so the fused output moves by d times the running product of the IMU weights and p_IMU
    by the product up to the frame before (numpy, from the gate weights, which do not move); the
    FK branches (Eq. 4 offsets from the calibration) and the IMU-only integration keep init's
    start. The imu_only head moves by d exactly."""
    cfg, params, x, init = setup["cfg"], setup["params"], setup["x"], setup["init"]
    s1 = {k: getattr(main_out, k) for k in ("contact_prob", "contact_prior", "obj_vel")}
    d = jnp.array([0.1, -0.05, 0.2])
    run3 = jax.jit(lambda q, head: model.run_stage3(params, cfg, x, init, s1, main_out.joints_rel, main_out.root,
                                                    head, q), static_argnums=1)  # fmt: skip
    for head in ("fusion", "imu_only"):
        a, b = run3(init.obj_pos, head), run3(init.obj_pos + d, head)
        w_imu = np.asarray(a["gate_weights"], np.float64)[:, 2]
        if head == "fusion":
            assert 0.05 < w_imu[:5].min() and w_imu[:5].max() < 0.95  # a real blend
        carried = np.cumprod(w_imu)[:, None] * np.asarray(d)
        np.testing.assert_allclose(np.asarray(b["obj_pos"] - a["obj_pos"]), carried, atol=2e-6, err_msg=head)
        before = np.concatenate([np.asarray(d)[None], carried[:-1]])
        np.testing.assert_allclose(np.asarray(b["obj_pos_imu"] - a["obj_pos_imu"]), before, atol=2e-6, err_msg=head)
        for k in ("obj_pos_fk_left", "obj_pos_fk_right", "gate_weights", "obj_pos_imu_only"):
            np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=f"{head} {k}")
    # fused_init = init's position is the default (model.run's own output)
    np.testing.assert_allclose(np.asarray(run3(init.obj_pos, "fusion")["obj_pos"]), main_out.obj_pos, atol=1e-5)


def test_gate_branch_target():
    """The gate's target from contact: the holding hand's FK branch, halves in a two-hand hold,
    the IMU branch when no hand holds."""
    from imuhoi_jax.train.loop import gate_branch_target

    c = jnp.array([[False, False], [True, False], [False, True], [True, True]])
    np.testing.assert_allclose(np.asarray(gate_branch_target(c)),
                               [[0, 0, 1], [1, 0, 0], [0, 1, 0], [0.5, 0.5, 0]], atol=0)


def test_gate_contact_cap():
    """cfg.gate_contact_cap: each FK weight times its hand's contact probability, the IMU branch
    takes the rest (numpy), and analysis.gate_weights applies the same cap."""
    from imuhoi_jax.evaluation import analysis

    rng = np.random.default_rng(1)
    z = rng.normal(0, 2, (9, 3)).astype(np.float32)
    logit = rng.normal(0, 2, (9, 2)).astype(np.float32)
    prob = 1 / (1 + np.exp(-logit))
    prior = np.asarray(stage1.contact_prior(jnp.asarray(prob)))
    logits = (z + 5.0 * np.log(prior + 1e-6)) / 5.0
    w = np.exp(logits - logits.max(-1, keepdims=True))
    w /= w.sum(-1, keepdims=True)
    ref = np.concatenate([w[:, :2] * prob, 1 - (w[:, :2] * prob).sum(-1, keepdims=True)], -1)
    got = stage3.gate_weights(jnp.asarray(z), jnp.asarray(prior), 5.0, 5.0, "fusion", jnp.asarray(prob))
    np.testing.assert_allclose(np.asarray(got), ref, rtol=1e-5, atol=1e-6)
    assert np.all(np.asarray(got)[:, :2] <= prob + 1e-6)
    zeros = jnp.zeros((9, 3))
    fx = analysis.Fixed(z=jnp.asarray(z), contact_logits=jnp.asarray(logit), prior=jnp.asarray(prior), p_left=zeros,
                        p_right=zeros, obj_vel=zeros, p0=jnp.zeros(3), gt_obj_pos=zeros, obj_pos_imu_only=zeros,
                        model_obj_pos=zeros, beta=jnp.float32(5.0), tau=jnp.float32(5.0), contact_cap=True)
    np.testing.assert_allclose(np.asarray(analysis.gate_weights(fx, 5.0, 5.0)), ref, rtol=1e-5, atol=1e-6)


def test_stance_foot_vel_is_the_exact_root_velocity(setup):
    """With cfg.stance_foot_vel, true joints and true foot velocities give the true root velocity
    whichever foot the contact head picks (J_f = root + J_rel,f); the TransPose rule (the flag off)
    is off by the picked foot's world velocity."""
    s = setup
    seq, x, fps = s["seq"], s["x"], 30.0
    p2 = dict(s["params"]["stage2"], stance_bias=jnp.zeros(3))
    _, joints = body.forward_kinematics(jnp.asarray(seq["offsets"]), jnp.asarray(seq["pose"]), jnp.asarray(seq["root"]))
    jr = joints - jnp.asarray(seq["root"])[:, None]
    R0 = x.imu_ori[:, 0]
    T = jr.shape[0]
    pose_out = {"context": jnp.zeros((T, s["cfg"].context_dim)), "joints_rel": jr,
                "joint_vel": stage2.velocity_targets(joints, R0, fps)}
    st = stage2.initial_states(p2, s["init"])
    v_true, _ = stage2.root_velocity_targets(jnp.asarray(seq["root"]), R0, fps)
    outs = {}
    for flag in (True, False):
        cfg = dataclasses.replace(s["cfg"], stance_foot_vel=flag)
        outs[flag], _ = stage2.translation_apply(p2, cfg, x, pose_out, nn.shift_prev(jr), st, step=False)
    np.testing.assert_allclose(outs[True]["root_vel_stance"][1:], v_true[1:], atol=1e-3)  # float32 x fps
    left = np.asarray(outs[False]["foot_contact_prob"][:, 0] >= outs[False]["foot_contact_prob"][:, 1])
    foot_v = np.diff(np.asarray(joints)[:, [10, 11]], axis=0) * fps
    expect = np.asarray(v_true)[1:] - np.where(left[1:, None], foot_v[:, 0], foot_v[:, 1])
    np.testing.assert_allclose(outs[False]["root_vel_stance"][1:], expect, atol=1e-3)


def test_gate_contact_cap_reaches_the_model(setup, main_out):
    """With cfg.gate_contact_cap, model.run's own gate weights are capped by its contact
    probabilities (the switch reaches stage3.heads_apply, not only stage3.gate_weights); the same
    z and prior as the uncapped run, so the cap is the whole difference."""
    s = setup
    cfg = dataclasses.replace(s["cfg"], gate_contact_cap=True)
    out = jax.jit(model.run, static_argnums=1)(s["params"], cfg, s["x"], s["init"])
    w0, p = np.asarray(main_out.gate_weights), np.asarray(main_out.contact_prob)
    ref = np.concatenate([w0[:, :2] * p, 1 - (w0[:, :2] * p).sum(-1, keepdims=True)], -1)
    np.testing.assert_allclose(np.asarray(out.gate_weights), ref, rtol=1e-5, atol=1e-6)
    assert np.abs(ref - w0).max() > 1e-3  # the cap changes something on this sequence
