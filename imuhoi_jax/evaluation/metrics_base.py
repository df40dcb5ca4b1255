"""The (sum, count) machinery every metric shares: units, validity masks, NaN-safe sums, shape checks.

A metric of one padded sequence (time leading, length T) returns ``(sum, count)`` over its valid
frames (``imuhoi_jax.evaluation.metrics``); ``masked_mean`` turns a pair into a mean.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

CM = 100.0  # m -> cm
DEG = 180.0 / math.pi  # rad -> degrees


def valid_mask(mask, T: int):
    """None -> all frames valid; otherwise (T,) bool (0/1 accepted)."""
    if mask is None:
        return jnp.ones((T,), bool)
    mask = jnp.asarray(mask)
    if mask.shape != (T,):
        raise ValueError(f"mask: expected shape ({T},), found {tuple(mask.shape)}")
    return mask.astype(bool)


def sum_count(per_frame, valid):
    """Sum of per_frame over valid entries (NaN-safe: invalid entries are replaced, not multiplied)
    and the number of valid entries. per_frame, valid: same shape -> (sum float32, count int32)."""
    valid = jnp.broadcast_to(valid, per_frame.shape)
    return jnp.sum(jnp.where(valid, per_frame, 0.0)), jnp.sum(valid, dtype=jnp.int32)


def windows_valid(mask, n: int):
    """valid[t] = mask[t] & ... & mask[t + n - 1] for t in [0, T - n]. -> (max(T - n + 1, 0),)."""
    T = mask.shape[0]
    if T < n:
        return jnp.zeros((0,), bool)
    v = mask[: T - n + 1]
    for k in range(1, n):
        v = v & mask[k : T - n + 1 + k]
    return v


def check_shape(name, x, trailing):
    x = jnp.asarray(x, jnp.float32)
    if x.ndim != 1 + len(trailing) or any(t is not None and s != t for s, t in zip(x.shape[1:], trailing)):
        want = "(T, " + ", ".join("J" if t is None else str(t) for t in trailing) + ")"
        raise ValueError(f"{name}: expected shape {want}, found {tuple(x.shape)}")
    return x


def masked_mean(s, count):
    """sum / count, NaN where count == 0. Elementwise; numpy in -> numpy float64 out, jax in -> jax."""
    if isinstance(s, jax.Array) or isinstance(count, jax.Array):
        return jnp.where(count > 0, s / jnp.maximum(count, 1), jnp.nan)
    s, count = np.asarray(s, np.float64), np.asarray(count)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, s / np.maximum(count, 1), np.nan)


def as_bool(x):
    """Ground-truth contact as bool: bool kept, numbers > 0.5 are True."""
    x = jnp.asarray(x)
    return x if x.dtype == jnp.bool_ else x > 0.5
