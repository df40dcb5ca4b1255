"""Randomised grasps (``ComposeConfig.grasp_random``, ``SynthConfig.grasp_random``; DESIGN section
13): a random object-IMU mount, grasps anywhere on the object's surface, pick-ups at any wrist
speed up to ``grasp_speed_max``; no object jumps or goes through the floor; at 0 nothing changes.
And the initial state's object frame is the object IMU's (``inputs.object_imu_mount``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from imuhoi_jax.motion import compose, dataset, imu, objects, realmotion
from imuhoi_jax.model import inputs
from imuhoi_jax.motion.compose import ComposeConfig, _lowest, _rest_tilt_deg, _vertices
from imuhoi_jax.rotations_np import geodesic_deg, orthonormality_error
from imuhoi_jax.motion.synth import SynthConfig, _generate, generate_motion

GRASP = ComposeConfig(grasp_random=1.0)
FPS = 30.0


def _segments(mask):
    d = np.diff(np.concatenate([[0], np.asarray(mask, np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _compose(library, seed, cfg=GRASP):
    rng = np.random.default_rng(seed)
    clip = realmotion.augment(library[(seed * 7) % len(library)], rng)
    return compose.compose(clip, rng, cfg), rng


def _same(a: dict, b: dict):
    assert set(a) == set(b)
    for k in a:
        if isinstance(a[k], np.ndarray):
            assert a[k].dtype == b[k].dtype and a[k].tobytes() == b[k].tobytes(), k
        else:
            assert a[k] == b[k], k


@pytest.fixture(scope="module")
def library():
    return realmotion.load_library()


@pytest.fixture(scope="module")
def grasped(library):
    """16 composed sequences, every grasp randomised."""
    return [_compose(library, s)[0] for s in range(16)]


def test_config_validation():
    for cls in (ComposeConfig, SynthConfig):
        for bad in (-0.1, 1.5, float("nan")):
            with pytest.raises(ValueError, match=f"{cls.__name__}.grasp_random"):
                cls(grasp_random=bad)
        with pytest.raises(ValueError, match=f"{cls.__name__}.grasp_speed_max"):
            cls(grasp_speed_max=0.0)
        cfg = cls(grasp_random=0.5, grasp_speed_max=1.2)
        assert cls.from_dict(cfg.to_dict()) == cfg
    assert ComposeConfig.from_dict({"p_idle": 0.1}).grasp_random == 0.0  # older manifests


def test_compose_zero_share_unchanged(library):
    """grasp_random = 0: the same output bytes and rng state whatever grasp_speed_max is, no mount."""
    for seed in range(6):
        a, ra = _compose(library, seed, ComposeConfig())
        b, rb = _compose(library, seed, ComposeConfig(grasp_random=0.0, grasp_speed_max=0.1))
        _same(a, b)
        assert ra.random() == rb.random()
        assert "obj_mount" not in a and "grasp" not in a["activity"].split("+")


def test_compose_deterministic_and_share(library):
    a, _ = _compose(library, 3)
    b, _ = _compose(library, 3)
    _same(a, b)
    half = [("obj_mount" in _compose(library, s, ComposeConfig(grasp_random=0.5))[0]) for s in range(16)]
    assert 0 < sum(half) < 16


def _check_grasped(m) -> tuple[int, int]:
    """A randomised composition's mount, rests, floor, continuity and one-hand grasps (asserted).
    -> (one-hand holds checked, those surface-limited: farther than GRASP_DIST[1] from the centre)."""
    assert "grasp" in m["activity"].split("+")
    M = m["obj_mount"]
    assert orthonormality_error(M) < 1e-12 and np.linalg.det(M) > 0
    spec = compose.OBJECTS[m["object"]]
    R = m["obj_rot"].astype(np.float64)
    p = m["obj_pos"].astype(np.float64)
    c = p - R @ spec.ref_point
    J, G = m["joints"].astype(np.float64), m["global_rot"].astype(np.float64)
    con = m["contact"]
    assert np.all(_lowest(_vertices(spec.name), R, c) > -0.011), "object below the floor"
    free = ~con.any(1)
    assert np.all(_rest_tilt_deg(spec, R[free]) <= GRASP.max_rest_tilt_deg + 1e-3)
    # not held: the object does not move at all; held: no faster than the holding hands carry it
    still = free[1:] & free[:-1]
    dp = np.linalg.norm(np.diff(p, axis=0), axis=-1)
    assert dp[still].max(initial=0.0) == 0.0
    assert np.array_equal(R[1:][still], R[:-1][still])
    hold = con[1:] | con[:-1]  # (T - 1, 2): the hands holding over each step
    W = J[:, [20, 21]]
    dw = np.where(hold, np.linalg.norm(np.diff(W, axis=0), axis=-1), 0.0).max(1)
    lever = np.where(hold, np.linalg.norm(p[:-1, None] - W[:-1], axis=-1), 0.0).max(1)
    ang = np.radians(geodesic_deg(R[:-1], R[1:]))
    assert np.all(dp[~still] <= dw[~still] + ang[~still] * lever[~still] + 1e-4)
    n_hold = n_far = 0
    if "two_hand" in m["activity"]:
        return n_hold, n_far
    for h, j in ((0, 20), (1, 21)):
        for a, b in _segments(con[:, h]):
            sole = np.arange(a, b)[~con[a:b, 1 - h]]  # a hand-over's shared frames aside
            if len(sole) < 2:
                continue
            n_hold += 1
            # rigid: the object centre is fixed in the hand frame
            off = np.einsum("tji,tj->ti", G[sole, j], c[sole] - J[sole, j])
            assert np.abs(off - off[0]).max() < 2e-3, (m["activity"], h, a, b)
            # a grasp anywhere on the surface: 6-12 cm from the centre, or 2-5 cm off it
            q = np.einsum("tji,tj->ti", R[sole], J[sole, j] - c[sole])
            r, sd = np.linalg.norm(q, axis=-1), objects.surface_distance(spec.name, q)
            lo, hi = objects.GRASP_DIST
            assert np.all(sd > objects.GRASP_CLEARANCE[0] - 2e-3) and np.all(r > lo - 2e-3)
            assert np.all((r < hi + 2e-3) | (sd < objects.GRASP_CLEARANCE[1] + 2e-3))
            n_far += int(r[0] > hi)
    return n_hold, n_far


def test_compose_grasps(grasped):
    """Mount, grasp points in the hand frame and on the object, rests, floor, no jumps."""
    n_hold, n_far = np.sum([_check_grasped(m) for m in grasped], 0)
    assert n_hold >= 12 and 0 < n_far < n_hold


def test_compose_pick_up_speeds(grasped):
    """Pick-ups from rest happen at the wrist's speed at that moment, up to grasp_speed_max."""
    speeds = []
    for m in grasped:
        con = m["contact"]
        J = m["joints"].astype(np.float64)
        v = np.linalg.norm(np.gradient(J[:, [20, 21]], axis=0) * FPS, axis=-1)
        c = con.any(1)
        for a in np.flatnonzero(c[1:] & ~c[:-1]) + 1:
            speeds.append(v[a, con[a]].max())
            # the object rests exactly where the hand takes it
            assert np.array_equal(m["obj_pos"][a], m["obj_pos"][a - 1])
    assert len(speeds) >= 8
    assert max(speeds) > 0.8 and max(speeds) <= GRASP.grasp_speed_max + 1e-3


def test_mount_applied(library):
    """obj_imu_ori = obj_rot @ obj_mount (clean), the ground truth stays the object's."""
    m, _ = _compose(library, 5)

    def fn(seed, duration_s, fps, _cfg=None):
        return m

    seq = dataset.make_sequence(0, 1.0, FPS, motion_fn=fn, name="g")
    want = m["obj_rot"].astype(np.float64) @ m["obj_mount"]
    np.testing.assert_allclose(seq.obj_imu_ori, want, atol=1e-6)
    np.testing.assert_array_equal(seq.obj_rot, m["obj_rot"])
    np.testing.assert_array_equal(seq.obj_pos, m["obj_pos"])
    assert "grasp" in seq.activity.split("+")


def _mount_estimates(m, noise_seed=11):
    """(estimate under the default test noise, the effective mount: obj_mount with the default
    noise's miscalibration of the object IMU, from the miscalibration alone)."""
    imus = imu.synthesize_imus(m["global_rot"], m["joints"], m["obj_pos"], m["obj_rot"], FPS,
                               obj_mount=m.get("obj_mount"))
    default = imu.NoiseConfig.preset("default")
    noisy = imu.apply_noise(imus, default, noise_seed, FPS)
    mis = imu.apply_noise(imus, imu.NoiseConfig(misalign_deg=default.misalign_deg), noise_seed, FPS)
    return (inputs.object_imu_mount(m["obj_rot"], noisy["obj_imu_ori"]),
            inputs.object_imu_mount(m["obj_rot"], mis["obj_imu_ori"]))


def test_object_imu_mount_estimate(library):
    default = imu.NoiseConfig.preset("default")
    for seed in (1, 2, 4):
        m, _ = _compose(library, seed)
        est, eff = _mount_estimates(m)
        assert geodesic_deg(est, eff) < 0.5
        assert abs(geodesic_deg(eff, m["obj_mount"]) - default.misalign_deg) < 1e-3
        # identity mount: the estimate is the miscalibration only
        plain = {k: v for k, v in m.items() if k != "obj_mount"}
        est0, eff0 = _mount_estimates(plain)
        assert geodesic_deg(est0, eff0) < 0.5 and geodesic_deg(est0, np.eye(3)) < default.misalign_deg + 0.5
    # clean readings: exact; dropped (NaN) frames are left out
    ori = m["obj_rot"].astype(np.float64) @ m["obj_mount"]
    ori[::3] = np.nan
    assert geodesic_deg(inputs.object_imu_mount(m["obj_rot"], ori), m["obj_mount"]) < 1e-3
    np.testing.assert_array_equal(inputs.object_imu_mount(m["obj_rot"], np.full_like(ori, np.nan)), np.eye(3))


def test_init_state_in_the_object_imu_frame(library):
    m, _ = _compose(library, 2)
    seq = dataset.make_sequence(0, 1.0, FPS, noise=imu.NoiseConfig.preset("default"),
                                motion_fn=lambda *a: m, noise_seed=3, name="g")
    init = inputs.init_from_ground_truth(seq, frame=4)
    M = inputs.object_imu_mount(seq.obj_rot, seq.obj_imu_ori)
    np.testing.assert_allclose(init.obj_rot, seq.obj_rot[4] @ M, atol=1e-5)
    assert geodesic_deg(np.asarray(init.obj_rot), seq.obj_imu_ori[4]) < 2.0  # the IMU's own reading, noise aside
    no_rot = dataclasses.replace(seq, obj_rot=None)
    np.testing.assert_allclose(inputs.init_from_ground_truth(no_rot, frame=4).obj_rot, seq.obj_imu_ori[4], atol=1e-6)


# ---------------------------------------------------------------------------- the generator
def test_synth_cli_grasp_random(tmp_path, capsys):
    from imuhoi_jax import cli
    from imuhoi_jax.io import data

    base = ["synth", "--n-train", "0", "--n-val", "0", "--n-test", "2", "--n-long", "0", "--seed", "3"]
    assert cli.main([*base, "--out", str(tmp_path / "bad"), "--grasp-random", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "SynthConfig.grasp_random" in err[0]
    assert cli.main([*base, "--out", str(tmp_path / "g"), "--grasp-random", "1"]) == 0
    m = data.load_manifest(tmp_path / "g")
    assert m["generator"]["grasp_random"] == 1.0
    assert all("grasp" in v["activity"].split("+") for v in m["sequences"].values())


def test_synth_zero_share_unchanged_and_deterministic():
    cfg = SynthConfig(grasp_random=1.0)
    for seed in range(3):
        _same(generate_motion(seed, 3.0, FPS), generate_motion(seed, 3.0, FPS, SynthConfig(grasp_speed_max=0.2)))
        _same(generate_motion(seed, 3.0, FPS, cfg), generate_motion(seed, 3.0, FPS, cfg))


def test_synth_grasps():
    """Random mount; randomised top / handle grasps held quasi-rigidly at their wrist points; the
    floor; pick-ups below grasp_speed_max."""
    cfg = SynthConfig(grasp_random=1.0)
    tops, n_top, mounts = set(), 0, []
    for seed in range(12):
        d, P, _, _ = _generate(seed, 5.0, FPS, cfg)
        assert "grasp" in d["activity"].split("+") and orthonormality_error(d["obj_mount"]) < 1e-12
        spec = P.spec
        wp = spec.wrist_point("top")
        assert objects.grasp_ok(spec.name, wp) and wp[1] >= 0.05 - spec.bottom
        tops.add(tuple(np.round(wp, 6)))
        R, p, J, con = d["obj_rot"].astype(np.float64), d["obj_pos"].astype(np.float64), d["joints"], d["contact"]
        verts = _vertices(spec.name)
        assert np.all(_lowest(verts, R, p - R @ spec.ref_point) > -0.001)
        v = np.linalg.norm(np.gradient(J[:, [20, 21]].astype(np.float64), axis=0) * FPS, axis=-1)
        for h, j in ((0, 20), (1, 21)):
            q = np.einsum("tji,tj->ti", R, J[:, j] - p) + spec.ref_point  # wrist, object frame
            for a, b in _segments(con[:, h]):
                assert np.linalg.norm(q[a:b] - q[a], axis=-1).max() < 0.02
                if a > 0:
                    assert v[a, h] <= cfg.grasp_speed_max
                near = min(spec.grasps, key=lambda g: np.linalg.norm(q[a:b].mean(0) - spec.wrist_point(g)))
                n_top += near == "top"
        mounts.append(d["obj_mount"])
    assert len(tops) == 12 and n_top >= 1
    assert min(geodesic_deg(mounts[0], M) for M in mounts[1:]) > 1.0
