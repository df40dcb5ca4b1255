"""Evaluation metrics (DESIGN section 7; formulas, joints, frames and pooling in docs/metrics.md).

Every metric is a pure function of one padded sequence (time is the leading axis, length T) and a
validity ``mask: (T,) bool``; frames outside the mask are ignored even if they hold NaN or garbage.
Each returns a pair ``(sum, count)`` of per-frame (or per-window) errors already in the printed
unit (cm, degrees, km/s^3, ...), so a data set is pooled exactly by adding sums and counts
(frame-weighted mean) and a batch is handled with ``jax.vmap``. ``masked_mean(sum, count)`` turns a
pair into a mean (NaN when count is 0); the ``*_cm`` / ``*_deg`` convenience functions return it.

``sequence_metrics(pred, gt, mask, fps)`` gathers every pair for one sequence; ``pool(list)``
pools them over a data set into the names of the ``imuhoi eval`` JSON; ``per_sequence_means``
gives one mean per sequence. Contact scores are kept as counts (tp, fp, fn, tn) per hand, the
root speed bands as per-band sums (predicted speed, true speed, frames): ``speed_ratio_bands``
turns them into ``{band: {"ratio", "frames"}}`` (also on its own, for any root track).

Variants labelled ``*_official`` reproduce the authors' public PyTorch evaluator for the paper
(its ``evaluate_model``): they are for comparison with the paper's tables and are not the
quantities their names suggest (see docs/metrics.md).

This module holds the body, object, contact and curve metrics and the pooling; the root metrics
(Trans Err, path ratio, speed bands) are in ``metrics_root`` and the shared pair machinery
(units, masks, ``masked_mean``) in ``metrics_base``, both re-exported here.
"""

from __future__ import annotations

import functools
from typing import Iterable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax.model.body import BODY_JOINTS, HAND_JOINTS, inverse_kinematics
from imuhoi_jax.geometry import geodesic_angle, matrix_to_axis_angle, safe_norm
from imuhoi_jax.evaluation.metrics_base import CM, DEG, as_bool, check_shape, masked_mean, sum_count, valid_mask, windows_valid
from imuhoi_jax.evaluation.metrics_root import PATH_MIN_M, SPEED_BAND_NAMES, SPEED_BANDS, SPEED_BANDS_KEY, SPEED_HOP_S, SPEED_KEYS, hop_speed, path_ratio, pooled_speed_ratio_bands, speed_band_dict, speed_bands, speed_ratio_bands, trans_err, trans_err_1s_cm, trans_err_cm, trans_err_window

CONTACT_THRESHOLD = 0.5  # contact_prob > threshold counts as predicted contact (official: > 0.5)
OFFICIAL_ANG_JOINTS = tuple(range(1, 22))  # the official code scores local `pose_body` (joints 1-21)
# Joints DynaIP / TransPose / PIP score (they exclude 0, 7, 8, 10, 11, 20-23); pass as `joints=`.
DYNAIP_ANG_JOINTS = (1, 2, 3, 4, 5, 6, 9, 12, 13, 14, 15, 16, 17, 18, 19)

# Names of the (sum, count) entries of `sequence_metrics` (= the mean names written by `pool`).
MEAN_KEYS = (
    "obj_err_cm",
    "hoi_err_cm",
    "hoi_err_left_cm",
    "hoi_err_right_cm",
    "pos_err_cm",
    "ang_err_deg",
    "jitter_km_s3",
    "trans_err_cm",
    "trans_err_1s_cm",
    "path_ratio",
    "hoi_err_official_cm",
    "ang_err_official_deg",
    "jitter_official_mm_frame2",
)
# (sum, count) entries pooled like MEAN_KEYS, kept apart so that the names above keep their order
WRONG_HAND_KEYS = ("contact_wrong_hand", "contact_wrong_hand_left", "contact_wrong_hand_right")
PAIR_KEYS = MEAN_KEYS + WRONG_HAND_KEYS
CONTACT_KEYS = ("contact_tp", "contact_fp", "contact_fn", "contact_tn")  # each (2,) [left, right]
HAND_NAMES = ("left", "right")

PRED_KEYS = ("joints", "global_rot", "root", "obj_pos", "wrists", "contact_prob")
GT_KEYS = ("joints", "global_rot", "root", "obj_pos", "wrists", "contact")


# --------------------------------------------------------------------------------------------
# body


@functools.partial(jax.jit, static_argnames=("joints",))
def pos_err(pred_joints, gt_joints, mask=None, joints=BODY_JOINTS):
    """Pos Err: mean joint position error after aligning the pelvis (joint 0), cm.

    pred_joints, gt_joints: (T, J>=22, 3) world, m; mask: (T,) -> (sum over frames of the per-frame
    mean over ``joints`` (cm), number of valid frames).
    """
    p, g = jnp.asarray(pred_joints, jnp.float32), jnp.asarray(gt_joints, jnp.float32)
    idx = np.asarray(joints)
    d = (p[:, idx] - p[:, :1]) - (g[:, idx] - g[:, :1])
    e = jnp.mean(safe_norm(d), -1) * CM
    return sum_count(e, valid_mask(mask, p.shape[0]))


@functools.partial(jax.jit, static_argnames=("joints",))
def ang_err(pred_rot, gt_rot, mask=None, joints=BODY_JOINTS):
    """Ang Err: mean geodesic angle between predicted and true GLOBAL joint rotations, degrees.

    pred_rot, gt_rot: (T, J, 3, 3); mask: (T,) -> (sum over frames of the per-frame mean over
    ``joints`` (deg), number of valid frames).
    """
    idx = np.asarray(joints)
    Rp, Rg = jnp.asarray(pred_rot, jnp.float32)[:, idx], jnp.asarray(gt_rot, jnp.float32)[:, idx]
    e = jnp.mean(geodesic_angle(Rp, Rg), -1) * DEG
    return sum_count(e, valid_mask(mask, Rp.shape[0]))


@functools.partial(jax.jit, static_argnames=("joints",))
def ang_err_official(pred_rot, gt_rot, mask=None, joints=OFFICIAL_ANG_JOINTS):
    """The official code's "MPJRE": mean |axis-angle difference| of LOCAL rotations, x 180/pi.

    NOT an angle: the mean over ``joints`` (default 1-21, ``pose_body``) and the 3 components of
    |aa(R_local_pred) - aa(R_local_gt)| in "degrees". pred_rot, gt_rot: (T, 24, 3, 3) GLOBAL
    (converted to local with the SMPL tree); mask: (T,) -> (sum, number of valid frames).
    """
    Rp, Rg = jnp.asarray(pred_rot, jnp.float32), jnp.asarray(gt_rot, jnp.float32)
    idx = np.asarray(joints)
    ap = matrix_to_axis_angle(inverse_kinematics(Rp)[:, idx])
    ag = matrix_to_axis_angle(inverse_kinematics(Rg)[:, idx])
    e = jnp.mean(jnp.abs(ap - ag), (-1, -2)) * DEG
    return sum_count(e, valid_mask(mask, Rp.shape[0]))


@functools.partial(jax.jit, static_argnames=("joints",))
def jitter(pred_joints, mask=None, fps: float = 30.0, joints=BODY_JOINTS):
    """Jitter: mean jerk magnitude of the predicted world joints, km/s^3.

    jerk_t = |x[t+3] - 3 x[t+2] + 3 x[t+1] - x[t]| * fps^3 (m/s^3) / 1000, averaged over ``joints``;
    one value per window of 4 valid frames. pred_joints: (T, J, 3) -> (sum, number of windows).
    """
    x = jnp.asarray(pred_joints, jnp.float32)[:, np.asarray(joints)]
    m = valid_mask(mask, x.shape[0])
    if x.shape[0] < 4:
        return jnp.float32(0.0), jnp.int32(0)
    d3 = x[3:] - 3.0 * x[2:-1] + 3.0 * x[1:-2] - x[:-3]
    e = jnp.mean(safe_norm(d3), -1) * (fps**3 / 1000.0)
    return sum_count(e, windows_valid(m, 4))


@functools.partial(jax.jit, static_argnames=("joints",))
def jitter_official(pred_joints, mask=None, joints=BODY_JOINTS):
    """The official code's "jitter": mean |second difference| of the predicted world joints x 1000.

    |x[t+2] - 2 x[t+1] + x[t]| in mm/frame^2 (no fps: NOT a jerk), averaged over ``joints``; one
    value per window of 3 valid frames. pred_joints: (T, J, 3) -> (sum, number of windows).
    """
    x = jnp.asarray(pred_joints, jnp.float32)[:, np.asarray(joints)]
    m = valid_mask(mask, x.shape[0])
    if x.shape[0] < 3:
        return jnp.float32(0.0), jnp.int32(0)
    d2 = x[2:] - 2.0 * x[1:-1] + x[:-2]
    e = jnp.mean(safe_norm(d2), -1) * 1000.0
    return sum_count(e, windows_valid(m, 3))


# --------------------------------------------------------------------------------------------
# object and interaction


@jax.jit
def obj_err(pred_obj, gt_obj, mask=None):
    """Obj Err: mean |p_O_pred - p_O_gt| over the valid frames, cm. (T, 3) -> (sum, frames)."""
    p, g = jnp.asarray(pred_obj, jnp.float32), jnp.asarray(gt_obj, jnp.float32)
    return sum_count(safe_norm(p - g) * CM, valid_mask(mask, p.shape[0]))


@jax.jit
def hoi_err(pred_obj, pred_hands, gt_obj, gt_hands, contact, mask=None):
    """HOI Err per hand on its (ground-truth) contact frames, cm.

    e_t^s = |(p_O_pred - p_H^s_pred) - (p_O_gt - p_H^s_gt)| on frames where hand s touches the
    object. pred_obj, gt_obj: (T, 3); pred_hands, gt_hands: (T, 2, 3) [left, right] wrist
    positions; contact: (T, 2) bool. -> (sum (2,), count (2,)) per hand; pool both hands by adding.
    """
    po, go = jnp.asarray(pred_obj, jnp.float32), jnp.asarray(gt_obj, jnp.float32)
    ph, gh = jnp.asarray(pred_hands, jnp.float32), jnp.asarray(gt_hands, jnp.float32)
    d = (po[:, None] - ph) - (go[:, None] - gh)  # (T, 2, 3)
    e = safe_norm(d) * CM
    valid = valid_mask(mask, po.shape[0])[:, None] & as_bool(contact)
    valid = jnp.broadcast_to(valid, e.shape)
    return jnp.sum(jnp.where(valid, e, 0.0), 0), jnp.sum(valid, 0, dtype=jnp.int32)


@jax.jit
def hoi_err_official(pred_obj, pred_hands, pred_pelvis, gt_obj, gt_hands, gt_pelvis, contact, mask=None):
    """The official code's "HOI error": contact-frame hand-relative errors of both hands pooled
    with pelvis-relative object errors on the frames where neither hand is in contact, cm.

    Entries: e_t^s (as ``hoi_err``) for each hand s in contact at t, plus
    |(p_O_pred - pelvis_pred) - (p_O_gt - pelvis_gt)| for each frame without contact (a frame where
    both hands touch counts twice). pred_pelvis, gt_pelvis: (T, 3) (joint 0).
    -> (sum, number of entries).
    """
    s_h, n_h = hoi_err(pred_obj, pred_hands, gt_obj, gt_hands, contact, mask)
    po, go = jnp.asarray(pred_obj, jnp.float32), jnp.asarray(gt_obj, jnp.float32)
    pp, gp = jnp.asarray(pred_pelvis, jnp.float32), jnp.asarray(gt_pelvis, jnp.float32)
    e = safe_norm((po - pp) - (go - gp)) * CM
    none = valid_mask(mask, po.shape[0]) & ~jnp.any(as_bool(contact), -1)
    s_n, n_n = sum_count(e, none)
    return jnp.sum(s_h) + s_n, jnp.sum(n_h) + n_n


@jax.jit
def contact_counts(contact_prob, contact, mask=None, threshold: float = CONTACT_THRESHOLD):
    """Confusion counts of hand contact per hand: predicted = contact_prob > threshold.

    contact_prob: (T, 2) probabilities; contact: (T, 2) ground truth (bool or 0/1).
    -> (tp, fp, fn, tn), each (2,) int32 [left, right], over the valid frames.
    """
    prob = jnp.asarray(contact_prob, jnp.float32)
    m = valid_mask(mask, prob.shape[0])[:, None]
    p = jnp.where(m, prob > threshold, False)
    g = as_bool(contact)
    cnt = lambda x: jnp.sum(m & x, 0, dtype=jnp.int32)  # noqa: E731
    return cnt(p & g), cnt(p & ~g), cnt(~p & g), cnt(~p & ~g)


@jax.jit
def contact_wrong_hand(contact_prob, contact, mask=None, threshold: float = CONTACT_THRESHOLD):
    """Ground-truth contact frames that the prediction gives to the other hand only, per hand.

    Frame t of hand s (other hand o) is wrong when c_t^s and the prediction (contact_prob >
    threshold, as ``contact_counts``) has o in contact and s not; a frame with both hands
    predicted is not wrong. contact_prob: (T, 2); contact: (T, 2) ground truth (bool or 0/1).
    -> (wrong frames (2,), ground-truth contact frames (2,)) int32 [left, right] over the valid
    frames; pool both hands by adding.
    """
    prob = jnp.asarray(contact_prob, jnp.float32)
    p = prob > threshold
    g = valid_mask(mask, prob.shape[0])[:, None] & as_bool(contact)
    wrong = g & p[:, ::-1] & ~p
    return jnp.sum(wrong, 0, dtype=jnp.int32), jnp.sum(g, 0, dtype=jnp.int32)


def precision_recall_f1(tp, fp, fn):
    """Precision tp/(tp+fp), recall tp/(tp+fn), F1 2tp/(2tp+fp+fn) from counts (any shape, numpy).

    A score whose denominator is 0 is NaN (undefined).
    """
    tp, fp, fn = (np.asarray(x, np.float64) for x in (tp, fp, fn))
    return masked_mean(tp, tp + fp), masked_mean(tp, tp + fn), masked_mean(2 * tp, 2 * tp + fp + fn)


# --------------------------------------------------------------------------------------------
# error-vs-time curves


@jax.jit
def cumulative_mean_curve(err, mask=None):
    """Cumulative mean error against time: c[t] = sum_{s<=t} valid e[s] / #valid entries up to t.

    err: (T,) or (T, K) (e.g. per-hand HOI errors, pooled over K); mask: broadcastable to err
    ((T,), (T, 1) or (T, K)) -> (T,), NaN until the first valid entry.
    """
    err = jnp.asarray(err, jnp.float32)
    if mask is None:
        mask = jnp.ones(err.shape[:1], bool)
    mask = jnp.asarray(mask).astype(bool)
    if mask.ndim == 1 and err.ndim > 1:
        mask = mask.reshape(mask.shape + (1,) * (err.ndim - 1))
    mask = jnp.broadcast_to(mask, err.shape)
    ax = tuple(range(1, err.ndim))
    s = jnp.cumsum(jnp.sum(jnp.where(mask, err, 0.0), ax), 0)
    n = jnp.cumsum(jnp.sum(mask, ax, dtype=jnp.int32), 0)
    return masked_mean(s, n)


def pool_cumulative_curves(errs: Iterable, masks: Iterable | None = None, weighting: str = "frame"):
    """Data-set error-vs-time curve from sequences of different lengths (numpy, float64).

    errs: per-sequence (T_i,) or (T_i, K) errors; masks: matching masks (None: all valid). A
    sequence takes part at time t while t < its length (last valid frame + 1). ``frame``: ratio of
    the summed cumulative sums and counts; ``sequence``: mean of the per-sequence cumulative means.
    -> (max T_i,) float64.
    """
    errs = [np.asarray(e, np.float64) for e in errs]
    masks = [None] * len(errs) if masks is None else list(masks)
    if len(masks) != len(errs):
        raise ValueError(f"masks: expected {len(errs)} entries (one per sequence), found {len(masks)}")
    if weighting not in ("frame", "sequence"):
        raise ValueError(f"weighting: expected 'frame' or 'sequence', found {weighting!r}")
    T = max((e.shape[0] for e in errs), default=0)
    S, N, C, K = np.zeros(T), np.zeros(T), np.zeros(T), np.zeros(T)
    for e, m in zip(errs, masks):
        m = np.ones(e.shape[:1], bool) if m is None else np.asarray(m, bool)
        if m.ndim == 1 and e.ndim > 1:
            m = m.reshape(m.shape + (1,) * (e.ndim - 1))
        m = np.broadcast_to(m, e.shape)
        ax = tuple(range(1, e.ndim))
        s = np.cumsum(np.where(m, e, 0.0).sum(ax) if ax else np.where(m, e, 0.0))
        n = np.cumsum(m.sum(ax) if ax else m)
        frames = np.nonzero(m.any(ax) if ax else m)[0]
        L = frames[-1] + 1 if frames.size else 0
        S[:L] += s[:L]
        N[:L] += n[:L]
        ok = n[:L] > 0
        C[:L][ok] += s[:L][ok] / n[:L][ok]
        K[:L][ok] += 1
    if weighting == "frame":
        return masked_mean(S, N)
    return masked_mean(C, K)


@jax.jit
def frame_errors(pred: Mapping, gt: Mapping) -> dict:
    """Per-frame errors for error-vs-time curves (no mask applied; pass yours to the curve).

    Keys as in ``sequence_metrics``; each entry is computed when its keys are present:
    ``obj_err_cm`` (T,), ``trans_err_cm`` (T,), ``hoi_err_cm`` (T, 2) per hand with ``hoi_valid``
    (T, 2) = gt contact (use it as the curve's mask, combined with the frame mask).
    """
    out = {}
    if "obj_pos" in pred and "obj_pos" in gt:
        out["obj_err_cm"] = safe_norm(jnp.asarray(pred["obj_pos"]) - jnp.asarray(gt["obj_pos"])) * CM
        if "contact" in gt and all("wrists" in d or "joints" in d for d in (pred, gt)):
            P, G = ({k: jnp.asarray(v, jnp.float32) for k, v in d.items() if k != "contact"} for d in (pred, gt))
            d = (P["obj_pos"][:, None] - _hands(P, "pred")) - (G["obj_pos"][:, None] - _hands(G, "gt"))
            out["hoi_err_cm"] = safe_norm(d) * CM
            out["hoi_valid"] = as_bool(gt["contact"])
    if "root" in pred and "root" in gt:
        out["trans_err_cm"] = safe_norm(jnp.asarray(pred["root"]) - jnp.asarray(gt["root"])) * CM
    return out


# --------------------------------------------------------------------------------------------
# one sequence, a data set


def _hands(d, name):
    if "wrists" in d:
        return check_shape(f"{name}['wrists']", d["wrists"], (2, 3))
    return d["joints"][:, np.asarray(HAND_JOINTS)]


def sequence_metrics(pred: Mapping, gt: Mapping, mask=None, fps: float = 30.0, window_s: float = 1.0):
    """All metrics of one sequence as (sum, count) pairs (jit with ``static_argnames=("fps",
    "window_s")``; vmap over a batch of padded sequences; see ``batch_metrics``).

    pred keys: ``joints`` (T, 24, 3) world, ``global_rot`` (T, 24, 3, 3), ``root`` (T, 3),
    ``obj_pos`` (T, 3), optional ``wrists`` (T, 2, 3) (default joints 20/21), ``contact_prob``
    (T, 2). gt keys: the same with ``contact`` (T, 2) bool instead of ``contact_prob``. A metric is
    computed when the keys it needs are present (``pos_err``/``jitter``: joints; ``ang_err``:
    global_rot; ``trans_err``: root; ``obj_err``: obj_pos; ``hoi_err``: obj_pos, joints or wrists
    and gt contact; contact scores and ``contact_wrong_hand*``: contact_prob and contact; speed
    bands: root). mask: (T,) bool or None. fps: frames per second (a Python number: jitter scale,
    the 1-s window = round(fps*window_s) and the 0.5-s speed hop).

    -> dict: each name of ``PAIR_KEYS`` that could be computed -> (sum, count) in its unit,
    ``contact_tp/fp/fn/tn`` -> (2,) int32 counts [left, right], ``speed_band_pred/true/frames``
    -> (K,) per-band sums (``speed_bands``), ``n_frames`` -> int32.
    """
    for d, name, keys in ((pred, "pred", PRED_KEYS), (gt, "gt", GT_KEYS)):
        unknown = sorted(set(d) - set(keys))
        if unknown:
            raise ValueError(f"{name}: unknown key(s) {unknown}; expected a subset of {list(keys)}")
    shapes = {"joints": (None, 3), "global_rot": (24, 3, 3), "root": (3,), "obj_pos": (3,),
              "wrists": (2, 3), "contact_prob": (2,), "contact": (2,)}  # fmt: skip
    P = {k: check_shape(f"pred['{k}']", v, shapes[k]) for k, v in pred.items()}
    G = {k: (jnp.asarray(v) if k == "contact" else check_shape(f"gt['{k}']", v, shapes[k])) for k, v in gt.items()}
    if "contact" in G and G["contact"].shape[1:] != (2,):
        raise ValueError(f"gt['contact']: expected shape (T, 2), found {tuple(G['contact'].shape)}")
    lengths = {f"{n}['{k}']": v.shape[0] for n, d in (("pred", P), ("gt", G)) for k, v in d.items()}
    if not lengths:
        raise ValueError("pred, gt: no arrays given")
    T = next(iter(lengths.values()))
    if any(t != T for t in lengths.values()):
        raise ValueError(f"sequence length T differs between arrays: {lengths}")
    for d, name in ((P, "pred"), (G, "gt")):
        if "joints" in d and d["joints"].shape[1] < 22:
            raise ValueError(f"{name}['joints']: expected at least 22 joints, found {d['joints'].shape[1]}")
    m = valid_mask(mask, T)
    fps = float(fps)
    if not fps > 0:
        raise ValueError(f"fps: expected > 0, found {fps}")

    out = {"n_frames": jnp.sum(m, dtype=jnp.int32)}
    both = lambda k: k in P and k in G  # noqa: E731
    if both("joints"):
        out["pos_err_cm"] = pos_err(P["joints"], G["joints"], m)
    if "joints" in P:
        out["jitter_km_s3"] = jitter(P["joints"], m, fps)
        out["jitter_official_mm_frame2"] = jitter_official(P["joints"], m)
    if both("global_rot"):
        out["ang_err_deg"] = ang_err(P["global_rot"], G["global_rot"], m)
        out["ang_err_official_deg"] = ang_err_official(P["global_rot"], G["global_rot"], m)
    if both("root"):
        out["trans_err_cm"] = trans_err(P["root"], G["root"], m)
        out["trans_err_1s_cm"] = trans_err_window(P["root"], G["root"], m, max(1, round(fps * window_s)))
        out["path_ratio"] = path_ratio(P["root"], G["root"], m, max(1, round(fps / 2)))
        out.update(zip(SPEED_KEYS, speed_bands(P["root"], G["root"], m, fps)))
    if both("obj_pos"):
        out["obj_err_cm"] = obj_err(P["obj_pos"], G["obj_pos"], m)
        has_hands = all("wrists" in d or "joints" in d for d in (P, G))
        if has_hands and "contact" in G:
            ph, gh = _hands(P, "pred"), _hands(G, "gt")
            s, n = hoi_err(P["obj_pos"], ph, G["obj_pos"], gh, G["contact"], m)
            out["hoi_err_left_cm"] = (s[0], n[0])
            out["hoi_err_right_cm"] = (s[1], n[1])
            out["hoi_err_cm"] = (jnp.sum(s), jnp.sum(n))
            if both("joints"):
                out["hoi_err_official_cm"] = hoi_err_official(
                    P["obj_pos"], ph, P["joints"][:, 0], G["obj_pos"], gh, G["joints"][:, 0], G["contact"], m
                )
    if "contact_prob" in P and "contact" in G:
        out.update(zip(CONTACT_KEYS, contact_counts(P["contact_prob"], G["contact"], m)))
        w, n = contact_wrong_hand(P["contact_prob"], G["contact"], m)
        out.update(zip(WRONG_HAND_KEYS, ((jnp.sum(w), jnp.sum(n)), (w[0], n[0]), (w[1], n[1]))))
    return out


@functools.lru_cache(maxsize=None)
def _batch_fn(fps: float, window_s: float):
    return jax.jit(jax.vmap(functools.partial(sequence_metrics, fps=fps, window_s=window_s)))


def batch_metrics(pred: Mapping, gt: Mapping, mask, fps: float = 30.0, window_s: float = 1.0):
    """``sequence_metrics`` over a batch of padded sequences, jitted (one compile per shape set).

    Arrays carry a leading batch axis B (pred['joints']: (B, T, 24, 3), ...); mask: (B, T) bool.
    -> the same dict with a leading B on every entry; ``pool`` accepts it directly.
    """
    return _batch_fn(float(fps), float(window_s))(dict(pred), dict(gt), jnp.asarray(mask).astype(bool))


def _flatten(metrics) -> dict:
    """List of (possibly batched) sequence_metrics dicts -> dict of numpy arrays with one row per
    sequence (sums/counts (N,), contact counts (N, 2), speed-band sums (N, K))."""
    if isinstance(metrics, Mapping):
        metrics = [metrics]
    metrics = list(metrics)
    if not metrics:
        raise ValueError("metrics: expected at least one sequence_metrics dict, found none")
    keys = set(metrics[0])
    for i, d in enumerate(metrics):
        if set(d) != keys:
            raise ValueError(f"metrics[{i}]: keys {sorted(d)} differ from metrics[0]'s {sorted(keys)}")
    out = {}
    for k in keys:
        if k in PAIR_KEYS:
            out[k] = tuple(np.concatenate([np.asarray(d[k][j], np.float64).reshape(-1) for d in metrics])
                           for j in (0, 1))  # fmt: skip
        elif k in CONTACT_KEYS:
            out[k] = np.concatenate([np.asarray(d[k], np.int64).reshape(-1, 2) for d in metrics])
        elif k in SPEED_KEYS:
            out[k] = np.concatenate([np.asarray(d[k], np.float64).reshape(-1, len(SPEED_BAND_NAMES)) for d in metrics])
        elif k == "n_frames":
            out[k] = np.concatenate([np.asarray(d[k], np.int64).reshape(-1) for d in metrics])
        else:
            raise ValueError(f"metrics: unknown key {k!r}")
    return out


def per_sequence_means(metrics) -> dict:
    """One mean per sequence: name -> (N,) float64 (NaN where the sequence has no valid entry);
    ``speed_ratio_bands`` -> a list of N band dicts (``speed_band_dict``).

    Contact scores per sequence follow the official rule: NaN where the ground truth of that hand
    holds a single class over the sequence (sklearn's f1 is skipped there).
    """
    flat = _flatten(metrics)
    out = _per_sequence(flat)
    if all(k in flat for k in SPEED_KEYS):
        out[SPEED_BANDS_KEY] = [speed_band_dict(*row) for row in zip(*(flat[k] for k in SPEED_KEYS))]
    return out


def _per_sequence(flat) -> dict:
    """The (N,) means of ``per_sequence_means`` from a ``_flatten`` dict."""
    out = {k: masked_mean(*flat[k]) for k in PAIR_KEYS if k in flat}
    if all(k in flat for k in CONTACT_KEYS):
        tp, fp, fn, tn = (flat[k] for k in CONTACT_KEYS)
        pos, n = tp + fn, tp + fp + fn + tn
        single = (pos == 0) | (pos == n)
        for name, v in zip(("precision", "recall", "f1"), precision_recall_f1(tp, fp, fn)):
            v = np.where(single, np.nan, v)
            for h, hand in enumerate(HAND_NAMES):
                out[f"contact_{name}_{hand}"] = v[:, h]
    return out


def _nanmean(x):
    x = np.asarray(x, np.float64)
    x = x[~np.isnan(x)]
    return float(x.mean()) if x.size else float("nan")


def pool(metrics, weighting: str = "frame") -> dict:
    """Pool sequence metrics over a data set -> {name: float}.

    metrics: a list of ``sequence_metrics`` dicts (each may carry a batch axis, as from
    ``batch_metrics``) or one such dict. ``frame`` (default): every valid frame (window, contact
    frame) of the data set weighs the same: sum of sums / sum of counts; contact precision / recall /
    F1 from the pooled counts. ``sequence``: the official protocol, the mean of the per-sequence
    means over the sequences where they are defined. Undefined results are NaN.
    ``speed_ratio_bands`` is a ratio of sums over all frames of the data set under both weightings
    (its definition sums over frames); its band dict holds None where a band has no frames.
    Names: ``PAIR_KEYS`` present, ``contact_{precision,recall,f1}_{left,right}``, ``speed_ratio_bands``.
    """
    if weighting not in ("frame", "sequence"):
        raise ValueError(f"weighting: expected 'frame' or 'sequence', found {weighting!r}")
    flat = _flatten(metrics)
    if weighting == "sequence":
        out = {k: _nanmean(v) for k, v in _per_sequence(flat).items()}
    else:
        out = {k: float(masked_mean(flat[k][0].sum(), flat[k][1].sum())) for k in PAIR_KEYS if k in flat}
        if all(k in flat for k in CONTACT_KEYS):
            tp, fp, fn = (flat[k].sum(0) for k in CONTACT_KEYS[:3])
            for name, v in zip(("precision", "recall", "f1"), precision_recall_f1(tp, fp, fn)):
                for h, hand in enumerate(HAND_NAMES):
                    out[f"contact_{name}_{hand}"] = float(v[h])
    if all(k in flat for k in SPEED_KEYS):
        out[SPEED_BANDS_KEY] = speed_band_dict(*(flat[k].sum(0) for k in SPEED_KEYS))
    return out


def dataset_counts(metrics) -> dict:
    """{"n_sequences", "n_frames"} (valid frames) of a list of (batched) sequence_metrics dicts."""
    n = _flatten(metrics)["n_frames"]
    return {"n_sequences": int(n.shape[0]), "n_frames": int(n.sum())}


# --------------------------------------------------------------------------------------------
# convenience means (one sequence)


@functools.partial(jax.jit, static_argnames=("joints",))
def pos_err_cm(pred_joints, gt_joints, mask=None, joints=BODY_JOINTS):
    """Mean of ``pos_err`` (cm)."""
    return masked_mean(*pos_err(pred_joints, gt_joints, mask, joints))


@functools.partial(jax.jit, static_argnames=("joints",))
def ang_err_deg(pred_rot, gt_rot, mask=None, joints=BODY_JOINTS):
    """Mean of ``ang_err`` (degrees)."""
    return masked_mean(*ang_err(pred_rot, gt_rot, mask, joints))


@functools.partial(jax.jit, static_argnames=("joints",))
def ang_err_official_deg(pred_rot, gt_rot, mask=None, joints=OFFICIAL_ANG_JOINTS):
    """Mean of ``ang_err_official`` (mean |axis-angle difference| x 180/pi: not an angle)."""
    return masked_mean(*ang_err_official(pred_rot, gt_rot, mask, joints))


@functools.partial(jax.jit, static_argnames=("joints",))
def jitter_km_s3(pred_joints, mask=None, fps: float = 30.0, joints=BODY_JOINTS):
    """Mean of ``jitter`` (km/s^3)."""
    return masked_mean(*jitter(pred_joints, mask, fps, joints))


@functools.partial(jax.jit, static_argnames=("joints",))
def jitter_official_mm_frame2(pred_joints, mask=None, joints=BODY_JOINTS):
    """Mean of ``jitter_official`` (mm/frame^2: a second difference, not a jerk)."""
    return masked_mean(*jitter_official(pred_joints, mask, joints))


@jax.jit
def obj_err_cm(pred_obj, gt_obj, mask=None):
    """Mean of ``obj_err`` (cm)."""
    return masked_mean(*obj_err(pred_obj, gt_obj, mask))


@jax.jit
def hoi_err_cm(pred_obj, pred_hands, gt_obj, gt_hands, contact, mask=None):
    """``hoi_err`` pooled over the contact frames of both hands (cm)."""
    s, n = hoi_err(pred_obj, pred_hands, gt_obj, gt_hands, contact, mask)
    return masked_mean(jnp.sum(s), jnp.sum(n))


@jax.jit
def hoi_err_official_cm(pred_obj, pred_hands, pred_pelvis, gt_obj, gt_hands, gt_pelvis, contact, mask=None):
    """Mean of ``hoi_err_official`` (cm; mixes pelvis-relative errors on no-contact frames)."""
    sc = hoi_err_official(pred_obj, pred_hands, pred_pelvis, gt_obj, gt_hands, gt_pelvis, contact, mask)
    return masked_mean(*sc)
