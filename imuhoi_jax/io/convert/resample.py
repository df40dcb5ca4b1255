"""Frame-rate conversion of a recording (``Resampler``): decimation for integer ratios, else linear /
normalised-quaternion interpolation, anti-aliased for sensor signals."""

from __future__ import annotations

import math

import numpy as np

from imuhoi_jax.io.convert.axes import matrix_to_quat_np, quat_to_matrix_np


class Resampler:
    """Maps a stream of ``n_src`` frames at ``src_fps`` to ``dst_fps``.

    Integer ratio src/dst = k (60 -> 30: k = 2): decimation, frames 0, k, 2k, ... Otherwise output
    frame i sits at time i / dst_fps (for times within the source span) and is interpolated
    linearly between its two source neighbours (rotations: normalised quaternion lerp on the
    shorter arc, which equals slerp to far below mocap noise for per-frame rotations).
    """

    def __init__(self, n_src: int, src_fps: float, dst_fps: float):
        if not (src_fps > 0 and dst_fps > 0):
            raise ValueError(f"frame rates must be > 0, got source {src_fps}, output {dst_fps}")
        if n_src < 1:
            raise ValueError("cannot resample an empty stream")
        self.n_src, self.src_fps, self.dst_fps = int(n_src), float(src_fps), float(dst_fps)
        ratio = self.src_fps / self.dst_fps
        k = int(round(ratio))
        if k >= 1 and abs(ratio - k) < 1e-6:
            self.step = k
            self.i0 = np.arange(0, self.n_src, k)
            self.i1 = self.i0
            self.w = np.zeros(len(self.i0))
        else:
            self.step = None
            n_dst = int(math.floor((self.n_src - 1) * self.dst_fps / self.src_fps + 1e-9)) + 1
            f = np.arange(n_dst) * (self.src_fps / self.dst_fps)
            self.i0 = np.minimum(np.floor(f + 1e-9).astype(np.int64), self.n_src - 1)
            self.i1 = np.minimum(self.i0 + 1, self.n_src - 1)
            self.w = np.clip(f - self.i0, 0.0, 1.0)

    @property
    def n_dst(self) -> int:
        return len(self.i0)

    @property
    def source_index(self) -> np.ndarray:
        """Nearest source frame of every output frame, (n_dst,)."""
        return np.where(self.w < 0.5, self.i0, self.i1)

    def _check(self, x, what):
        x = np.asarray(x, np.float64)
        if x.shape[0] != self.n_src:
            raise ValueError(f"{what} has {x.shape[0]} frames, expected {self.n_src}")
        return x

    def positions(self, x, what="array"):
        """x: (n_src, ...) -> (n_dst, ...) float64, linear interpolation."""
        x = self._check(x, what)
        if self.step is not None:
            return x[self.i0]
        w = self.w.reshape((-1,) + (1,) * (x.ndim - 1))
        return x[self.i0] * (1.0 - w) + x[self.i1] * w

    def rotations(self, R, what="rotations"):
        """R: (n_src, ..., 3, 3) -> (n_dst, ..., 3, 3) float64."""
        R = self._check(R, what)
        if self.step is not None:
            return R[self.i0]
        q = matrix_to_quat_np(R)
        q0, q1 = q[self.i0], q[self.i1]
        q1 = np.where(np.sum(q0 * q1, -1, keepdims=True) < 0, -q1, q1)
        w = self.w.reshape((-1,) + (1,) * (q.ndim - 1))
        return quat_to_matrix_np(q0 * (1.0 - w) + q1 * w)

    def signal(self, x, what="signal"):
        """A sampled sensor signal (e.g. real acceleration): anti-alias low-pass, then resample.

        Decimation by k > 1 first applies a triangular kernel of width 2k - 1 (k = 2: [1, 2, 1] / 4,
        edges replicated); other ratios interpolate linearly.
        """
        x = self._check(x, what)
        if self.step is not None and self.step > 1:
            k = self.step
            ker = np.concatenate([np.arange(1, k + 1), np.arange(k - 1, 0, -1)]).astype(np.float64)
            ker /= ker.sum()
            pad = np.concatenate([np.repeat(x[:1], k - 1, 0), x, np.repeat(x[-1:], k - 1, 0)], 0)
            y = sum(ker[i] * pad[i:i + self.n_src] for i in range(len(ker)))
            return y[self.i0]
        return self.positions(x, what)
