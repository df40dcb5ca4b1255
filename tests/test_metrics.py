"""Metrics against closed-form cases, plain-Python loops and scipy (independent references)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imuhoi_jax.model import body
from imuhoi_jax.evaluation import metrics as M

TOL_CM = 1e-3  # float32 positions of ~1 m: 1e-7 m noise, far below 1e-5 m
TOL_DEG = 1e-3
RTOL = 1e-4
FPS = 30.0
T = 36  # > 1 s at 30 fps, so the 1-s translation windows exist

_SEQ_JIT = jax.jit(M.sequence_metrics, static_argnames=("fps", "window_s"))


def SEQ_JIT(pred, gt, mask, fps=FPS):
    """sequence_metrics, jitted; a mask array is always passed so that tests share compilations."""
    n = next(iter(pred.values())).shape[0]
    return _SEQ_JIT(pred, gt, np.ones(n, bool) if mask is None else np.asarray(mask, bool), fps=fps)


def np_fk(offsets, pose, root):
    """Forward kinematics in numpy (independent of imuhoi_jax.model.body). -> (global_rot, joints)."""
    g, p = [pose[:, 0]], [root]
    for j in range(1, 24):
        par = body.SMPL_PARENTS[j]
        g.append(g[par] @ pose[:, j])
        p.append(p[par] + g[par] @ offsets[j])
    return np.stack(g, 1).astype(np.float32), np.stack(p, 1).astype(np.float32)


def make_gt(seed, T=T):
    """A plausible ground-truth sequence: FK of small random local rotations on the default body."""
    rng = np.random.default_rng(seed)
    aa = rng.normal(scale=0.3, size=(T, 24, 3))
    pose = Rotation.from_rotvec(aa.reshape(-1, 3)).as_matrix().reshape(T, 24, 3, 3).astype(np.float32)
    root = (np.cumsum(rng.normal(scale=0.01, size=(T, 3)), 0) + [0, 0.95, 0]).astype(np.float32)
    grot, joints = np_fk(body.default_offsets(), pose, root)
    obj = (np.asarray(joints)[:, 20] + rng.normal(scale=0.05, size=(T, 3))).astype(np.float32)
    return dict(joints=np.asarray(joints), global_rot=np.asarray(grot), root=root, obj_pos=obj,
                contact=rng.uniform(size=(T, 2)) > 0.5)  # fmt: skip


def make_pred(gt, seed):
    rng = np.random.default_rng(seed)
    Tn = gt["root"].shape[0]
    dr = Rotation.from_rotvec(rng.normal(scale=0.1, size=(Tn * 24, 3))).as_matrix().reshape(Tn, 24, 3, 3)
    return dict(joints=gt["joints"] + rng.normal(scale=0.03, size=gt["joints"].shape).astype(np.float32),
                global_rot=(gt["global_rot"] @ dr).astype(np.float32),
                root=gt["root"] + rng.normal(scale=0.05, size=(Tn, 3)).astype(np.float32),
                obj_pos=gt["obj_pos"] + rng.normal(scale=0.1, size=(Tn, 3)).astype(np.float32),
                contact_prob=rng.uniform(size=(Tn, 2)).astype(np.float32))  # fmt: skip


def means(d):
    return {k: float(M.masked_mean(*v)) for k, v in d.items() if k in M.MEAN_KEYS}


@pytest.fixture(scope="module")
def seq():
    gt = make_gt(0)
    return make_pred(gt, 1), gt


def test_constant_offset():
    gt = make_gt(2)
    off = np.array([1.0, -2.0, 2.0], np.float32) / 3.0 * 0.02  # |off| = 2 cm
    pred = dict(joints=gt["joints"] + off, global_rot=gt["global_rot"], root=gt["root"] + off,
                obj_pos=gt["obj_pos"] + off, contact_prob=gt["contact"].astype(np.float32))  # fmt: skip
    r = means(SEQ_JIT(pred, gt, None))
    assert r["pos_err_cm"] == pytest.approx(0.0, abs=TOL_CM)
    assert r["obj_err_cm"] == pytest.approx(2.0, abs=TOL_CM)
    assert r["trans_err_cm"] == pytest.approx(2.0, abs=TOL_CM)
    assert r["trans_err_1s_cm"] == pytest.approx(0.0, abs=TOL_CM)  # a constant offset does not drift
    for k in ("hoi_err_cm", "hoi_err_left_cm", "hoi_err_right_cm", "hoi_err_official_cm"):
        assert r[k] == pytest.approx(0.0, abs=TOL_CM), k  # hand and object shift together
    assert r["ang_err_deg"] == pytest.approx(0.0, abs=TOL_DEG)


def test_ang_err_one_joint_10_degrees():
    gt = make_gt(3)
    k = 7
    dR = Rotation.from_rotvec(np.deg2rad(10.0) * np.array([0.6, 0.0, 0.8])).as_matrix().astype(np.float32)
    rot = gt["global_rot"].copy()
    rot[:, k] = rot[:, k] @ dR
    assert float(M.ang_err_deg(rot, gt["global_rot"])) == pytest.approx(10.0 / 22.0, abs=TOL_DEG)
    assert float(M.ang_err_deg(rot, gt["global_rot"], joints=(k,))) == pytest.approx(10.0, abs=TOL_DEG)
    rot = gt["global_rot"].copy()
    rot[:, 22] = rot[:, 22] @ dR  # left_hand: not a body joint (0-21)
    assert float(M.ang_err_deg(rot, gt["global_rot"])) == pytest.approx(0.0, abs=TOL_DEG)


def test_geodesic_vs_scipy_magnitude():
    n = 12
    a = Rotation.random(n * 24, random_state=4)
    b = Rotation.random(n * 24, random_state=5)
    Ra, Rb = (r.as_matrix().reshape(n, 24, 3, 3).astype(np.float32) for r in (a, b))
    ref = np.rad2deg((a.inv() * b).magnitude()).reshape(n, 24)[:, :22].mean()
    assert float(M.ang_err_deg(Ra, Rb)) == pytest.approx(ref, abs=TOL_DEG)


def test_ang_err_official_vs_local_rotvec_reference():
    """mean |rotvec(local_pred) - rotvec(local_gt)| over joints 1-21 and xyz, in "degrees"."""
    rng = np.random.default_rng(6)
    n = 8
    local = [Rotation.from_rotvec(rng.normal(scale=0.5, size=(n * 24, 3))) for _ in range(2)]
    zero = np.zeros((n, 3), np.float32)
    offsets = body.default_offsets()
    grot = [np_fk(offsets, r.as_matrix().reshape(n, 24, 3, 3), zero)[0] for r in local]
    rv = [r.as_rotvec().reshape(n, 24, 3) for r in local]
    ref = np.rad2deg(np.abs(rv[0][:, 1:22] - rv[1][:, 1:22])).mean()
    assert float(M.ang_err_official_deg(grot[0], grot[1])) == pytest.approx(ref, rel=RTOL)


def test_jitter_cubic_closed_form():
    rng = np.random.default_rng(7)
    n = 12
    a = rng.normal(scale=3.0, size=(24, 3))  # m/s^3
    b = rng.normal(size=(24, 3))
    t = np.arange(n) / FPS
    x = (a[None] * t[:, None, None] ** 3 + b[None]).astype(np.float32)
    # d^3(a t^3)/dt^3 = 6 a exactly, and the third difference of n^3 is exactly 6
    ref = 6.0 * np.linalg.norm(a[:22], axis=-1).mean() / 1000.0
    assert float(M.jitter_km_s3(x, fps=FPS)) == pytest.approx(ref, rel=1e-3)
    # official: second difference of (n/fps)^3 = 6 (n + 1) / fps^3, x 1000 mm
    k = np.arange(n - 2)
    ref_off = (np.linalg.norm(a[:22], axis=-1).mean() * 6.0 * (k + 1) / FPS**3 * 1000.0).mean()
    assert float(M.jitter_official_mm_frame2(x)) == pytest.approx(ref_off, rel=1e-3)
    quad = (a[None] * t[:, None, None] ** 2 + b[None]).astype(np.float32)
    assert float(M.jitter_km_s3(quad, fps=FPS)) == pytest.approx(0.0, abs=1e-3 * ref)


def test_trans_err_linear_drift():
    gt = make_gt(8, T=50)
    v = np.array([0.1, 0.0, -0.2], np.float32)  # m/s
    t = np.arange(50, dtype=np.float32) / FPS
    pred = gt["root"] + v * t[:, None]
    speed = np.linalg.norm(v)
    assert float(M.trans_err_cm(pred, gt["root"])) == pytest.approx(speed * t.mean() * 100, rel=RTOL)
    # every 1-s window drifts by |v| * 1 s
    assert float(M.trans_err_1s_cm(pred, gt["root"], fps=FPS)) == pytest.approx(speed * 100, rel=RTOL)
    assert int(M.trans_err_window(pred, gt["root"], None, 30)[1]) == 50 - 30


def test_hoi_err_counts_only_contact_frames():
    gt = make_gt(9)
    contact = np.zeros((T, 2), bool)
    contact[0:10, 0] = True  # left only
    contact[10:20, 1] = True  # right only
    contact[30:36] = True  # both; frames 20-29: none
    gt["contact"] = contact
    err = np.zeros(T)
    err[0:10], err[10:20], err[20:30], err[30:36] = 0.03, 0.05, 1000.0, 0.04  # m
    u = np.random.default_rng(10).normal(size=(T, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    obj = (gt["obj_pos"] + err[:, None] * u).astype(np.float32)
    pred = dict(joints=gt["joints"], global_rot=gt["global_rot"], root=gt["root"], obj_pos=obj,
                contact_prob=contact.astype(np.float32))  # fmt: skip
    r = means(SEQ_JIT(pred, gt, None))
    assert r["hoi_err_left_cm"] == pytest.approx((10 * 3 + 6 * 4) / 16, rel=RTOL)
    assert r["hoi_err_right_cm"] == pytest.approx((10 * 5 + 6 * 4) / 16, rel=RTOL)
    assert r["hoi_err_cm"] == pytest.approx((10 * 3 + 10 * 5 + 12 * 4) / 32, rel=RTOL)
    # official: plain loop over the official code's three groups of entries (pelvis = joint 0)
    entries = []
    for s in (0, 1):
        for f in range(T):
            if contact[f, s]:
                hand = gt["joints"][f, 20 + s]
                entries.append(np.linalg.norm((obj[f] - hand) - (gt["obj_pos"][f] - hand)))
    for f in range(T):
        if not contact[f].any():
            pelvis = gt["joints"][f, 0]
            entries.append(np.linalg.norm((obj[f] - pelvis) - (gt["obj_pos"][f] - pelvis)))
    assert r["hoi_err_official_cm"] == pytest.approx(100 * np.mean(entries), rel=RTOL)
    assert r["hoi_err_official_cm"] > 1e4  # the no-contact frames dominate the official variant


def test_mask_ignores_padding(seq):
    pred, gt = seq
    ref = SEQ_JIT(pred, gt, None)
    P = 9
    rng = np.random.default_rng(11)

    def pad(x):
        junk = rng.normal(scale=1e3, size=(P,) + x.shape[1:]).astype(x.dtype)
        if x.dtype != bool:
            junk.reshape(-1)[::3] = np.nan
        return np.concatenate([x, junk])

    mask = np.arange(T + P) < T
    got = SEQ_JIT({k: pad(v) for k, v in pred.items()}, {k: pad(v) for k, v in gt.items()}, mask, fps=FPS)
    assert set(got) == set(ref)
    for k in ref:
        for a, b in zip(jax.tree_util.tree_leaves(got[k]), jax.tree_util.tree_leaves(ref[k])):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=RTOL, atol=1e-4, err_msg=k)


def test_mask_interior_frame(seq):
    pred, gt = seq
    mask = np.ones(T, bool)
    mask[5] = False
    obj = pred["obj_pos"].copy()
    obj[5] = np.nan
    ref = np.linalg.norm(pred["obj_pos"] - gt["obj_pos"], axis=1)[mask].mean() * 100
    assert float(M.obj_err_cm(obj, gt["obj_pos"], mask)) == pytest.approx(ref, rel=RTOL)
    # jerk windows [t, t+3] that contain frame 5 are skipped
    n_win = sum(all(mask[t : t + 4]) for t in range(T - 3))
    assert int(M.jitter(pred["joints"], mask, FPS)[1]) == n_win == T - 3 - 4
    # 1-s windows need both end frames valid (frame 5 starts one of them)
    n_1s = sum(mask[t] and mask[t + 30] for t in range(T - 30))
    assert int(M.trans_err_window(pred["root"], gt["root"], mask, 30)[1]) == n_1s == T - 30 - 1


def test_jit_matches_eager(seq):
    """Jitted sequence_metrics == op-by-op evaluation (jax.disable_jit). Eager JAX is slow, so only
    the root, object and contact metrics run op by op (windows, masks, counts)."""
    pred, gt = seq
    keys = ("root", "obj_pos", "contact_prob", "contact")
    p, g = ({k: v for k, v in d.items() if k in keys} for d in (pred, gt))
    mask = np.arange(T) != 3
    with jax.disable_jit():
        a = M.sequence_metrics(p, g, mask, fps=FPS)
    b = SEQ_JIT(pred, gt, mask)
    assert len(a) == 15  # n_frames, trans_err(_1s), path_ratio, speed bands, obj_err, contact counts, wrong hand
    for k in a:
        for x, y in zip(jax.tree_util.tree_leaves(a[k]), jax.tree_util.tree_leaves(b[k])):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-4, err_msg=k)


def test_vmap_matches_per_sequence():
    gts = [make_gt(20 + i) for i in range(3)]
    preds = [make_pred(g, 30 + i) for i, g in enumerate(gts)]
    masks = np.stack([np.arange(T) < n for n in (T, 14, 7)])
    stack = lambda ds: {k: np.stack([d[k] for d in ds]) for k in ds[0]}  # noqa: E731
    batched = M.batch_metrics(stack(preds), stack(gts), masks, fps=FPS)
    singles = [SEQ_JIT(p, g, m) for p, g, m in zip(preds, gts, masks)]
    for i, s in enumerate(singles):
        for k in s:
            for x, y in zip(jax.tree_util.tree_leaves(batched[k]), jax.tree_util.tree_leaves(s[k])):
                np.testing.assert_allclose(np.asarray(x)[i], np.asarray(y), rtol=1e-5, atol=1e-4, err_msg=k)
    a, b = M.pool(batched), M.pool(singles)
    assert a.keys() == b.keys()
    for k in a:
        if k == M.SPEED_BANDS_KEY:
            for band, v in a[k].items():
                assert v["frames"] == b[k][band]["frames"], band
                assert (v["ratio"] is None) == (b[k][band]["ratio"] is None), band
                assert v["ratio"] is None or v["ratio"] == pytest.approx(b[k][band]["ratio"], rel=1e-6), band
        else:
            assert a[k] == pytest.approx(b[k], rel=1e-6, nan_ok=True), k
    assert M.dataset_counts(batched) == {"n_sequences": 3, "n_frames": T + 14 + 7}


def test_contact_scores_vs_python_loops():
    rng = np.random.default_rng(12)
    seqs, tally = [], {h: dict(tp=0, fp=0, fn=0) for h in (0, 1)}
    for n in (17, 25, 9):
        prob = rng.uniform(size=(n, 2)).astype(np.float32)
        prob[::4, 0] = 0.5  # exactly at the threshold: not a predicted contact
        gtc = rng.uniform(size=(n, 2)) > 0.4
        mask = rng.uniform(size=n) > 0.2
        seqs.append(dict(zip(M.CONTACT_KEYS, M.contact_counts(prob, gtc, mask))) | {"n_frames": mask.sum()})
        for f in range(n):
            for h in (0, 1):
                if not mask[f]:
                    continue
                p, g = bool(prob[f, h] > 0.5), bool(gtc[f, h])
                tally[h]["tp"] += p and g
                tally[h]["fp"] += p and not g
                tally[h]["fn"] += (not p) and g
    r = M.pool(seqs)
    for h, hand in enumerate(M.HAND_NAMES):
        tp, fp, fn = tally[h]["tp"], tally[h]["fp"], tally[h]["fn"]
        prec, rec = tp / (tp + fp), tp / (tp + fn)
        assert r[f"contact_precision_{hand}"] == pytest.approx(prec, rel=1e-12)
        assert r[f"contact_recall_{hand}"] == pytest.approx(rec, rel=1e-12)
        assert r[f"contact_f1_{hand}"] == pytest.approx(2 * prec * rec / (prec + rec), rel=1e-12)


def test_pool_frame_vs_sequence_weighting():
    def obj_seq(n, err_m, contact):
        gt = dict(obj_pos=np.zeros((n, 3), np.float32), contact=np.full((n, 2), contact))
        obj = np.tile(np.float32([err_m, 0, 0]), (n, 1))
        pred = dict(obj_pos=obj, contact_prob=np.ones((n, 2), np.float32))
        return M.sequence_metrics(pred, gt, None, fps=FPS)

    seqs = [obj_seq(10, 0.01, True), obj_seq(30, 0.04, False)]
    assert M.pool(seqs)["obj_err_cm"] == pytest.approx((10 * 1 + 30 * 4) / 40, rel=RTOL)
    assert M.pool(seqs, "sequence")["obj_err_cm"] == pytest.approx(2.5, rel=RTOL)
    # per-sequence contact scores are NaN where the gt holds one class (the official skip rule)
    per = M.per_sequence_means(seqs)
    assert np.isnan(per["contact_f1_left"]).all()
    assert np.isnan(M.pool(seqs, "sequence")["contact_f1_left"])
    # pooled counts: tp = 10, fp = 30 -> precision 0.25, recall 1
    assert M.pool(seqs)["contact_precision_left"] == pytest.approx(0.25)
    assert M.pool(seqs)["contact_recall_right"] == pytest.approx(1.0)


def test_cumulative_mean_curves():
    rng = np.random.default_rng(13)
    e = rng.uniform(size=(15, 2))
    m = rng.uniform(size=(15, 2)) > 0.3
    m[0] = False
    got = np.asarray(M.cumulative_mean_curve(e, m))
    s = n = 0.0
    for t in range(15):
        s += sum(e[t, k] for k in (0, 1) if m[t, k])
        n += sum(m[t])
        if n == 0:
            assert np.isnan(got[t])
        else:
            assert got[t] == pytest.approx(s / n, rel=1e-5)
    one = rng.uniform(size=9)
    np.testing.assert_allclose(M.cumulative_mean_curve(one), np.cumsum(one) / np.arange(1, 10), rtol=1e-5)
    # data-set curves from sequences of different lengths
    a, b = rng.uniform(size=6), rng.uniform(size=3)
    frame, sequence = M.pool_cumulative_curves([a, b]), M.pool_cumulative_curves([a, b], weighting="sequence")
    for t in range(6):
        runs = [x for x in (a, b) if t < len(x)]
        assert frame[t] == pytest.approx(sum(x[: t + 1].sum() for x in runs) / ((t + 1) * len(runs)))
        assert sequence[t] == pytest.approx(np.mean([x[: t + 1].mean() for x in runs]))


def test_bad_input_is_a_clear_error(seq):
    pred, gt = seq
    with pytest.raises(ValueError, match="obj_pos"):
        M.sequence_metrics(pred | {"obj_pos": pred["obj_pos"][:, :2]}, gt)
    with pytest.raises(ValueError, match="unknown key"):
        M.sequence_metrics(pred | {"obj_trans": pred["obj_pos"]}, gt)
    with pytest.raises(ValueError, match="differs"):
        M.sequence_metrics(pred | {"root": pred["root"][:-1]}, gt)
    with pytest.raises(ValueError, match="mask"):
        M.sequence_metrics(pred, gt, np.ones(T + 1, bool))
    with pytest.raises(ValueError, match="weighting"):
        M.pool([{"n_frames": T}], weighting="window")
    assert jnp.isnan(M.obj_err_cm(pred["obj_pos"], gt["obj_pos"], np.zeros(T, bool)))


def test_frame_errors_curves_end_at_the_sequence_means(seq):
    pred, gt = seq
    mask = np.arange(T) < T - 4
    fe = M.frame_errors(pred, gt)
    ref = means(SEQ_JIT(pred, gt, mask))
    assert float(M.cumulative_mean_curve(fe["obj_err_cm"], mask)[-1]) == pytest.approx(ref["obj_err_cm"], rel=RTOL)
    assert float(M.cumulative_mean_curve(fe["trans_err_cm"], mask)[-1]) == pytest.approx(ref["trans_err_cm"], rel=RTOL)
    hoi = M.cumulative_mean_curve(fe["hoi_err_cm"], mask[:, None] & np.asarray(fe["hoi_valid"]))
    assert float(hoi[-1]) == pytest.approx(ref["hoi_err_cm"], rel=RTOL)


def test_path_ratio_against_numpy():
    """Predicted / true horizontal root path on 0.5 s hops (numpy reference), frame-weighted,
    0 weight for a sequence that hardly moves; jitter does not count as distance."""
    rng = np.random.default_rng(4)
    t = np.arange(100) / 30.0
    g = np.stack([1.3 * t, 0.02 * np.sin(t), 0.4 * t ** 2], 1)
    p = 0.85 * g + rng.normal(0, 0.005, g.shape)
    mask = np.arange(100) < 91
    H = 15

    def ref_len(r):
        idx = np.arange(0, 100 - H, H)
        idx = idx[mask[idx] & mask[idx + H]]
        return np.linalg.norm((r[idx + H] - r[idx])[:, [0, 2]], axis=-1).sum()

    s, n = M.path_ratio(p, g, mask, H)
    assert int(n) == 91
    np.testing.assert_allclose(float(s) / int(n), ref_len(p) / ref_len(g), rtol=1e-5)
    assert abs(float(s) / int(n) - 0.85) < 0.01
    s, n = M.path_ratio(g * 0.001, g * 0.001, mask, H)  # 0.1 m travelled: no ratio
    assert int(n) == 0 and float(s) == 0.0


# --------------------------------------------------------------------------------------------
# root speed per true-speed band, wrong-hand contact (issue 30; DESIGN 13)

RTOL_SPEED = 1e-5  # float32 hop speeds of ~1 m/s summed over <= a few hundred frames
BANDS = ((0.3, 0.8), (0.8, 1.1), (1.1, 1.4), (1.4, 2.0), (2.0, np.inf))
BAND_NAMES = ("0.3-0.8", "0.8-1.1", "1.1-1.4", "1.4-2.0", "2.0-inf")


def np_speed_bands(preds, trues, masks, fps=FPS):
    """Plain-loop reference: per band, (sum of predicted hop speeds, sum of true ones, frames)
    over the frames t >= H (H = fps / 2) of every sequence with frames t and t - H valid."""
    H = int(round(fps / 2))
    acc = {b: [0.0, 0.0, 0] for b in BAND_NAMES}
    for p, g, m in zip(preds, trues, masks):
        for t in range(H, len(g)):
            if not (m[t] and m[t - H]):
                continue
            vg = np.hypot(g[t, 0] - g[t - H, 0], g[t, 2] - g[t - H, 2]) / (H / fps)
            vp = np.hypot(p[t, 0] - p[t - H, 0], p[t, 2] - p[t - H, 2]) / (H / fps)
            for (lo, hi), name in zip(BANDS, BAND_NAMES):
                if lo <= vg < hi:
                    acc[name][0] += vp
                    acc[name][1] += vg
                    acc[name][2] += 1
    return acc


def assert_bands(got, ref):
    assert list(got) == list(BAND_NAMES)
    for name in BAND_NAMES:
        ps, ts, n = ref[name]
        assert got[name]["frames"] == n, name
        if n == 0:
            assert got[name]["ratio"] is None, name
        else:
            assert got[name]["ratio"] == pytest.approx(ps / ts, rel=RTOL_SPEED), name


def test_speed_ratio_bands_constant_speed():
    """1.0 m/s along a horizontal direction (with vertical bobbing, which is not speed), predicted
    at 0.9 m/s: band [0.8, 1.1) holds every frame after the first hop, ratio 0.9; other bands empty."""
    n = 100
    t = np.arange(n) / FPS
    u = np.array([0.6, 0.0, -0.8])
    g = (np.array([0.2, 0.95, -0.1]) + 1.0 * t[:, None] * u + [0, 1, 0] * (0.03 * np.sin(7 * t))[:, None])
    p = g[0] + 0.9 * (g - g[0])
    p[:, 1] = g[:, 1]
    got = M.speed_ratio_bands(p.astype(np.float32), g.astype(np.float32), FPS)
    assert got["0.8-1.1"]["frames"] == n - 15  # frames 0-14 have no 0.5-s hop behind them
    assert got["0.8-1.1"]["ratio"] == pytest.approx(0.9, rel=RTOL_SPEED)
    for name in BAND_NAMES:
        if name != "0.8-1.1":
            assert got[name] == {"ratio": None, "frames": 0}, name
    assert_bands(got, np_speed_bands([p], [g], [np.ones(n, bool)]))


def test_speed_ratio_bands_accelerating_through_bands():
    """A root accelerating from rest to 2.6 m/s crosses every band; the prediction is another
    track (slower at first, faster later, noisy); masked tail; two sequences pooled."""
    rng = np.random.default_rng(21)

    def walk(n, a, scale):
        t = np.arange(n) / FPS
        g = np.stack([0.5 * a * t**2, 0.95 + 0.02 * np.sin(5 * t), 0.1 * a * t**2], 1)  # speed 1.02 a t
        p = g * np.array([scale, 1.0, scale]) + 0.3 * g**2 / 10 + rng.normal(0, 0.004, g.shape)
        return p.astype(np.float32), g.astype(np.float32)

    (p1, g1), (p2, g2) = walk(90, 0.85, 0.8), walk(60, 1.6, 1.1)
    m1, m2 = np.arange(90) < 81, np.ones(60, bool)
    m2[30] = False  # an interior invalid frame: hops touching it are dropped
    ref1 = np_speed_bands([p1], [g1], [m1])
    assert all(ref1[b][2] > 0 for b in BAND_NAMES), ref1  # the test reaches every band
    assert_bands(M.speed_ratio_bands(p1, g1, FPS, mask=m1), ref1)
    ref = np_speed_bands([p1, p2], [g1, g2], [m1, m2])
    assert_bands(M.pooled_speed_ratio_bands([p1, p2], [g1, g2], FPS, masks=[m1, m2]), ref)
    # through sequence_metrics and pool (padded batch = the same): both weightings
    pad = lambda x, n: np.concatenate([x, np.full((n - len(x),) + x.shape[1:], np.nan, x.dtype)])  # noqa: E731
    seqs = [SEQ_JIT({"root": pad(p, 90)}, {"root": pad(g, 90)}, pad(m, 90).astype(bool) & (np.arange(90) < len(m)))
            for p, g, m in ((p1, g1, m1), (p2, g2, m2))]  # fmt: skip
    for weighting in ("frame", "sequence"):
        assert_bands(M.pool(seqs, weighting)[M.SPEED_BANDS_KEY], ref)
    assert_bands(M.per_sequence_means(seqs)[M.SPEED_BANDS_KEY][1], np_speed_bands([p2], [g2], [m2]))


def test_speed_ratio_bands_short_or_still():
    g = np.zeros((15, 3), np.float32)  # no frame has a 0.5-s hop behind it
    assert all(v == {"ratio": None, "frames": 0} for v in M.speed_ratio_bands(g, g, FPS).values())
    g = np.tile(np.float32([0, 0.9, 0]), (40, 1))  # standing: below 0.3 m/s, in no band
    assert all(v["frames"] == 0 for v in M.speed_ratio_bands(g + 1.0, g, FPS).values())


def np_wrong_hand(prob, gt, mask):
    """Plain-loop reference: (wrong, gt contact) frames per hand."""
    wrong, n = [0, 0], [0, 0]
    for f in range(len(gt)):
        for s in (0, 1):
            if mask[f] and gt[f, s]:
                n[s] += 1
                wrong[s] += bool(prob[f, 1 - s] > 0.5 and not prob[f, s] > 0.5)
    return wrong, n


def test_contact_wrong_hand_hand_crafted():
    gt = np.array([[1, 0], [1, 0], [0, 1], [1, 1], [0, 0]], bool)

    def share(prob, gt=gt):
        r = M.pool([SEQ_JIT({"contact_prob": np.asarray(prob, np.float32)}, {"contact": gt}, None)])
        return r["contact_wrong_hand"], r["contact_wrong_hand_left"], r["contact_wrong_hand_right"]

    assert share(gt.astype(np.float32)) == (0.0, 0.0, 0.0)  # all correct
    one_hand = gt.copy()
    one_hand[3] = (False, True)
    assert share(one_hand[:, ::-1].astype(np.float32), one_hand) == (1.0, 1.0, 1.0)  # hands swapped
    # swapped, the both-hands frame 3 is still predicted both: not wrong (left 2/3, right 1/2, pooled 3/5)
    assert share(gt[:, ::-1].astype(np.float32)) == pytest.approx((3 / 5, 2 / 3, 1 / 2))
    assert share(np.ones((5, 2))) == (0.0, 0.0, 0.0)  # both hands predicted: never the other hand only
    assert share(np.zeros((5, 2))) == (0.0, 0.0, 0.0)  # missed contact is not a wrong hand
    # frame 0 right only (wrong left), frame 1 both (fine), frame 2 left only (wrong right), frame 3
    # left only (right wrong), frame 4 no gt contact (not counted): left 1/3, right 2/2, pooled 3/5
    prob = [[0.1, 0.9], [0.9, 0.9], [0.6, 0.5], [0.9, 0.2], [0.0, 1.0]]
    assert share(prob) == pytest.approx((3 / 5, 1 / 3, 1.0))
    w, n = M.contact_wrong_hand(np.float32(prob), gt)
    assert w.tolist() == [1, 2] and n.tolist() == [3, 2]


def test_contact_wrong_hand_vs_python_loops():
    rng = np.random.default_rng(22)
    seqs, W, N = [], np.zeros(2), np.zeros(2)
    for n in (23, 31, 12):
        prob = rng.uniform(size=(n, 2)).astype(np.float32)
        prob[::5, 1] = 0.5  # at the threshold: not a predicted contact
        gt = rng.uniform(size=(n, 2)) > 0.5
        mask = rng.uniform(size=n) > 0.2
        seqs.append(SEQ_JIT({"contact_prob": prob}, {"contact": gt}, mask))
        w, c = np_wrong_hand(prob, gt, mask)
        W, N = W + w, N + c
    r = M.pool(seqs)
    assert r["contact_wrong_hand"] == pytest.approx(W.sum() / N.sum(), rel=1e-12)
    assert r["contact_wrong_hand_left"] == pytest.approx(W[0] / N[0], rel=1e-12)
    assert r["contact_wrong_hand_right"] == pytest.approx(W[1] / N[1], rel=1e-12)
    assert 0.0 < r["contact_wrong_hand"] < 1.0
