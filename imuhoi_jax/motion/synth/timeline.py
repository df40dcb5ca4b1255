"""The planner's per-frame control channels (``Timeline``)."""

from __future__ import annotations

import numpy as np

from imuhoi_jax.motion.synth_motion import minjerk


class Timeline:
    """Per-frame control channels with "write and hold" semantics: writing values at [f0, f0 + n)
    also holds the last value to the end, so each channel keeps its state until rewritten."""

    def __init__(self, n: int):
        self.n = n
        eye = np.eye(3)
        z = lambda *s: np.zeros((n,) + s)
        self.ch = {
            "root_xz": z(2), "yaw": z(), "crouch": z(), "pitch": z(), "twist": z(), "lean": z(),
            "foot_pos": z(2, 3), "foot_yaw": z(2), "foot_pitch": z(2), "foot_contact": np.ones((n, 2), bool),
            "A_pos": z(3), "A_R": np.tile(eye, (n, 1, 1)), "B_pos": z(3), "B_R": np.tile(eye, (n, 1, 1)),
            "s": z(), "lam": np.ones(n), "off": z(3),
            "hand_w": z(2), "hand_rel": z(2, 3), "hand_aim": z(2, 3), "hand_world": z(2, 3),
            "hand_use_world": np.zeros((n, 2), bool), "hand_contact": np.zeros((n, 2), bool),
        }  # fmt: skip

    def set(self, name, f0, values, index=None):
        a = self.ch[name] if index is None else self.ch[name][:, index]
        f0 = int(f0)
        values = np.asarray(values)
        if f0 < 0:
            values = values[-f0:]
            f0 = 0
        if f0 >= self.n or len(values) == 0:
            return
        k = min(len(values), self.n - f0)
        if k > 0:
            a[f0 : f0 + k] = values[:k]
        if f0 + len(values) < self.n:
            a[f0 + len(values) :] = values[-1]

    def get(self, name, f, index=None):
        f = min(int(f), self.n - 1)
        a = self.ch[name][f]
        return a if index is None else a[index]

    def ramp(self, name, f0, n, target, index=None, ease=minjerk):
        """Ease a scalar/vector channel from its value at f0 to ``target`` over n frames, then hold."""
        n = max(int(n), 1)
        start = np.array(self.get(name, f0, index), np.float64)
        u = ease((np.arange(1, n + 1)) / n)
        u = u.reshape((n,) + (1,) * start.ndim)
        self.set(name, f0, start + u * (np.asarray(target, np.float64) - start), index)
