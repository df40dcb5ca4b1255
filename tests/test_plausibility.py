"""`imuhoi_jax.evaluation.plausibility` against analytic motions, the fixtures' mocap ground truth, and
`imuhoi infer` on the MTw example export (docs/metrics.md "Plausibility").

References: bodies built here in numpy (the default body's rest pose moved along analytic paths),
the numbers in each check's definition (the flagged frames of a one-frame step follow from the
difference window), a recomputation of the flags from the written prediction file.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from imuhoi_jax.model import body
from imuhoi_jax.io import bvh
from imuhoi_jax.evaluation import plausibility as P

FPS = 30.0
HEIGHT = 1.75
OFFSETS = body.default_offsets(HEIGHT)
FIX = Path(__file__).parent / "fixtures"


def _rest_joints(offsets=OFFSETS):
    """(24, 3) rest-pose joints with the pelvis at the origin (numpy FK, identity rotations)."""
    p = np.zeros((24, 3))
    for j in range(1, 24):
        p[j] = p[body.SMPL_PARENTS[j]] + offsets[j]
    return p


def _standing(root):
    """A standing body carried along root (T, 3) -> (root, joints (T, 24, 3))."""
    return root, root[:, None, :] + _rest_joints()[None]


def _walk(T=150, speed=1.4, seed=None, jitter_m=0.0):
    """Constant-velocity walk at standing pelvis height along (0.6, 0, 0.8), optional iid jitter."""
    h = P.standing_pelvis_height(OFFSETS)
    t = np.arange(T) / FPS
    root = np.stack([0.6 * speed * t, np.full(T, h), 0.8 * speed * t], -1)
    root, joints = _standing(root)
    if jitter_m:
        rng = np.random.default_rng(seed)
        root = root + rng.normal(0, jitter_m, root.shape)
        joints = joints + rng.normal(0, jitter_m, joints.shape)
    return root, joints


def _flagged(flags, check):
    return np.flatnonzero(flags[check]).tolist()


def test_standing_height_is_the_rest_pelvis_above_the_foot():
    # default body (body.py): pelvis at 0.58 H above the floor, the ball of the foot at 0.012 H
    assert P.standing_pelvis_height(OFFSETS) == pytest.approx((0.58 - 0.012) * HEIGHT, abs=1e-5)
    assert P.standing_pelvis_height(body.default_offsets(1.5)) == pytest.approx(0.568 * 1.5, abs=1e-5)
    with pytest.raises(ValueError, match="offsets"):
        P.standing_pelvis_height(np.zeros((22, 3)))


def test_constant_velocity_walk_flags_nothing_even_with_jitter():
    for jitter in (0.0, 0.005):  # 5 mm iid jitter on every coordinate of every frame
        root, joints = _walk(seed=1, jitter_m=jitter)
        flags, block = P.check(root, joints, FPS, OFFSETS)
        assert not flags["frame"].any(), (jitter, P.describe(block))
        assert block["implausible_share"] == 0.0 and block["n_implausible"] == 0
        assert P.describe(block) == ""


def test_one_frame_step_flags_exactly_the_frames_whose_window_spans_it():
    """A 0.37 m jump between frames 39 and 40 of a walk: the second difference over +-k frames
    is 0.37 / (k dt)² = 83 m/s² (> 6 g) at frames 40-k .. 40+k-1 and zero elsewhere; speeds
    change by 0.37 / (2 k dt) = 2.8 m/s only (no speed flag)."""
    k, t0 = 2, 40
    assert P._window(FPS) == k
    root, joints = _walk()
    shift = np.where(np.arange(len(root)) >= t0, 0.37, 0.0)[:, None] * np.array([0.6, 0.0, 0.8])
    root, joints = root + shift, joints + shift[:, None]
    flags, block = P.check(root, joints, FPS, OFFSETS)
    want = list(range(t0 - k, t0 + k))
    assert _flagged(flags, "root_acceleration") == want
    assert _flagged(flags, "frame") == want
    assert all(not flags[c].any() for c in P.CHECKS if c != "root_acceleration")
    c = block["checks"]["root_acceleration"]
    assert c["frames"] == 2 * k and c["ranges"] == [[t0 - k, t0 + k - 1]] and c["n_ranges"] == 1
    assert block["implausible_share"] == pytest.approx(2 * k / len(root))
    msg = P.describe(block)
    assert msg.startswith(f"{100 * 2 * k / len(root):.1f} % of frames implausible: root acceleration > 6 g")
    assert msg.endswith(f"in frames {t0 - k}-{t0 + k - 1}")
    # half that step (45 m/s², below 6 g) is a hard stop a body can make over 0.13 s: no flag
    half, _ = P.check(root - shift / 2, joints - shift[:, None] / 2, FPS, OFFSETS)
    assert not half["frame"].any()


def test_pelvis_height_against_the_standing_height():
    h = P.standing_pelvis_height(OFFSETS)
    T = 60
    for y, low, high in ((0.25, True, False),  # 0.25 m for a 1.75 m body: below a deep squat
                         (0.34, False, False),  # the deep squat's pelvis (0.32 of 0.99 m)
                         (h + 0.7, False, False),  # top of a high jump (for one frame here)
                         (h + 0.9, False, True)):  # fmt: skip
        root = np.tile([0.0, y, 0.0], (T, 1))
        joints = root[:, None] + _rest_joints()[None] * np.array([1.0, 0.0, 1.0])  # flat on the floor
        flags = P.frame_flags(root, joints, FPS, h)
        assert flags["pelvis_low"].all() == low and flags["pelvis_low"].any() == low, y
        assert flags["pelvis_high"].all() == high and flags["pelvis_high"].any() == high, y
    # the bound scales with the body: a pelvis at 0.3 m is below a deep squat of a body standing at
    # 1.2 m (0.336 m) and above that of one standing at 0.9 m (0.252 m)
    root = np.tile([0.0, 0.3, 0.0], (T, 1))
    joints = root[:, None] + _rest_joints()[None] * np.array([1.0, 0.0, 1.0])
    assert P.frame_flags(root, joints, FPS, 1.2)["pelvis_low"].all()
    assert not P.frame_flags(root, joints, FPS, 0.9)["pelvis_low"].any()


def test_floating_longer_than_a_jump():
    """The body 0.3 m above the floor: for 0.67 s a jump (no flag), for 1.0 s no jump (flagged,
    exactly those frames)."""
    for n_up, flagged in ((20, False), (30, True)):
        root, joints = _walk(T=120, speed=0.0)
        lift = np.zeros(120)
        lift[50:50 + n_up] = 0.3
        root, joints = root + lift[:, None] * [0, 1, 0], joints + lift[:, None, None] * np.array([0, 1, 0])
        flags = P.frame_flags(root, joints, FPS, P.standing_pelvis_height(OFFSETS))
        assert _flagged(flags, "floating") == (list(range(50, 50 + n_up)) if flagged else []), n_up


def test_root_and_joint_speed_bounds():
    fast, joints = _walk(speed=13.0)  # faster than the fastest sprint, constant: only the speed check
    flags, _ = P.check(fast, joints, FPS, OFFSETS)
    assert flags["root_speed"].all() and not flags["root_acceleration"].any() and not flags["joint_speed"].any()
    ok, joints = _walk(speed=12.0)
    assert not P.check(ok, joints, FPS, OFFSETS)[0]["frame"].any()
    root, joints = _walk(speed=0.0)
    T = len(root)
    t = np.arange(T) / FPS
    for v, flagged in ((30.0, True), (20.0, False)):  # the right hand at v cos(2 pi t) m/s along x
        j = joints.copy()
        j[:, 23, 0] += v / (2 * np.pi) * np.sin(2 * np.pi * t)
        f = P.frame_flags(root, j, FPS, P.standing_pelvis_height(OFFSETS))
        # the +-2-frame difference of a 1 Hz sine reads sin(x) / x = 0.97 of its speed, x = 2 pi / 15
        x = 2 * np.pi / 15
        want = np.abs(v * np.sin(x) / x * np.cos(2 * np.pi * t)) > P.JOINT_SPEED_MAX_M_S
        np.testing.assert_array_equal(f["joint_speed"][2:-2], want[2:-2])
        assert f["joint_speed"].any() == flagged and not f["root_speed"].any()


def test_nan_frames_are_implausible_and_bad_input_is_a_clear_error():
    root, joints = _walk(T=40)
    root[10] = np.nan
    flags, block = P.check(root, joints, FPS, OFFSETS)
    assert flags["frame"][10] and block["n_implausible"] >= 1
    with pytest.raises(ValueError, match=r"joints: expected shape \(40, 24, 3\)"):
        P.frame_flags(root, joints[:, :22], FPS, 1.0)
    with pytest.raises(ValueError, match=r"root: expected shape"):
        P.frame_flags(root[:, :2], joints, FPS, 1.0)
    with pytest.raises(ValueError, match="fps"):
        P.frame_flags(root, joints, 0.0, 1.0)


def test_block_round_trips_through_json_and_pools():
    root, joints = _walk()
    root = root.copy()
    root[100:, 1] = 0.1  # the pelvis drops onto the floor at frame 100 (and stays there)
    _, b1 = P.check(root, joints, FPS, OFFSETS)
    _, b0 = P.check(*_walk(), FPS, OFFSETS)
    assert json.loads(json.dumps(b1, allow_nan=False)) == b1
    assert b1["checks"]["pelvis_low"]["ranges"] == [[100, 149]]
    assert b1["checks"]["root_acceleration"]["ranges"] == [[98, 101]]  # the drop's +-2-frame windows
    assert b1["n_implausible"] == 52 and b1["implausible_share"] == pytest.approx(52 / 150)
    pooled = P.pool([b1, b0])
    assert pooled["n_frames"] == 300 and pooled["n_implausible"] == 52 and pooled["n_sequences_flagged"] == 1
    assert pooled["implausible_share"] == pytest.approx(52 / 300)
    assert pooled["checks"]["pelvis_low"] == {"share": pytest.approx(50 / 300), "frames": 50}


def test_mocap_ground_truth_flags_nothing():
    """The fixtures' real mocap (Bandai run / walk / wave, CMU 005_15), converted: no frame flags.
    With ../shared, 247 Bandai clips and the CMU clips but subject 3 (walking over obstacles:
    standing on them reads as floating) flag none either (docs/metrics.md)."""
    files = [FIX / "bvh" / f"{n}_cut.bvh" for n in ("bandai_run_active_001", "bandai_walk_normal_001",
                                                  "bandai_wave-right-hand_elderly_001", "cmu_005_15")]  # fmt: skip
    for f in files:
        r = bvh.retarget(bvh.read_bvh(f))
        flags, block = P.check(r["root"], r["joints"], r["fps"], r["offsets"])
        assert block["n_implausible"] == 0, (f.name, P.describe(block))
        assert flags["frame"].shape == (r["root"].shape[0],)


# ----------------------------------------------------------------------------- imuhoi infer


def _cli(*args, cwd):
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parents[1]), JAX_PLATFORMS="cpu")
    return subprocess.run([sys.executable, "-m", "imuhoi_jax.cli", *args], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=600)  # fmt: skip


def test_infer_reports_the_mtw_examples_implausible_frames(tmp_path):
    """The MTw example export (3 lower-body sensors reused for the 7 slots) through import-imu and
    the shipped model with the standing rest state as S0: the predicted legs fold up under a
    pelvis at standing height, the whole body off the floor for the 2 s. The warning says it,
    the prediction file carries flags that a recomputation from its own root and joints gives."""
    pelvis, left, right = "00B421E6", "00B421ED", "00B42268"  # the map of docs/metrics.md's figures
    m = {"pelvis": pelvis, "left_lower_leg": left, "right_lower_leg": right, "head": pelvis, "left_forearm": left,
         "right_forearm": right, "object": right}  # fmt: skip
    (tmp_path / "S.json").write_text(json.dumps(m))
    r = _cli("import-imu", "--format", "xsens-mt", "--input", str(FIX / "imu_exports" / "xsens-mtw-opensense"),
             "--map", "S.json", "--out", "mtw.npz", cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = _cli("infer", "--weights", "imuhoi-v4-cmu", "--input", "mtw.npz", "--calibrated-init", "--obj-pos", "0.3",
             "0.9", "0.4", "--out", "pred.npz", cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    with np.load(tmp_path / "pred.npz") as p:
        pred = {k: p[k] for k in p.files}
    block = json.loads(str(pred["plausibility"]))
    T = pred["root"].shape[0]
    # independent of the module: the lowest joint stays above 0.2 m for longer than 0.8 s
    lowest = pred["joints"][..., 1].min(-1)
    assert (lowest > 0.2).all() and T / 30.0 > 0.8
    assert pred["implausible_floating"].all() and block["checks"]["floating"]["ranges"] == [[0, T - 1]]
    assert block["implausible_share"] == 1.0 and block["n_frames"] == T
    assert f"imuhoi infer: warning: {100 * block['implausible_share']:.1f} % of frames implausible" in r.stderr
    assert f"whole body above the floor by > 0.2 m for > 0.8 s in frames 0-{T - 1}" in r.stderr
    # the stored flags are the module's on the stored prediction, S0's body (1.75 m default)
    flags = P.frame_flags(pred["root"], pred["joints"], 30.0, P.standing_pelvis_height(OFFSETS))
    for k in P.CHECKS:
        np.testing.assert_array_equal(pred[P.FLAG_PREFIX + k], flags[k], err_msg=k)
    np.testing.assert_array_equal(pred["implausible_frame"], np.any([flags[k] for k in P.CHECKS], 0))
    assert block["standing_pelvis_height_m"] == pytest.approx(P.standing_pelvis_height(OFFSETS), abs=1e-4)
