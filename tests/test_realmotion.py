"""The shipped real-motion library, its augmentations, the HOI composer on real motion, and the
mixed dataset: checked against what holds by construction (rigid holds, still objects at rest,
mirror symmetry, the floor) and against the shared BVH files when they are beside the checkout."""

from __future__ import annotations

import re

import numpy as np
import pytest

from imuhoi_jax.model import body
from imuhoi_jax.motion import compose, dataset, realmotion
from imuhoi_jax.io import data
from imuhoi_jax.motion.compose import ComposeConfig, _lowest, _tilt_deg, _vertices
from imuhoi_jax.motion.objects import WRIST_STANDOFF

SHARED_MOCAP = realmotion.Path(__file__).resolve().parents[2] / "shared" / "mocap" / "cmu"


@pytest.fixture(scope="module")
def library():
    return realmotion.load_library()


def test_library_splits_by_subject(library):
    assert len(library) == 46
    n = sum(c.n_frames for c in library)
    assert 5.5 * 60 * 30 < n < 5.8 * 60 * 30  # ~5.6 minutes at 30 fps
    by_split = {s: {c.subject for c in library if c.split == s} for s in ("train", "val", "test")}
    assert by_split == {"train": {"002", "005"}, "val": {"003"}, "test": {"006"}}
    assert realmotion.CREDIT in realmotion.library_meta()["credit"]
    for c in library:
        R = c.pose
        np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-4)


@pytest.mark.skipif(not SHARED_MOCAP.is_dir(), reason="shared/mocap not beside the checkout")
def test_library_matches_fresh_retarget(library):
    from imuhoi_jax.io import bvh

    for c in library[::9]:
        r = bvh.retarget(bvh.read_bvh(SHARED_MOCAP / f"{c.name}.bvh"), skeleton="cc", fps=30.0)
        _, j = c.joints()
        assert np.abs(j - r["joints"]).max() < 1e-3  # int16 quaternions + float32 root


def test_mirror_is_a_reflection(library):
    c = library[4]
    m = realmotion.mirror(c)
    _, j = c.joints()
    _, jm = m.joints()
    swap = realmotion._MIRROR
    np.testing.assert_allclose(jm, j[:, swap] * np.array([-1.0, 1.0, 1.0]), atol=1e-9)
    np.testing.assert_allclose(realmotion.mirror(m).pose, c.pose, atol=1e-12)


def test_time_warp_and_heading(library):
    c = library[4]
    np.testing.assert_allclose(realmotion.time_warp(c, 1.0).pose, c.pose)
    w = realmotion.time_warp(c, 2.0)  # integer ratio: every other frame
    np.testing.assert_allclose(w.pose, c.pose[::2])
    assert abs(realmotion.time_warp(c, 0.8).n_frames - c.n_frames / 0.8) <= 1.5
    h = realmotion.rotate_heading(c, 0.7)
    _, j = c.joints()
    _, jh = h.joints()
    Ry = np.array([[np.cos(0.7), 0, np.sin(0.7)], [0, 1, 0], [-np.sin(0.7), 0, np.cos(0.7)]])
    np.testing.assert_allclose(jh, j @ Ry.T, atol=1e-9)


def test_redraw_body_keeps_rotations_and_floor(library):
    c = library[10]
    r = realmotion.redraw_body(c, np.random.default_rng(3))
    np.testing.assert_allclose(r.pose, c.pose)
    _, j = r.joints()
    low = np.percentile(j[:, [7, 8, 10, 11], 1].min(1), 1.0)
    assert abs(low - realmotion.FOOT_CLEARANCE) < 1e-9
    ratio = np.linalg.norm(r.offsets[1:], axis=-1) / np.linalg.norm(c.offsets[1:], axis=-1)
    assert not np.allclose(ratio, 1.0) and np.all((ratio > 0.7) & (ratio < 1.3))


def test_reverse_plays_backwards(library):
    c = library[0]  # 002_01, a walk
    r = realmotion.reverse(c)
    _, j = c.joints()
    _, jr = r.joints()
    np.testing.assert_allclose(jr, j[::-1], atol=1e-12)
    np.testing.assert_allclose(realmotion.reverse(r).pose, c.pose)


def test_crouch_flexes_hips_bends_knees_keeps_the_standing_foot(library):
    """Analytic: in the pelvis frame each thigh turns forward by deg about x and each shank back by
    deg; the feet keep their world orientation; where one foot clearly stands, it does not move."""
    from imuhoi_jax.motion.synth_motion import rot_axis

    c = library[0]
    np.testing.assert_allclose(realmotion.crouch(c, 0.0).root, c.root, atol=1e-12)
    with pytest.raises(ValueError, match="crouch: deg 50"):
        realmotion.crouch(c, 50.0)
    deg = 12.0
    k = realmotion.crouch(c, deg)
    g, j = c.joints()
    gk, jk = k.joints()
    np.testing.assert_allclose(k.offsets, c.offsets)
    np.testing.assert_allclose(gk[:, [7, 8, 10, 11]], g[:, [7, 8, 10, 11]], atol=1e-12)
    G0t = np.swapaxes(g[:, 0], -1, -2)
    for (a, b), ang in (((1, 4), -deg), ((2, 5), -deg), ((4, 7), deg), ((5, 8), deg)):
        want = rot_axis(0, np.radians(ang)) @ (G0t @ (j[:, b] - j[:, a])[..., None])
        np.testing.assert_allclose((G0t @ (jk[:, b] - jk[:, a])[..., None]), want, atol=1e-9)
    bend = lambda gg: np.degrees(np.arccos(np.clip((gg[:, 1, :, 1] * gg[:, 4, :, 1]).sum(-1), -1, 1)))
    assert np.median(bend(gk) - bend(g)) > 1.5 * deg  # the knee bends by ~2 deg
    assert (j[:, 0, 1] - jk[:, 0, 1]).mean() > 0.02  # the pelvis comes down
    stand = np.abs(j[:, 10, 1] - j[:, 11, 1]) > 0.04  # one foot 4 cm above the other
    low = np.where(j[:, 10, 1] < j[:, 11, 1], 10, 11)
    t = np.flatnonzero(stand[2:-2] & stand[:-4] & stand[4:]) + 2  # and 2 frames either side
    assert len(t) > 10
    err = np.linalg.norm(jk[t, low[t]] - j[t, low[t]], axis=-1)
    assert err.max() < 1e-3
    # shank_deg = 0: the thighs flex, the shanks keep their world orientation (the knee bends by deg)
    h = realmotion.crouch(c, deg, shank_deg=0.0)
    assert h.name == c.name + "~c12/0"
    gh, jh = h.joints()
    np.testing.assert_allclose(gh[:, [4, 5, 7, 8, 10, 11]], g[:, [4, 5, 7, 8, 10, 11]], atol=1e-12)
    want = rot_axis(0, np.radians(-deg)) @ (G0t @ (j[:, 4] - j[:, 1])[..., None])
    np.testing.assert_allclose(G0t @ (jh[:, 4] - jh[:, 1])[..., None], want, atol=1e-9)
    with pytest.raises(ValueError, match="crouch: shank_deg -1.0"):
        realmotion.crouch(c, deg, shank_deg=-1.0)


def test_stride_scales_the_swing_and_the_path_keeps_the_standing_foot(library):
    """Analytic: the hips' and knees' deviations from their clip-mean rotation scale by k (k = 1 is
    the identity), the ankles keep theirs; the path and the thighs' forward swing in the pelvis
    frame shrink with k; where one foot clearly stands, its per-frame step is the original one."""
    from imuhoi_jax.motion.synth_motion import R_to_aa

    c = library[0]  # 002_01, a walk
    np.testing.assert_allclose(realmotion.stride(c, 1.0).root, c.root, atol=1e-9)
    with pytest.raises(ValueError, match="stride: k 0.3"):
        realmotion.stride(c, 0.3)
    k = 0.7
    s = realmotion.stride(c, k)
    assert s.name == c.name + "~s0.70"
    np.testing.assert_allclose(s.pose[:, [0, 7, 8]], c.pose[:, [0, 7, 8]])
    for jt in (1, 2, 4, 5):
        U, _, Vt = np.linalg.svd(c.pose[:, jt].mean(0))
        M = U @ Vt
        np.testing.assert_allclose(R_to_aa(M.T @ s.pose[:, jt]), k * R_to_aa(M.T @ c.pose[:, jt]), atol=1e-9)
    g, j = c.joints()
    gs, js = s.joints()
    hops = lambda r: np.linalg.norm(np.diff(r[::15, [0, 2]], axis=0), axis=-1).sum()
    assert abs(hops(s.root) / hops(c.root) - k) < 0.08
    swing = lambda jj, gg: np.std((np.swapaxes(gg[:, 0], -1, -2) @ (jj[:, 4] - jj[:, 1])[..., None])[:, 2, 0])
    assert abs(swing(js, gs) / swing(j, g) - k) < 0.05
    stand = np.abs(j[:, 10, 1] - j[:, 11, 1]) > 0.04
    low = np.where(j[:, 10, 1] < j[:, 11, 1], 10, 11)
    t = np.flatnonzero(stand[2:-2] & stand[:-4] & stand[4:]) + 2
    assert len(t) > 10
    step = lambda jj: (jj[t, low[t]] - jj[t - 1, low[t]])[:, [0, 2]]
    assert np.abs(step(js) - step(j)).max() < 1e-3  # m per frame
    # the knees on their own factor
    with pytest.raises(ValueError, match="stride: knee_k 2.0"):
        realmotion.stride(c, 0.7, knee_k=2.0)
    s2 = realmotion.stride(c, k, knee_k=0.9)
    assert s2.name == c.name + "~s0.70/0.90"
    for jt, f in ((1, k), (4, 0.9)):
        U, _, Vt = np.linalg.svd(c.pose[:, jt].mean(0))
        M = U @ Vt
        np.testing.assert_allclose(R_to_aa(M.T @ s2.pose[:, jt]), f * R_to_aa(M.T @ c.pose[:, jt]), atol=1e-9)


def _default_draws(c, rng):
    """`augment`'s defaults replayed by hand: mirror (p 0.5), time warp (log-uniform in [0.8, 1.25]),
    heading (uniform), a redrawn body; the same draws in the same order."""
    if rng.random() < 0.5:
        c = realmotion.mirror(c)
    c = realmotion.time_warp(c, float(np.exp(rng.uniform(np.log(0.8), np.log(1.25)))))
    c = realmotion.rotate_heading(c, float(rng.uniform(-np.pi, np.pi)))
    return realmotion.redraw_body(c, rng)


@pytest.mark.parametrize("seed", [11, 12])
def test_augment_draws_only_what_it_uses(library, seed):
    """Kills: drawing the reverse (or crouch / stride) number when its probability is 0. With the
    defaults the clip and the generator's state after `augment` are those of the default draws
    replayed by hand (a seed gives the clip it gave before the options existed); reverse_p > 0
    takes one more number, and with reverse_p = 1 the clip is the replay's played backwards."""
    c = library[0]
    ref_rng = np.random.default_rng(seed)
    ref = _default_draws(c, ref_rng)
    rng = np.random.default_rng(seed)
    a = realmotion.augment(c, rng)
    assert rng.bit_generator.state == ref_rng.bit_generator.state
    np.testing.assert_array_equal(a.root, ref.root)
    np.testing.assert_array_equal(a.pose, ref.pose)
    assert a.name == ref.name
    rng = np.random.default_rng(seed)
    r = realmotion.augment(c, rng, reverse_p=1.0)
    ref_rng.random()  # the reverse draw
    assert rng.bit_generator.state == ref_rng.bit_generator.state
    np.testing.assert_array_equal(r.root, ref.root[::-1])
    assert r.name == ref.name + "~r"
    for p in ("crouch_p", "stride_p"):  # each its own draw (and, when it fires, its own amounts)
        rng = np.random.default_rng(seed)
        realmotion.augment(c, rng, **{p: 1e-9})
        probe = np.random.default_rng(seed)
        _default_draws(c, probe)
        probe.random()
        assert rng.bit_generator.state == probe.bit_generator.state, p


def test_motion_augment_options(library):
    """Each option against what it names: crouch_p = 1 with a fixed angle is `crouch` of the default
    draws' clip, floor-aligned; stride_p = 1 with a fixed factor is `stride`; the shank / knee
    factors come from their own draws."""
    c = library[0]
    rng = lambda: np.random.default_rng(11)  # noqa: E731
    base = _default_draws(c, rng())
    a = realmotion.augment(c, rng(), crouch_p=1.0, crouch_deg=(7.0, 7.0))
    ref = realmotion.floor_align(realmotion.crouch(base, 7.0))
    np.testing.assert_allclose(a.pose, ref.pose, atol=1e-12)
    np.testing.assert_allclose(a.root, ref.root, atol=1e-12)
    a = realmotion.augment(c, rng(), crouch_p=1.0, crouch_deg=(7.0, 7.0), crouch_shank_rel=(0.5, 0.5))
    ref = realmotion.floor_align(realmotion.crouch(base, 7.0, shank_deg=3.5))
    np.testing.assert_allclose(a.pose, ref.pose, atol=1e-12)
    a = realmotion.augment(c, rng(), stride_p=1.0, stride_k=(0.8, 0.8), stride_knee_rel=(1.25, 1.25))
    ref = realmotion.floor_align(realmotion.stride(base, 0.8, knee_k=1.0))
    np.testing.assert_allclose(a.pose, ref.pose, atol=1e-12)
    np.testing.assert_allclose(a.root, ref.root, atol=1e-12)
    assert a.name == ref.name and a.name.endswith("~s0.80/1.00")
    # off: the same generator state as the defaults
    r1, r2 = rng(), rng()
    realmotion.augment(c, r1)
    realmotion.augment(c, r2, mirror_p=0.5, warp=(0.8, 1.25), reverse_p=0.0, crouch_p=0.0, stride_p=0.0)
    assert r1.bit_generator.state == r2.bit_generator.state
    with pytest.raises(ValueError, match=r"motion_augment: unknown keys \['crouchp'\]"):
        realmotion.real_motion_fn("train", True, motion_augment={"crouchp": 1.0})


def test_library_shares_weigh_the_libraries(monkeypatch, library):
    """real_motion_fn's clip choice: by clip length within a library; with ``library_shares``
    each library's clips together weigh its share (a library without clips in the split gets
    none). Counted over 600 seeds against the binomial bound (4 sigma)."""
    clip = max(library, key=lambda c: c.n_frames)
    assert clip.n_frames >= 200
    libs = {"A": [clip.replace(name="a0", pose=clip.pose[:150], root=clip.root[:150]),
                  clip.replace(name="a1", pose=clip.pose[:50], root=clip.root[:50])],
            "B": [clip.replace(name="b0", pose=clip.pose[:200], root=clip.root[:200])], "E": []}
    monkeypatch.setattr(realmotion, "resolve_libraries", lambda libraries: list(libraries))
    monkeypatch.setattr(realmotion, "load_library", lambda split, p: libs[p])
    monkeypatch.setattr(compose, "compose", lambda c, rng, cc: c.name)  # the clip picked

    def shares(names, lib_shares, n=600):
        fn = realmotion.real_motion_fn("train", False, libraries=names, library_shares=lib_shares)
        picks = [fn(s, 1.0, realmotion.FPS) for s in range(n)]
        return {k: picks.count(k) / n for k in ("a0", "a1", "b0")}

    def close(got, want, n=600):
        for k, p in want.items():
            assert abs(got[k] - p) <= 4 * np.sqrt(p * (1 - p) / n) + 1e-12, (k, got, want)

    close(shares(["A", "B"], None), {"a0": 0.375, "a1": 0.125, "b0": 0.5})  # by length: 150, 50, 200
    close(shares(["A", "B"], [0.8, 0.2]), {"a0": 0.6, "a1": 0.2, "b0": 0.2})
    close(shares(["A", "E", "B"], [0.5, 0.3, 0.2]), {"a0": 0.375 / 0.7, "a1": 0.125 / 0.7, "b0": 0.2 / 0.7})
    with pytest.raises(ValueError, match="library_shares: 1 shares for 2 libraries"):
        realmotion.real_motion_fn("train", False, libraries=["A", "B"], library_shares=[1.0])


def test_mixed_dataset_motion_augment(tmp_path):
    aug = {"reverse_p": 1.0, "crouch_p": 1.0, "crouch_deg": [5.0, 10.0]}
    m = realmotion.build_mixed_dataset(tmp_path / "mix", 2, 1, 0, 0, seed=4, real_share=1.0, progress=False,
                                       motion_augment=aug)
    assert m["motion_augment"] == aug
    acts = {k: v["activity"] for k, v in m["sequences"].items()}
    assert all("~r" in acts[f"train_{i:04d}"] and "~c" in acts[f"train_{i:04d}"] for i in range(2))
    assert "~" not in acts["val_0000"]  # validation clips are never augmented


def _segments(mask):
    m = np.concatenate([[False], mask, [False]]).astype(int)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


@pytest.mark.parametrize("seed", range(12))
def test_composed_hoi_is_physical(library, seed):
    rng = np.random.default_rng(seed)
    clip = realmotion.augment(library[(seed * 7) % len(library)], rng)
    m = compose.compose(clip, rng)
    spec = compose.OBJECTS[m["object"]]
    T = m["pose"].shape[0]
    for k in ("obj_pos", "obj_rot", "contact", "foot_contact", "obj_moving", "joints"):
        assert m[k].shape[0] == T and np.all(np.isfinite(m[k].astype(float)))
    # the joints are the FK of the pose (what the IMU synthesis sees)
    j = np.asarray(body.forward_kinematics(m["offsets"], m["pose"], m["root"])[1])
    np.testing.assert_allclose(j, m["joints"], atol=1e-4)
    R = m["obj_rot"].astype(np.float64)
    c = m["obj_pos"] - np.einsum("tij,j->ti", R, spec.ref_point)
    verts = _vertices(spec.name)
    assert np.all(_lowest(verts, R, c) > -0.011), "object below the floor"
    con = m["contact"]
    free = ~con.any(1)
    # at rest: not moving at all, and nearly upright
    still = free[1:] & free[:-1]
    assert np.abs(np.diff(m["obj_pos"], axis=0)[still]).max(initial=0) < 1e-6
    assert np.all(_tilt_deg(R[free]) <= ComposeConfig().max_rest_tilt_deg + 1e-3)
    assert not m["obj_moving"][1:][still].any()
    # picked up where it rests: no jump at a contact onset after a frame without contact
    onset = np.flatnonzero(con.any(1)[1:] & free[:-1]) + 1
    for a in onset:
        assert np.abs(m["obj_pos"][a] - m["obj_pos"][a - 1]).max() < 1e-5, a
    # rigid one-hand holds: the wrist's offset in the object frame is constant within a segment
    two = "two_hand" in m["activity"]
    for h, jw in ((0, 20), (1, 21)):
        for a, b in _segments(con[:, h]):
            sole = ~con[a:b, 1 - h]
            if two or sole.sum() < 2:
                continue
            off = np.einsum("tji,tj->ti", R[a:b], m["joints"][a:b, jw] - m["obj_pos"][a:b])[sole]
            assert np.abs(off - off[0]).max() < 1e-3, (h, a, b)
            # the wrist sits at the object: its size + the grasp standoff + the re-grasp tolerance
            d = np.linalg.norm(m["joints"][a:b, jw] - c[a:b], axis=-1)[sole]
            reach = np.linalg.norm(verts, axis=-1).max() + WRIST_STANDOFF + ComposeConfig().regrasp_dist
            assert d.max() < reach + 0.02


def test_compose_deterministic_and_idle(library):
    c = library[12]
    a = compose.compose(c, np.random.default_rng(5))
    b = compose.compose(c, np.random.default_rng(5))
    for k in ("obj_pos", "contact", "obj_rot"):
        np.testing.assert_array_equal(a[k], b[k])
    idle = compose.compose(c, np.random.default_rng(5), ComposeConfig(p_idle=1.0))
    assert not idle["contact"].any() and np.ptp(idle["obj_pos"], 0).max() == 0.0
    # away from the body's path
    d = np.linalg.norm((idle["joints"][:, 0] - idle["obj_pos"])[:, [0, 2]], axis=-1)
    assert d.min() > 0.4


def test_foot_label_covers_heel_off(library):
    """A walk has no flight phase: the ball-of-foot label (the default) keeps the heel-offs that
    the ankle label calls footless (002_01: 21 against 30 % of the frames; CMU's feet also
    slide); "ankle" is the old rule exactly."""
    c = library[0]  # 002_01, a walk
    ball = compose.compose(c, np.random.default_rng(1))
    ankle = compose.compose(c, np.random.default_rng(1), ComposeConfig(foot_label="ankle"))
    np.testing.assert_array_equal(ball["joints"], ankle["joints"])
    footless = lambda m: float(np.mean(~m["foot_contact"].any(1)))
    assert footless(ball) < footless(ankle) - 0.05
    J = ankle["joints"].astype(np.float64)
    speed = np.linalg.norm(np.diff(J[:, [7, 8]], axis=0, prepend=J[:1, [7, 8]]), axis=-1)
    speed[0] = speed[1]
    y = J[:, [7, 8], 1]
    old = (speed < 0.008) & (y < np.percentile(y, 2, axis=0) + 0.08)
    np.testing.assert_array_equal(ankle["foot_contact"], old)


def test_compose_shares_over_the_library(library):
    """Over many compositions: all kinds of holds occur and about half the frames are contact."""
    kinds, frac = set(), []
    for i in range(40):
        rng = np.random.default_rng(100 + i)
        m = compose.compose(realmotion.augment(library[i % len(library)], rng), rng)
        kinds.update(m["activity"].split("+")[1:])
        frac.append(m["contact"].any(1).mean())
    assert {"hold_L", "hold_R", "transfer", "idle"} <= kinds
    assert 0.3 < np.mean(frac) < 0.8


def test_mixed_dataset(tmp_path):
    m = realmotion.build_mixed_dataset(tmp_path / "mix", 4, 2, 2, 0, seed=3, real_share=0.5, progress=False)
    src = {k: v["source"] for k, v in m["sequences"].items()}
    assert [src[f"train_{i:04d}"] for i in range(4)] == ["synth", "synth", "cmu", "cmu"]
    subj = {k: v["subject"] for k, v in m["sequences"].items() if v["source"] == "cmu"}
    assert {subj["train_0002"], subj["train_0003"]} <= {"cmu_002", "cmu_005"}
    assert subj["val_0001"] == "cmu_003" and subj["test_0001"] == "cmu_006"
    seqs = dataset.load_split(tmp_path / "mix", "train")
    assert all(s.n_frames >= realmotion.MIN_TRAIN_FRAMES for s in seqs)
    assert data.load_manifest(tmp_path / "mix", verify_hash=True)["real_share"] == 0.5
    # the procedural part is exactly dataset.build_dataset's
    ref = dataset.build_dataset(tmp_path / "ref", 2, 0, 0, 0, seed=3, progress=False)
    for i in range(2):
        a = data.load_sequence(tmp_path / "mix" / f"train_{i:04d}.npz")
        b = data.load_sequence(tmp_path / "ref" / f"train_{i:04d}.npz")
        np.testing.assert_array_equal(a.imu_acc, b.imu_acc)
        np.testing.assert_array_equal(a.pose, b.pose)


BANDAI_LIB = realmotion.Path(__file__).resolve().parents[1] / "experiments" / "motion" / "bandai"


def test_libraries_by_path(tmp_path):
    """The Bandai library (built outside the package) named by path: splits by style, its license
    and credit carried into the dataset manifest, clear errors for a wrong path."""
    assert realmotion.resolve_libraries(None) == [realmotion.LIBRARY_PATH]
    with pytest.raises(FileNotFoundError, match="real-motion library nope: no such file"):
        realmotion.resolve_libraries(["nope"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"expected one \*_motion.npz in the folder, found 0"):
        realmotion.resolve_libraries([tmp_path / "empty"])
    if not BANDAI_LIB.is_dir():
        pytest.skip("experiments/motion/bandai not in this checkout")
    clips = realmotion.load_libraries(["cmu", BANDAI_LIB])
    bandai = [c for c in clips if c.subject.startswith("bandai_")]
    assert len(bandai) == 991 and len(clips) == 991 + 46
    styles = {s: {c.subject for c in bandai if c.split == s} for s in ("train", "val", "test")}
    assert styles["test"] == {"bandai_elderly"} and "bandai_elderly" not in styles["train"] | styles["val"]
    assert 60 * 30 * 60 < sum(c.n_frames for c in bandai if c.split == "train")  # > 60 min
    cred = realmotion.library_credits(["cmu", BANDAI_LIB])
    assert cred[1]["license"].startswith("CC BY-NC 4.0") and "Bandai Namco Research" in cred[1]["credit"]
    assert (BANDAI_LIB / "LICENSE").read_text().count("Attribution-NonCommercial 4.0") >= 1
    m = realmotion.build_mixed_dataset(tmp_path / "mix", 2, 1, 1, 0, seed=5, real_share=1.0, progress=False,
                                       libraries=[BANDAI_LIB])
    assert {v["source"] for v in m["sequences"].values()} == {"bandai"}
    assert m["sequences"]["test_0000"]["subject"] == "bandai_elderly"
    assert m["libraries"][0]["license"].startswith("CC BY-NC") and "Bandai" in m["source"]
