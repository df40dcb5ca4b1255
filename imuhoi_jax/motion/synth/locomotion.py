"""Locomotion primitives of the planner: footstep planning (planted stance feet, swing feet with
heel-off and heel strike), in-place re-stancing and turns, walking along Hermite paths."""

from __future__ import annotations

import math

import numpy as np

from imuhoi_jax.motion.synth_motion import J, fwd, left, minjerk, rot_axis, wrap


class Locomotion:
    """Planner mix-in: the feet and the root path. Writes ``root_xz``, ``yaw``, ``foot_*`` channels."""

    def _stance_foot(self, center, yaw, side):
        """(ankle target (3,), foot yaw) of foot ``side`` (0 left, 1 right) standing at ``center``."""
        sgn = 1.0 if side == 0 else -1.0
        c3 = np.array([center[0], 0.0, center[1]])
        p = c3 + left(yaw) * sgn * self.stance_w / 2 + fwd(yaw) * self.dims.ankle_fwd
        p[1] = self.dims.ankle_rest
        return p, yaw + sgn * self.toe_out

    def _stance_foot_v(self, cx, cz, yaw, side):
        """Vectorised _stance_foot over candidate centres cx, cz (K,). -> (ankle (K, 3), yaw)."""
        sgn = 1.0 if side == 0 else -1.0
        lf, fw = left(yaw), fwd(yaw)
        p = np.stack([cx, np.zeros_like(cx), cz], -1) + lf * sgn * self.stance_w / 2 + fw * self.dims.ankle_fwd
        p[:, 1] = self.dims.ankle_rest
        return p, yaw + sgn * self.toe_out


    def _foot_R(self, yaw, pitch):
        return rot_axis(1, yaw) @ rot_axis(0, pitch)

    def _swing(self, side, f0, n, p_to, yaw_to, roll=True):
        """Swing foot ``side`` from its current plant to a flat plant (ankle p_to, yaw_to), lifting at
        f0 and flat again at f0 + n. With ``roll`` (walking steps) the stance foot first rolls over
        the ball of the foot (heel-off, the ball joint stays put) and lands heel first, rolling
        down onto the sole (heel rocker); foot contact is labelled while the ball joint is planted."""
        d, tl, fps = self.dims, self.tl, self.fps
        o_ball = d.offsets[J["left_foot"] if side == 0 else J["right_foot"]]
        h_off = np.array([0.0, d.ball_rest - d.ankle_rest, -0.04 * d.height])  # heel point from ankle
        p_from, yaw_from = self.feet[side]
        dist = np.linalg.norm((p_to - p_from)[[0, 2]])
        k = min(1.0, dist / 0.55) if roll else 0.0
        yaw_to = yaw_from + wrap(yaw_to - yaw_from)
        # heel-off: rotate about the (fixed) ball joint during the last part of the stance
        th_off = k * self.U(0.45, 0.65)
        hd = int(round(min(0.22, 0.4 * n / fps) * fps)) if th_off > 0.05 else 0
        if hd > 0:
            # start from the foot's planned state (a short stance may still be rolling off the heel)
            a0 = np.array(tl.get("foot_pos", max(f0 - hd - 1, 0), side))
            th0 = float(tl.get("foot_pitch", max(f0 - hd - 1, 0), side))
            ball = a0 + self._foot_R(yaw_from, th0) @ o_ball
            u = (np.arange(1, hd + 1) / hd) ** 2
            th = th0 + (th_off - th0) * u
            Rf = self._foot_R(np.full(hd, yaw_from), th)
            ank = ball - np.einsum("tij,j->ti", Rf, o_ball)
            tl.set("foot_pos", f0 - hd, ank, index=side)
            tl.set("foot_pitch", f0 - hd, th, index=side)
            start_p, start_th = ank[-1], th_off
        else:
            start_p, start_th = p_from, 0.0
        # heel strike with the toes up, then the heel rocker (rotation about the heel point)
        th_s = -k * self.U(0.15, 0.3)
        hr = self.sec(0.1) if k > 0.2 else 0
        heel = p_to + self._foot_R(yaw_to, 0.0) @ h_off
        strike_p = heel - self._foot_R(yaw_to, th_s) @ h_off
        ns = max(n, 2)  # the heel rocker follows the swing (the stance begins at heel strike)
        u = np.arange(1, ns + 1) / ns
        m = u * u * (3 - 2 * u)  # smoothstep: a lower peak foot speed than minimum jerk
        pos = start_p + m[:, None] * (strike_p - start_p)
        th = start_th + minjerk(np.minimum(1.0, 1.6 * u)) * (th_s - start_th)
        yw = yaw_from + m * (yaw_to - yaw_from)
        lift = self.U(0.05, 0.08) * min(1.0, 0.3 + dist / 0.4)
        pos[:, 1] += lift * np.sin(np.pi * u)
        Rf = self._foot_R(yw, th)
        low = d.ball_rest + 0.004 * np.sin(np.pi * u)
        pos[:, 1] = np.maximum(pos[:, 1], low - np.einsum("tij,j->ti", Rf, o_ball)[:, 1])
        pos[:, 1] = np.maximum(pos[:, 1], low - np.einsum("tij,j->ti", Rf, h_off)[:, 1])
        if hr > 0:
            u2 = np.arange(1, hr + 1) / hr
            th2 = th_s * (1 - minjerk(u2))
            ank2 = heel - np.einsum("tij,j->ti", self._foot_R(np.full(hr, yaw_to), th2), h_off)
            pos = np.concatenate([pos, ank2])
            th = np.concatenate([th, th2])
            yw = np.concatenate([yw, np.full(hr, yaw_to)])
        tl.set("foot_pos", f0, pos, index=side)
        tl.set("foot_yaw", f0, yw, index=side)
        tl.set("foot_pitch", f0, th, index=side)
        fc = np.zeros(len(pos), bool)
        fc[-1] = True
        tl.set("foot_contact", f0, fc, index=side)
        self.feet[side] = (p_to.copy(), yaw_to)

    def step_to(self, center, yaw, f0=None):
        """Re-stance with 2 (or 4 for big turns) short steps; the root eases to the new stance. -> end frame."""
        f0 = self.f if f0 is None else f0
        dyaw = wrap(yaw - self.yaw)
        n_steps = 2 if abs(dyaw) < 0.8 else 4
        step_dt, sw_dt = self.U(0.38, 0.5), self.U(0.3, 0.36)
        ds, sw = self.sec(step_dt), self.sec(sw_dt)
        # first foot: the one on the turning side, or the one leading the move
        move = np.array(center) - self.center
        lat = np.dot(np.array([left(self.yaw)[0], left(self.yaw)[2]]), move)
        first = 0 if (dyaw > 0.05 or (abs(dyaw) <= 0.05 and lat >= 0)) else 1
        yaw0, c0 = self.yaw, self.center.copy()
        for k in range(n_steps):
            side = first if k % 2 == 0 else 1 - first
            frac = (k // 2 + 1) / (n_steps // 2)
            ck = c0 + frac * (np.array(center) - c0)
            yk = yaw0 + frac * dyaw
            p, fy = self._stance_foot(ck, yk, side)
            self._swing(side, f0 + k * ds, sw, p, fy, roll=False)
        n = (n_steps - 1) * ds + sw
        u = minjerk(np.arange(1, n + 1) / n)
        self.tl.set("root_xz", f0, c0 + u[:, None] * (np.array(center) - c0))
        self.tl.set("yaw", f0, yaw0 + u * dyaw)
        self.center, self.yaw = np.array(center, np.float64), yaw0 + dyaw
        return f0 + n

    def walk_path(self, pts, speed, f0=None):
        """Walk along a dense polyline pts (M, 2) at peak speed ``speed``, footstep-planned. -> end frame."""
        f0 = self.f if f0 is None else f0
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        L = float(np.sum(seg))
        if L < 1e-3:
            return f0
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        ta = min(self.U(0.5, 0.9), 0.5 * L / speed + 0.3)
        D = L / speed + ta
        n = self.sec(D)
        t = np.arange(1, n + 1) / self.fps
        # speed profile: minimum-jerk ramps of length ta at both ends, plateau between
        v = speed * np.minimum(minjerk(t / ta), minjerk((D - t) / ta))
        s = np.cumsum(v) / self.fps
        s = s * (L / s[-1])
        xz = np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], -1)
        tang = np.diff(pts, axis=0)
        tang_yaw = np.unwrap(np.arctan2(tang[:, 0], tang[:, 1]))
        seg_idx = np.clip(np.searchsorted(cum, s) - 1, 0, len(tang_yaw) - 1)
        yaw = tang_yaw[seg_idx]
        yaw = self.yaw + wrap(yaw[0] - self.yaw) + (yaw - yaw[0])
        # light smoothing of the heading (polyline corners)
        k = max(1, self.sec(0.15))
        yaw = np.convolve(np.pad(yaw, k, mode="edge"), np.ones(2 * k + 1) / (2 * k + 1), "valid")
        tl = self.tl
        y0 = self.yaw
        tl.set("root_xz", f0, xz)
        tl.set("yaw", f0, yaw)
        # footsteps: step length ~ H (0.2 + 0.15 v)
        step_len = self.dims.height * (0.18 + 0.13 * speed)
        ds = max(self.sec(step_len / speed), self.sec(0.42))
        sw = int(round(ds * self.U(0.76, 0.84)))
        turn = wrap(yaw[-1] - y0)
        side = 0 if turn > 0.2 else (1 if turn < -0.2 else int(self.rng.integers(2)))
        k = 0
        done = [False, False]
        half = ds // 2
        while not all(done):
            lift = f0 + k * ds
            land = lift + sw
            ref = land + half - f0 - 1
            if ref >= n - 1:
                done[side] = True
            ref = min(ref, n - 1)
            p, fy = self._stance_foot(xz[ref], yaw[ref], side)
            self._swing(side, lift, sw, p, fy)
            side = 1 - side
            k += 1
            if k > 400:
                break
        end = f0 + (k - 1) * ds + sw
        self.center, self.yaw = xz[-1].copy(), float(yaw[-1])
        return max(end, f0 + n)

    def locomote_to(self, center, yaw, speed=None, f0=None):
        """Walk / step / turn to a stance (center (2,), yaw). -> end frame."""
        f0 = self.f if f0 is None else f0
        center = np.asarray(center, np.float64)
        d = np.linalg.norm(center - self.center)
        dyaw = wrap(yaw - self.yaw)
        if d < 0.03 and abs(dyaw) < 0.08:
            return f0
        if d < 0.7:
            return self.step_to(center, self.yaw + dyaw, f0)
        speed = self.U(*self.cfg.walk_speed) if speed is None else speed
        speed = min(speed, 0.45 + 0.5 * d)
        theta = math.atan2(center[0] - self.center[0], center[1] - self.center[1])
        f = f0
        if abs(wrap(theta - self.yaw)) > 0.9:  # turn in place first, keep a little for the curve
            f = self.step_to(self.center, theta - 0.25 * np.sign(wrap(theta - self.yaw)), f)
        end_yaw = theta + np.clip(wrap(yaw - theta), -0.7, 0.7)
        pts = hermite(self.center, self.yaw, center, end_yaw, d)
        f = self.walk_path(pts, speed, f)
        if abs(wrap(yaw - self.yaw)) > 0.08:
            f = self.step_to(self.center, yaw, f)
        return f



def hermite(p0, yaw0, p1, yaw1, scale, m=64):
    """Cubic Hermite curve from (p0, heading yaw0) to (p1, heading yaw1). -> (m, 2)."""
    u = np.linspace(0, 1, m)[:, None]
    t0 = scale * np.array([math.sin(yaw0), math.cos(yaw0)])
    t1 = scale * np.array([math.sin(yaw1), math.cos(yaw1)])
    h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
    h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
    return h00 * p0 + h10 * t0 + h01 * p1 + h11 * t1
