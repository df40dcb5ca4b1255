"""IMU synthesis (DESIGN section 3) against analytic cases and scipy; the noise model's statistics."""

import dataclasses

import jax
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imuhoi_jax.model import body
from imuhoi_jax.motion import imu
from imuhoi_jax.motion.imu import GRAVITY, NoiseConfig

FPS = 30.0
DT = 1.0 / FPS


def _rand_rot(n, seed):
    return Rotation.random(n, random_state=seed).as_matrix()


# ----------------------------------------------------------------------------------- synthesis


def test_quartic_trajectory_interior_and_edges():
    # p = c t^4: the step-h second difference is exactly 12 c t^2 + 2 c h^2, so the error term
    # tells which step (n = 4 inside, n = 1 near the ends) each frame used.
    T, n, c = 40, 4, np.array([0.3, -0.2, 0.1])
    t = np.arange(T) * DT
    p = c * t[:, None] ** 4
    a = imu.synthesize_acceleration(p, FPS, n=n)
    assert a.dtype == np.float32 and a.shape == (T, 3)
    exp = c * (12 * t[:, None] ** 2)
    inner = slice(n, T - n)
    np.testing.assert_allclose(a[inner], (exp + c * 2 * (n * DT) ** 2)[inner], rtol=1e-5, atol=1e-5)
    for e in list(range(1, n)) + list(range(T - n, T - 1)):
        np.testing.assert_allclose(a[e], exp[e] + c * 2 * DT**2, rtol=1e-5, atol=1e-5)
    assert np.all(a[0] == 0) and np.all(a[-1] == 0)


def test_quadratic_trajectory_exact():
    T = 25
    t = np.arange(T) * DT
    acc = np.array([1.5, -9.0, 0.25])
    p = np.array([0.1, 1.0, -2.0]) + np.array([0.5, 0.0, 1.0]) * t[:, None] + 0.5 * acc * t[:, None] ** 2
    a = imu.synthesize_acceleration(p, FPS)
    np.testing.assert_allclose(a[1:-1], np.broadcast_to(acc, (T - 2, 3)), rtol=0, atol=2e-4)
    # extra axes after time broadcast; short tracks fall back to n = 1 / zeros
    a2 = imu.synthesize_acceleration(np.stack([p, 2 * p], 1), FPS)
    np.testing.assert_allclose(a2[:, 1], 2 * a, rtol=1e-6, atol=1e-6)
    short = imu.synthesize_acceleration(p[:6], FPS)
    np.testing.assert_allclose(short[1:-1], np.broadcast_to(acc, (4, 3)), atol=2e-4)
    assert np.all(imu.synthesize_acceleration(p[:2], FPS) == 0)


def test_jax_input_matches_numpy():
    p = np.random.default_rng(0).standard_normal((30, 2, 3))
    a_np = imu.synthesize_acceleration(p, FPS)
    a_jx = jax.jit(lambda q: imu.synthesize_acceleration(q, FPS))(jax.numpy.asarray(p, "float32"))
    assert isinstance(a_jx, jax.Array)
    # float32 inputs: rounding of p (~1e-7 relative) amplified by fps^2 = 900 in the n = 1 frames
    np.testing.assert_allclose(np.asarray(a_jx), a_np, rtol=1e-5, atol=2e-3)


def test_rigid_rotation_centripetal_acceleration():
    # Object rotating at constant omega about a fixed axis k through c; the IMU sits at r_local.
    # Exact second difference of a sinusoid with step h = n dt: -rho (2 - 2 cos(omega h)) / h^2,
    # rho = the IMU's offset perpendicular to the axis (-> -omega^2 rho as h -> 0).
    T, omega = 90, 2 * np.pi * 0.7
    k = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    c = np.array([0.3, 1.0, -0.2])
    R0 = _rand_rot(1, 1)[0]
    t = np.arange(T) * DT
    obj_rot = Rotation.from_rotvec(k[None] * omega * t[:, None]).as_matrix() @ R0
    r_local = np.array([0.2, -0.1, 0.35])
    obj_pos = c + obj_rot @ r_local
    g = np.broadcast_to(np.eye(3), (T, 24, 3, 3))
    joints = np.zeros((T, 24, 3))
    mount = _rand_rot(1, 2)[0]
    out = imu.synthesize_imus(g, joints, obj_pos, obj_rot, FPS, obj_mount=mount)
    d = obj_pos - c
    rho = d - (d @ k)[:, None] * k
    assert np.allclose(np.linalg.norm(rho, axis=1), np.linalg.norm(rho[0]))  # circle
    for n_used, frames in ((4, range(4, T - 4)), (1, list(range(1, 4)) + list(range(T - 4, T - 1)))):
        h = n_used * DT
        factor = (2 - 2 * np.cos(omega * h)) / h**2
        idx = list(frames)
        np.testing.assert_allclose(out["obj_imu_acc"][idx], -rho[idx] * factor, rtol=0, atol=2e-4)
    # smoothing attenuates omega^2 rho by exactly this factor (n = 4): (2 - 2 cos x) / x^2
    x = omega * 4 * DT
    mag = np.linalg.norm(out["obj_imu_acc"][10])
    np.testing.assert_allclose(mag, omega**2 * np.linalg.norm(rho[0]) * (2 - 2 * np.cos(x)) / x**2, rtol=1e-4)
    assert np.all(out["obj_imu_acc"][[0, -1]] == 0)
    np.testing.assert_allclose(out["obj_imu_ori"], obj_rot @ mount, atol=1e-6)


def test_body_imus_orientation_composition_and_positions():
    T = 12
    rng = np.random.default_rng(3)
    g = _rand_rot(T * 24, 4).reshape(T, 24, 3, 3)
    joints = rng.standard_normal((T, 24, 3))
    mount = _rand_rot(6, 5)
    out = imu.synthesize_imus(g, joints, rng.standard_normal((T, 3)), _rand_rot(T, 6), FPS, body_mount=mount)
    for s, j in enumerate(body.IMU_JOINTS_ORI):
        ref = (Rotation.from_matrix(g[:, j]) * Rotation.from_matrix(mount[s])).as_matrix()
        np.testing.assert_allclose(out["imu_ori"][:, s], ref, atol=1e-6)
    np.testing.assert_allclose(out["imu_acc"], imu.synthesize_acceleration(joints[:, list(body.IMU_JOINTS_POS)], FPS))
    # no mount: the bone's own rotation
    out0 = imu.synthesize_imus(g, joints, np.zeros((T, 3)), _rand_rot(T, 6), FPS)
    np.testing.assert_allclose(out0["imu_ori"], g[:, list(body.IMU_JOINTS_ORI)], atol=1e-7)
    # SMPL vertices replace the joints as position source
    verts = rng.standard_normal((T, 6890, 3))
    outv = imu.synthesize_imus(g, joints, np.zeros((T, 3)), _rand_rot(T, 6), FPS, vertices=verts)
    np.testing.assert_allclose(outv["imu_acc"], imu.synthesize_acceleration(verts[:, list(body.IMU_VERTICES)], FPS))
    with pytest.raises(ValueError, match="vertices"):
        imu.synthesize_imus(g, joints, np.zeros((T, 3)), _rand_rot(T, 6), FPS, vertices=verts[:, :100])
    with pytest.raises(ValueError, match="body_mount"):
        imu.synthesize_imus(g, joints, np.zeros((T, 3)), _rand_rot(T, 6), FPS, body_mount=2 * mount)
    with pytest.raises(ValueError, match="joints"):
        imu.synthesize_imus(g, joints[:, :22], np.zeros((T, 3)), _rand_rot(T, 6), FPS)


def test_obj_ref_offset_moves_the_imu():
    T = 30
    t = np.arange(T) * DT
    obj_rot = Rotation.from_rotvec(np.outer(t, [0, 3.0, 0])).as_matrix()
    obj_pos = np.stack([t, np.ones(T), np.zeros(T)], 1)
    off = np.array([0.1, 0.0, 0.2])
    g = np.broadcast_to(np.eye(3), (T, 24, 3, 3))
    out = imu.synthesize_imus(g, np.zeros((T, 24, 3)), obj_pos, obj_rot, FPS, obj_ref_offset=off)
    np.testing.assert_allclose(out["obj_imu_acc"], imu.synthesize_acceleration(obj_pos - obj_rot @ off, FPS))


# ----------------------------------------------------------------------------------- noise


def _static_imus(T, seed=0, acc=None):
    ori = _rand_rot(T * 6 + T, seed)
    return {"imu_acc": np.zeros((T, 6, 3), np.float32) if acc is None else acc[:, :6],
            "imu_ori": ori[: T * 6].reshape(T, 6, 3, 3).astype(np.float32),
            "obj_imu_acc": np.zeros((T, 3), np.float32) if acc is None else acc[:, 6],
            "obj_imu_ori": ori[T * 6:].astype(np.float32)}


def _stack(d, k_body, k_obj):
    return np.concatenate([np.asarray(d[k_body], np.float64), np.asarray(d[k_obj], np.float64)[:, None]], 1)


def test_noise_config_validation_and_presets():
    assert NoiseConfig().is_clean and NoiseConfig.clean().is_clean
    assert NoiseConfig.training().acc_sigma == 0.1 and NoiseConfig.training().ori_sigma_deg == 0
    assert not NoiseConfig.default().is_clean and NoiseConfig.default().nan_prob == 0
    assert NoiseConfig.robustness().nan_prob > 0
    cfg = NoiseConfig.default()
    assert NoiseConfig.from_dict(cfg.to_dict()) == cfg and hash(cfg) == hash(NoiseConfig.from_dict(cfg.to_dict()))
    with pytest.raises(ValueError, match="acc_sigma"):
        NoiseConfig(acc_sigma=-0.1)
    with pytest.raises(ValueError, match="nan_prob"):
        NoiseConfig(nan_prob=1.5)
    with pytest.raises(ValueError, match="bogus"):
        NoiseConfig.preset("bogus")
    clean = _static_imus(5)
    out = imu.apply_noise(clean, NoiseConfig(), 0)
    for k in clean:
        assert np.array_equal(out[k], clean[k])


def test_white_acceleration_noise_std():
    T, sigma = 2000, 0.1
    clean = _static_imus(T)
    out = imu.apply_noise(clean, NoiseConfig(acc_sigma=sigma), seed=1)
    acc = _stack(out, "imu_acc", "obj_imu_acc")
    assert abs(acc.std() / sigma - 1) < 0.03 and abs(acc.mean()) < 0.005
    assert np.array_equal(out["imu_ori"], clean["imu_ori"])  # orientations untouched
    # no temporal correlation: lag-1 autocorrelation ~ 0 (|r| < 4 / sqrt(N))
    r = np.mean(acc[1:] * acc[:-1]) / acc.var()
    assert abs(r) < 4 / np.sqrt(acc[1:].size)


def test_bias_random_walk_variance_grows_linearly():
    T, rw, n_seeds = 61, 0.2, 150
    clean = _static_imus(T)
    walks = np.stack([_stack(imu.apply_noise(clean, NoiseConfig(acc_bias_rw=rw), s), "imu_acc", "obj_imu_acc")
                      for s in range(n_seeds)])  # (seeds, T, 7, 3)
    assert np.all(walks[:, 0] == 0)  # the walk starts at 0 when acc_bias_sigma = 0
    var = walks.transpose(1, 0, 2, 3).reshape(T, -1).var(axis=1)
    t = np.arange(T) * DT
    expected = rw**2 * t
    n_walks = n_seeds * 21
    tol = 5 * np.sqrt(2 / n_walks)  # ~5 sigma of a variance estimate
    for i in (10, 30, 60):
        assert abs(var[i] / expected[i] - 1) < tol, (i, var[i], expected[i])
    slope = np.polyfit(t, var, 1)[0]
    assert abs(slope / rw**2 - 1) < tol
    # increments are independent: variance of the last-minus-middle equals rw^2 * elapsed time
    inc = walks[:, 60] - walks[:, 30]
    assert abs(inc.var() / (rw**2 * 30 * DT) - 1) < tol


def test_initial_bias_is_constant_offset():
    T, b = 50, 0.05
    clean = _static_imus(T)
    offs = np.stack([_stack(imu.apply_noise(clean, NoiseConfig(acc_bias_sigma=b), s), "imu_acc", "obj_imu_acc")
                     for s in range(60)])
    assert np.allclose(offs, offs[:, :1], atol=1e-7)  # constant over time
    assert abs(offs[:, 0].std() / b - 1) < 5 * np.sqrt(1 / (2 * offs[:, 0].size))


def test_orientation_noise_std_and_gravity_leak():
    T, s_deg = 1500, 2.0
    acc_true = np.random.default_rng(2).standard_normal((T, 7, 3)).astype(np.float32)
    clean = _static_imus(T, acc=acc_true)
    out = imu.apply_noise(clean, NoiseConfig(ori_sigma_deg=s_deg), seed=3)
    R0, R1 = _stack(clean, "imu_ori", "obj_imu_ori"), _stack(out, "imu_ori", "obj_imu_ori")
    E = R1 @ np.swapaxes(R0, -1, -2)
    rv = Rotation.from_matrix(E.reshape(-1, 3, 3)).as_rotvec()
    assert np.all(abs(rv.std(0) / np.deg2rad(s_deg) - 1) < 0.03)
    # the measured free acceleration is the specific force rotated by the wrong orientation
    exp = np.einsum("tsij,tsj->tsi", E, acc_true - GRAVITY) + GRAVITY
    np.testing.assert_allclose(_stack(out, "imu_acc", "obj_imu_acc"), exp, atol=2e-5)


def test_heading_drift_is_a_random_walk_about_world_y():
    T, s_deg, n_seeds = 91, 1.0, 100
    rng = np.random.default_rng(4)
    acc_true = rng.standard_normal((T, 7, 3)).astype(np.float32)
    clean = _static_imus(T, acc=acc_true)
    R0 = _stack(clean, "imu_ori", "obj_imu_ori")
    thetas = []
    for s in range(n_seeds):
        out = imu.apply_noise(clean, NoiseConfig(heading_drift_deg=s_deg), seed=s)
        E = _stack(out, "imu_ori", "obj_imu_ori") @ np.swapaxes(R0, -1, -2)
        rv = Rotation.from_matrix(E.reshape(-1, 3, 3)).as_rotvec().reshape(T, 7, 3)
        assert np.abs(rv[..., [0, 2]]).max() < 1e-5  # about world Y only
        # a heading error leaves gravity alone: acc is just rotated
        np.testing.assert_allclose(_stack(out, "imu_acc", "obj_imu_acc"),
                                   np.einsum("tsij,tsj->tsi", E, acc_true), atol=2e-5)
        thetas.append(rv[..., 1])
    th = np.stack(thetas)  # (seeds, T, 7)
    assert np.all(np.abs(th[:, 0]) < 1e-6)
    var = th.transpose(1, 0, 2).reshape(T, -1).var(1)
    tol = 5 * np.sqrt(2 / (n_seeds * 7))
    for i in (30, 90):
        assert abs(var[i] / (np.deg2rad(s_deg) ** 2 * i * DT) - 1) < tol


def test_misalignment_angle_equals_configured():
    T, ang = 40, 5.0
    acc_true = np.random.default_rng(5).standard_normal((T, 7, 3)).astype(np.float32)
    clean = _static_imus(T, acc=acc_true)
    out = imu.apply_noise(clean, NoiseConfig(misalign_deg=ang), seed=6)
    R0, R1 = _stack(clean, "imu_ori", "obj_imu_ori"), _stack(out, "imu_ori", "obj_imu_ori")
    D = np.swapaxes(R0, -1, -2) @ R1  # R1 = R0 D: a fixed rotation in the sensor frame
    angle = Rotation.from_matrix(D.reshape(-1, 3, 3)).magnitude()
    np.testing.assert_allclose(angle, np.deg2rad(ang), atol=2e-5)
    np.testing.assert_allclose(D, np.broadcast_to(D[:1], D.shape), atol=2e-6)  # constant in time
    axes = Rotation.from_matrix(D[0]).as_rotvec()
    assert len({tuple(np.round(a, 4)) for a in axes}) == 7  # a different axis per sensor
    np.testing.assert_array_equal(out["imu_acc"], clean["imu_acc"])  # acceleration unaffected


def test_dropout_and_nan_samples():
    T, p = 3000, 0.05
    acc_true = np.random.default_rng(7).standard_normal((T, 7, 3)).astype(np.float32)
    clean = _static_imus(T, acc=acc_true)
    out = imu.apply_noise(clean, NoiseConfig(dropout_prob=p), seed=8)
    acc = _stack(out, "imu_acc", "obj_imu_acc")
    ori = _stack(out, "imu_ori", "obj_imu_ori")
    held = np.all(acc[1:] == acc[:-1], axis=-1)  # (T-1, 7): sample repeats the previous output
    frac = held.mean()
    assert abs(frac - p) < 5 * np.sqrt(p * (1 - p) / held.size)
    assert np.array_equal(held, np.all(ori[1:] == ori[:-1], axis=(-1, -2)))
    kept = ~np.concatenate([np.zeros((1, 7), bool), held], 0)
    np.testing.assert_array_equal(acc[kept], _stack(clean, "imu_acc", "obj_imu_acc")[kept])

    q = 0.02
    out = imu.apply_noise(clean, NoiseConfig(nan_prob=q), seed=9)
    acc_nan = np.isnan(_stack(out, "imu_acc", "obj_imu_acc"))
    ori_nan = np.isnan(_stack(out, "imu_ori", "obj_imu_ori"))
    assert np.array_equal(acc_nan.all(-1), acc_nan.any(-1))
    assert np.array_equal(acc_nan.all(-1), ori_nan.all((-1, -2)))
    assert abs(acc_nan.all(-1).mean() - q) < 5 * np.sqrt(q * (1 - q) / (T * 7))


def test_apply_noise_deterministic_and_streams_independent():
    clean = _static_imus(100)
    cfg = NoiseConfig.robustness()
    a, b, c = (imu.apply_noise(clean, cfg, s) for s in (11, 11, 12))
    for k in clean:
        assert a[k].tobytes() == b[k].tobytes()
        assert a[k].tobytes() != c[k].tobytes()
    # turning white noise on does not change the misalignment draw
    m1 = imu.apply_noise(clean, NoiseConfig(misalign_deg=3.0), 5)
    m2 = imu.apply_noise(clean, NoiseConfig(misalign_deg=3.0, acc_sigma=0.5), 5)
    assert np.array_equal(m1["imu_ori"], m2["imu_ori"])


# ----------------------------------------------------------------------------------- jax


@pytest.fixture(scope="module")
def aug_inputs():
    B, T = 4, 200
    ori = _rand_rot(B * T * 7, 10).reshape(B, T, 7, 3, 3).astype(np.float32)
    acc = np.zeros((B, T, 7, 3), np.float32)
    return acc[..., :6, :], ori[..., :6, :, :], acc[..., 6, :], ori[..., 6, :, :]


def _aug(noise):
    return jax.jit(lambda k, a, o, oa, oo: imu.augment_imu_jax(k, a, o, oa, oo, noise))


def test_augment_white_noise_statistics(aug_inputs):
    sigma = 0.1
    a, o, oa, oo = _aug(NoiseConfig(acc_sigma=sigma))(jax.random.PRNGKey(0), *aug_inputs)
    acc = np.concatenate([np.asarray(a), np.asarray(oa)[..., None, :]], -2)
    assert acc.shape == (4, 200, 7, 3)
    assert abs(acc.std() / sigma - 1) < 0.03
    np.testing.assert_array_equal(np.asarray(o), aug_inputs[1])
    # batch elements get independent draws
    assert not np.allclose(acc[0], acc[1])


def test_augment_full_model_matches_numpy_reference(aug_inputs):
    # every term on; the draws are one normal array (B, T + 1, S, 10) (see augment_imu_jax), so the
    # documented error model can be rebuilt independently in float64 with scipy rotations
    cfg = dataclasses.replace(NoiseConfig.default(), ori_sigma_deg=1.0, misalign_deg=4.0, acc_bias_rw=0.05)
    key = jax.random.PRNGKey(2)
    B, T = 4, 200
    acc_in = np.random.default_rng(12).standard_normal((B, T, 7, 3)).astype(np.float32)
    ins = (acc_in[..., :6, :], aug_inputs[1], acc_in[..., 6, :], aug_inputs[3])
    a, o, oa, oo = _aug(cfg)(key, *ins)
    out_acc = np.concatenate([np.asarray(a), np.asarray(oa)[..., None, :]], -2)
    out_ori = np.concatenate([np.asarray(o), np.asarray(oo)[..., None, :, :]], -3).astype(np.float64)

    z = np.asarray(jax.random.normal(key, (B, T + 1, 7, 10)), np.float64)
    zf, zs = z[:, :T], z[:, T]
    deg = np.pi / 180
    steps = zf[..., 9] * cfg.heading_drift_deg * deg * np.sqrt(DT)
    steps[:, 0] = 0
    theta = np.cumsum(steps, 1)
    Ry = Rotation.from_rotvec(np.stack([0 * theta, theta, 0 * theta], -1).reshape(-1, 3))
    W = Rotation.from_rotvec(zf[..., 6:9].reshape(-1, 3) * cfg.ori_sigma_deg * deg)
    E = (Ry * W).as_matrix().reshape(B, T, 7, 3, 3)
    axis = zs[..., 3:6] / np.linalg.norm(zs[..., 3:6], axis=-1, keepdims=True)
    D = Rotation.from_rotvec(axis.reshape(-1, 3) * cfg.misalign_deg * deg).as_matrix().reshape(B, 1, 7, 3, 3)
    R_in = np.concatenate([ins[1], ins[3][..., None, :, :]], -3).astype(np.float64)
    np.testing.assert_allclose(out_ori, E @ R_in @ D, atol=2e-5)
    rw = zf[..., 3:6] * cfg.acc_bias_rw * np.sqrt(DT)
    rw[:, 0] = 0
    exp_acc = (np.einsum("btsij,btsj->btsi", E, acc_in - GRAVITY) + GRAVITY
               + zs[:, None, :, 0:3] * cfg.acc_bias_sigma + np.cumsum(rw, 1) + zf[..., 0:3] * cfg.acc_sigma)
    np.testing.assert_allclose(out_acc, exp_acc, atol=1e-4)
    assert np.max(np.abs(np.swapaxes(out_ori, -1, -2) @ out_ori - np.eye(3))) < 1e-5
