"""Root (translation) metrics: Trans Err, its 1-s windowed form, the path ratio and the root speed
per band of the true horizontal speed (hop speeds; DESIGN sections 12-13, docs/metrics.md).

Each takes one padded sequence and a validity ``mask: (T,) bool`` and returns ``(sum, count)`` in
the printed unit, as every metric of ``imuhoi_jax.evaluation.metrics`` (which re-exports all of these);
``trans_err_cm`` / ``trans_err_1s_cm`` return the means.
"""

from __future__ import annotations

import functools
import math
from typing import Iterable

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax.geometry import safe_norm
from imuhoi_jax.evaluation.metrics_base import CM, masked_mean, sum_count, valid_mask

# true horizontal root speed bands (m/s; band k = [SPEED_BANDS[k], SPEED_BANDS[k + 1])), DESIGN 13
SPEED_BANDS = (0.3, 0.8, 1.1, 1.4, 2.0, math.inf)
SPEED_BAND_NAMES = tuple(f"{lo:.1f}-{hi:.1f}" for lo, hi in zip(SPEED_BANDS[:-1], SPEED_BANDS[1:]))  # "2.0-inf"
SPEED_HOP_S = 0.5  # speeds on hops of round(fps * SPEED_HOP_S) frames (15 at 30 fps)
SPEED_KEYS = ("speed_band_pred", "speed_band_true", "speed_band_frames")  # each (len(SPEED_BAND_NAMES),)
SPEED_BANDS_KEY = "speed_ratio_bands"  # the pooled name
PATH_MIN_M = 0.5  # a sequence whose true root travels less has no path ratio (weight 0)


@jax.jit
def trans_err(pred_root, gt_root, mask=None):
    """Trans Err: mean |root_pred - root_gt| over the sequence, cm. (T, 3) -> (sum, frames)."""
    p, g = jnp.asarray(pred_root, jnp.float32), jnp.asarray(gt_root, jnp.float32)
    return sum_count(safe_norm(p - g) * CM, valid_mask(mask, p.shape[0]))


@functools.partial(jax.jit, static_argnames=("window",))
def trans_err_window(pred_root, gt_root, mask=None, window: int = 30):
    """TransPose-style translation error over ``window`` frames (1 s = fps frames), cm.

    |(r_pred[t+W] - r_pred[t]) - (r_gt[t+W] - r_gt[t])| for every t with frames t and t+W valid
    (articulate's FullMotionEvaluator, used by TransPose / PIP). (T, 3) -> (sum, number of windows).
    """
    p, g, m, W = _root_pair(pred_root, gt_root, mask, window, "window")
    if p.shape[0] <= W:
        return jnp.float32(0.0), jnp.int32(0)
    d = (p[W:] - p[:-W]) - (g[W:] - g[:-W])
    return sum_count(safe_norm(d) * CM, m[W:] & m[:-W])


def _root_pair(pred_root, gt_root, mask, frames, name):
    """float32 roots (T, 3), the valid-frame mask (T,) and a frame count >= 1 named ``name``."""
    p, g = jnp.asarray(pred_root, jnp.float32), jnp.asarray(gt_root, jnp.float32)
    n = int(frames)
    if n < 1:
        raise ValueError(f"{name}: expected >= 1 frame, found {frames}")
    return p, g, valid_mask(mask, p.shape[0]), n


@functools.partial(jax.jit, static_argnames=("hop",))
def path_ratio(pred_root, gt_root, mask=None, hop: int = 15):
    """Horizontal root path length, predicted over true (issue 23; DESIGN section 12).

    Each path is the sum of horizontal (x, z) displacements between samples ``hop`` frames apart
    (0.5 s at 30 fps: per-frame differences would count jitter as distance) over the valid
    frames. A sequence whose true path is shorter than ``PATH_MIN_M`` gets weight 0; otherwise
    (ratio * valid frames, valid frames), so pooling weights sequences by their frames.
    (T, 3) -> (sum, count)."""
    p, g, m, H = _root_pair(pred_root, gt_root, mask, hop, "hop")
    if p.shape[0] <= H:
        return jnp.float32(0.0), jnp.int32(0)
    # samples t = 0, H, 2H, ...: a hop counts when both ends are valid (masks are valid prefixes)
    idx = jnp.arange(0, p.shape[0] - H, H)
    ok = m[idx] & m[idx + H]
    step = lambda r: jnp.where(ok, safe_norm((r[idx + H] - r[idx])[:, jnp.array([0, 2])]), 0.0)  # noqa: E731
    lp, lg = jnp.sum(step(p)), jnp.sum(step(g))
    n = jnp.where(lg >= PATH_MIN_M, jnp.sum(m, dtype=jnp.int32), 0)
    return jnp.where(n > 0, lp / jnp.maximum(lg, 1e-9), 0.0) * n, n


def _hop(fps) -> int:
    """Frames per speed hop at ``fps``: round(fps * SPEED_HOP_S), at least 1."""
    return max(1, round(float(fps) * SPEED_HOP_S))


@functools.partial(jax.jit, static_argnames=("fps",))
def hop_speed(root, mask=None, fps: float = 30.0):
    """Horizontal root speed on hops of H = round(fps * SPEED_HOP_S) frames (0.5 s), m/s.

    s[t] = |(r[t] - r[t - H])_xz| * fps / H (Y is up), defined for t >= H when frames t and t - H
    are both valid: the first H frames of a sequence have no speed. root: (T, 3); mask: (T,)
    -> (speed (T,), 0 where undefined; defined (T,) bool).
    """
    r = jnp.asarray(root, jnp.float32)
    m, H, T = valid_mask(mask, r.shape[0]), _hop(fps), r.shape[0]
    if T <= H:
        return jnp.zeros((T,), jnp.float32), jnp.zeros((T,), bool)
    d = safe_norm((r[H:] - r[:-H])[:, np.array([0, 2])]) * (float(fps) / H)
    ok = jnp.concatenate([jnp.zeros((H,), bool), m[H:] & m[:-H]])
    return jnp.where(ok, jnp.concatenate([jnp.zeros((H,), jnp.float32), d]), 0.0), ok


@functools.partial(jax.jit, static_argnames=("fps",))
def speed_bands(pred_root, gt_root, mask=None, fps: float = 30.0):
    """Predicted and true hop speeds summed per band of the TRUE speed (issue 30; DESIGN 13).

    Frame t belongs to band k when its true ``hop_speed`` lies in [SPEED_BANDS[k],
    SPEED_BANDS[k + 1]); frames without a speed (the first H frames, hops touching an invalid
    frame) and true speeds below SPEED_BANDS[0] belong to no band. The predicted speed is
    measured the same way on the predicted root. pred_root, gt_root: (T, 3); mask: (T,)
    -> (predicted speed sum (K,), true speed sum (K,) m/s, frames (K,) int32), K bands; pool by
    adding, then ``speed_band_dict``.
    """
    p, g = jnp.asarray(pred_root, jnp.float32), jnp.asarray(gt_root, jnp.float32)
    m = valid_mask(mask, p.shape[0])
    sp, ok = hop_speed(p, m, fps)
    sg, _ = hop_speed(g, m, fps)
    lo, hi = np.asarray(SPEED_BANDS[:-1], np.float32), np.asarray(SPEED_BANDS[1:], np.float32)
    inb = ok[:, None] & (sg[:, None] >= lo) & (sg[:, None] < hi)  # (T, K)
    band_sum = lambda s: jnp.sum(jnp.where(inb, s[:, None], 0.0), 0)  # noqa: E731
    return band_sum(sp), band_sum(sg), jnp.sum(inb, 0, dtype=jnp.int32)


def speed_band_dict(pred_sum, true_sum, frames) -> dict:
    """Per-band sums (K,) -> ``{name: {"ratio": pred_sum / true_sum (None without frames),
    "frames": int}}`` in SPEED_BAND_NAMES order (JSON-ready)."""
    ps, ts, n = (np.asarray(x, np.float64).reshape(-1) for x in (pred_sum, true_sum, frames))
    return {name: {"ratio": float(ps[k] / ts[k]) if n[k] > 0 else None, "frames": int(n[k])}
            for k, name in enumerate(SPEED_BAND_NAMES)}  # fmt: skip


def pooled_speed_ratio_bands(pred_roots: Iterable, true_roots: Iterable, fps: float = 30.0,
                             masks: Iterable | None = None) -> dict:
    """``speed_ratio_bands`` pooled over sequences: per band, the predicted hop speeds summed over
    the band's frames of every sequence over the true ones (hops never cross sequences).
    pred_roots, true_roots: per-sequence (T_i, 3) root tracks (any root: the model's, an
    integrated velocity, ...); masks: matching (T_i,) masks (None: all valid). -> band dict."""
    pred_roots, true_roots = list(pred_roots), list(true_roots)
    masks = [None] * len(pred_roots) if masks is None else list(masks)
    if not len(pred_roots) == len(true_roots) == len(masks):
        raise ValueError(f"pred_roots, true_roots, masks: expected one entry per sequence, found "
                         f"{len(pred_roots)}, {len(true_roots)}, {len(masks)}")  # fmt: skip
    sums = [jax.device_get(speed_bands(p, g, m, float(fps))) for p, g, m in zip(pred_roots, true_roots, masks)]
    return speed_band_dict(*(np.sum([np.asarray(s[j], np.float64) for s in sums], 0) for j in range(3)))


def speed_ratio_bands(pred_root, true_root, fps: float = 30.0, mask=None) -> dict:
    """Root speed ratio per band of the true horizontal speed, one sequence (DESIGN 13).

    pred_root, true_root: (T, 3) world, m (Y up); mask: (T,) or None. -> ``{"0.3-0.8": {"ratio":
    sum of predicted / sum of true hop speeds over the band's frames, or None, "frames": int},
    ..., "2.0-inf": {...}}`` (``speed_bands``, ``speed_band_dict``)."""
    return pooled_speed_ratio_bands([pred_root], [true_root], fps, None if mask is None else [mask])


@jax.jit
def trans_err_cm(pred_root, gt_root, mask=None):
    """Mean of ``trans_err`` (cm)."""
    return masked_mean(*trans_err(pred_root, gt_root, mask))


@functools.partial(jax.jit, static_argnames=("fps",))
def trans_err_1s_cm(pred_root, gt_root, mask=None, fps: float = 30.0):
    """Mean of ``trans_err_window`` over 1-second windows (round(fps) frames), cm."""
    return masked_mean(*trans_err_window(pred_root, gt_root, mask, max(1, round(float(fps)))))
