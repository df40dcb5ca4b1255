"""Time ranges: 5-10 s training windows cut from a sequence (``crop_windows``) and contiguous runs
of frame times (``contiguous_runs``)."""

from __future__ import annotations

import numpy as np


def crop_windows(T: int, fps: float, rng: np.random.Generator, min_s: float = 5.0, max_s: float = 10.0) -> list:
    """Cut T frames into consecutive windows of random length in [min_s, max_s] s, covering all.

    Lengths are drawn uniformly; a remainder shorter than min_s joins the last window when that
    stays <= max_s, else the last window and the remainder are split into two halves (each >= min).
    A sequence shorter than max_s stays whole. -> [(start, stop), ...].
    """
    lo, hi = int(round(min_s * fps)), int(round(max_s * fps))
    if T <= hi:
        return [(0, T)]
    bounds = [0]
    while True:
        L = int(rng.integers(lo, hi + 1))
        if bounds[-1] + L >= T:
            break
        bounds.append(bounds[-1] + L)
    rem = T - bounds[-1]
    if rem < lo and len(bounds) > 1:
        prev = bounds[-1] - bounds[-2]
        if prev + rem <= hi:
            bounds.pop()
        else:
            bounds[-1] = bounds[-2] + (prev + rem) // 2
    bounds.append(T)
    return list(zip(bounds[:-1], bounds[1:]))


def contiguous_runs(times, fps: float, min_frames: int = 1) -> list:
    """Split sorted frame times (s) at gaps longer than 1.5 frame periods.

    -> [(start, stop), ...] index ranges of runs with at least ``min_frames`` frames."""
    t = np.asarray(times, np.float64)
    if len(t) == 0:
        return []
    cut = np.flatnonzero(np.diff(t) > 1.5 / float(fps)) + 1
    bounds = [0] + cut.tolist() + [len(t)]
    return [(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b - a >= min_frames]
