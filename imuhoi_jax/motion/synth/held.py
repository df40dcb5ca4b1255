"""Object primitives of the planner: the object at rest, picked up, moved while held and put down.

A held object's pose lives in the trunk frame (the spine3 joint): carried objects move with the
trunk, and a path between two poses that are within reach in that frame stays within reach (the
shoulders are fixed in it), whatever the posture does meanwhile. Poses are designed in the
heading frame (origin: stance centre at standing pelvis height) for a posture and converted with
the model trunk frame of that posture. Also the designed carry poses (one hand, two hands,
overhead)."""

from __future__ import annotations

import itertools
import math

import numpy as np

from imuhoi_jax.motion.synth_motion import bump, crouch_back, minjerk, rot_axis, slerp_R, trunk_rotations, upper_chain
from imuhoi_jax.motion.synth.shapes import half_width


class HeldObject:
    """Planner mix-in: the object channels (``A_*`` rest pose, ``B_*`` held pose, ``s``, ``lam``, ``off``)."""

    def fit_reach(self, Bp, BR, grasps, posture=(0.0, 0.0, 0.0), hi=0.85, lo=0.42):
        """Shift a held pose (carry frame) until every grasping wrist is within [lo, hi] arm lengths
        of its shoulder. grasps: [(hand, grasp name)]. -> Bp (3,)."""
        sh = self.shoulders_carry(*posture)
        a = self.dims.arm
        Bp = np.array(Bp, np.float64)
        for _ in range(20):
            moved = False
            for hand, g in grasps:
                w = Bp + BR @ self.spec.wrist_point(g)
                v = w - sh[hand]
                dist = np.linalg.norm(v)
                if dist > hi * a:
                    Bp -= v / dist * (dist - hi * a + 1e-3)
                    moved = True
                elif dist < lo * a:
                    Bp += v / max(dist, 1e-6) * (lo * a - dist + 1e-3)
                    moved = True
            if not moved:
                break
        return Bp


    def obj_rest(self, f0, center, yaw):
        tl = self.tl
        tl.set("A_pos", f0, [center])
        tl.set("A_R", f0, [rot_axis(1, yaw)])
        tl.set("s", f0, [0.0])
        self.obj_state = "rest"
        self.rest_pose = (np.asarray(center, np.float64), float(yaw))

    def trunk_model(self, crouch=0.0, pitch=0.0, twist=0.0):
        """Model trunk (spine3) frame in the heading frame for a posture. -> (position (3,), R (3, 3))."""
        key = (float(crouch), float(pitch), float(twist))
        hit = self._trunk_cache.get(key)
        if hit is not None:
            return hit
        d = self.dims
        R0, loc = trunk_rotations(0.0, pitch, twist, 0.0, crouch)
        root = np.array([0.0, -crouch * d.max_drop, -crouch_back(crouch, d)])
        _, G9, p9 = upper_chain(d.offsets, root, R0, loc)
        self._trunk_cache[key] = (p9, G9)
        return p9, G9

    def posture_at(self, f):
        tl = self.tl
        return float(tl.get("crouch", f)), float(tl.get("pitch", f)), float(tl.get("twist", f))

    def to_trunk(self, pos_h, R_h, posture):
        p9, G9 = self.trunk_model(*posture)
        return G9.T @ (np.asarray(pos_h) - p9), G9.T @ np.asarray(R_h)

    def from_trunk(self, pos_t, R_t, posture):
        p9, G9 = self.trunk_model(*posture)
        return p9 + G9 @ np.asarray(pos_t), G9 @ np.asarray(R_t)

    def _pivot(self):
        """Object-frame point the held object turns about on a path: the mean holding wrist point."""
        g = self.held_grasps()
        return np.mean([self.spec.wrist_point(n) for _, n in g], 0) if g else np.zeros(3)

    def _trunk_path(self, L0, L1, u, off=None, ease=minjerk, G9s=None):
        """Poses along a held path in the trunk frame: the pivot (the holding wrists) moves on a
        straight line (bowed by off), the object turns about it. The orientation is interpolated
        in the heading frame when the trunk's (model) rotations ``G9s`` (n, 3, 3) along the path
        are given (a box stays level while the trunk straightens). -> (centres (n, 3), R (n, 3, 3))."""
        m = ease(u)
        pv = self._pivot()
        a, b = L0[0] + L0[1] @ pv, L1[0] + L1[1] @ pv
        piv = a[None] + m[:, None] * (b - a)[None]
        if off is not None:
            piv = piv + bump(u)[:, None] * np.asarray(off)[None]
        n = len(u)
        if G9s is None:
            R = slerp_R(np.broadcast_to(L0[1], (n, 3, 3)), np.broadcast_to(L1[1], (n, 3, 3)), m)
        else:
            Rh = slerp_R(np.broadcast_to(G9s[0] @ L0[1], (n, 3, 3)), np.broadcast_to(G9s[-1] @ L1[1], (n, 3, 3)), m)
            R = np.swapaxes(G9s, -1, -2) @ Rh
        return piv - R @ pv, R

    def _trunk_rots(self, f_start, f_end, k):
        """Model trunk rotations at k evenly spaced frames of [f_start, f_end] (planned posture)."""
        fr = np.clip(np.linspace(f_start, f_end, k).round().astype(int), 0, self.tl.n - 1)
        ch = self.tl.ch
        c, p, tw = ch["crouch"][fr], ch["pitch"][fr], ch["twist"][fr]
        R0, loc = trunk_rotations(0 * c, p, tw, 0 * c, c)
        return R0 @ loc[:, 0] @ loc[:, 1] @ loc[:, 2]  # spine3's rotation (positions are not needed)

    def _write_trunk_path(self, f0, n, L0, L1, off=None, ease=minjerk):
        """Held pose path in the trunk frame from L0 to L1 over n frames, bowed by off (trunk frame)."""
        G9s = self._trunk_rots(f0 - 1, f0 + n - 1, n + 1)[1:]
        G9s = np.concatenate([self._trunk_rots(f0 - 1, f0 - 1, 1), G9s])
        pos, R = self._trunk_path(L0, L1, np.arange(0, n + 1) / n, off, ease, G9s)
        self.tl.set("B_pos", f0, pos[1:])
        self.tl.set("B_R", f0, R[1:])

    def obj_pick(self, f0, dur, B_pos, B_R, lift=0.05, lam=1.0):
        """Rest -> held over dur, ending at the heading-frame pose (B_pos, B_R) designed upright.
        lam = 0: a floor-level heading-frame pose (pushing), switched on at once."""
        tl = self.tl
        n = self.sec(dur)
        tl.set("lam", f0, [lam])
        self.obj_state = "held"
        if lam == 0:
            tl.set("B_pos", f0, [B_pos])
            tl.set("B_R", f0, [B_R])
            tl.ramp("s", f0, n, 1.0)
            self.B = self.Bh = (np.asarray(B_pos, np.float64), np.asarray(B_R, np.float64))
            return f0 + n
        B_pos = self.fit_reach(B_pos, B_R, self.held_grasps())
        LB = self.to_trunk(B_pos, B_R, self.posture_at(f0 + n))
        cen, oyaw = self.rest_pose
        post0 = self.posture_at(f0)
        LA = self.to_trunk(*self.local_of_rest(cen, oyaw, self.center, self.yaw, 1.0), post0)
        lift_t = self.trunk_model(*post0)[1].T @ np.array([0.0, lift, 0.0])
        self._write_trunk_path(f0, n, LA, LB, self.transition_offset(LA, LB, lift_t, f0, n))
        # switch from the rest pose to the trunk-carried pose within 0.2 s (they agree closely there)
        tl.ramp("s", f0, min(n, self.sec(0.2)), 1.0)
        self.B, self.Bh = LB, (np.asarray(B_pos, np.float64), np.asarray(B_R, np.float64))
        return f0 + n

    def obj_move_local(self, f0, dur, B_pos, B_R, ease=minjerk, extra_grasps=(), posture=(0.0, 0.0, 0.0),
                       bulge=None):
        """Held: move to a new heading-frame pose (designed for ``posture``) over dur, optionally
        bowing out by ``bulge`` (heading frame) half way, e.g. forward to pass in front of the face."""
        n = self.sec(dur)
        B_pos = self.fit_reach(B_pos, B_R, self.held_grasps() + list(extra_grasps), posture)
        LB = self.to_trunk(B_pos, B_R, posture)
        off = None if bulge is None else self.trunk_model(*posture)[1].T @ np.asarray(bulge)
        self._write_trunk_path(f0, n, self.B, LB, off, ease)
        self.B, self.Bh = LB, (np.asarray(B_pos, np.float64), np.asarray(B_R, np.float64))
        return f0 + n

    def transition_offset(self, LA, LB, lift_t, f0=None, n=None):
        """Trunk-frame detour (peaking half way) for a rest <-> held path: the lift, plus the smallest
        forward / outward / upward bow keeping every holding wrist 0.45-0.92 arm lengths from its
        shoulder (e.g. from a shelf above the shoulder down to the hip). -> (3,)."""
        d = self.dims
        grasps = self.held_grasps()
        if not grasps:
            return lift_t
        p9, G9 = self.trunk_model()
        sh_t = (self.shoulders_carry() - p9) @ G9  # shoulders in the trunk frame (posture-independent)
        u = np.linspace(0.0, 1.0, 15)
        G9s = self._trunk_rots(f0 - 1, f0 + n - 1, 15) if f0 is not None else None
        side = np.sign(sum(1.0 if h == 0 else -1.0 for h, _ in grasps))
        pos0, Rs = self._trunk_path(LA, LB, u, lift_t, G9s=G9s)
        k = np.array(list(itertools.product((0.0, 0.1, -0.1, 0.2, 0.3), (0.0, 0.1, 0.2), (0.0, 0.1, -0.1))))
        extra = np.stack([side * k[:, 1], k[:, 2], k[:, 0]], -1)  # (K, 3) lateral-out, up, forward
        worst = np.full(len(k), np.inf)
        for h, g in grasps:
            w = pos0 + Rs @ self.spec.wrist_point(g)  # (15, 3) without the extra bow
            wk = w[None] + bump(u)[None, :, None] * extra[:, None]
            dist = np.linalg.norm(wk - sh_t[h], axis=-1) / d.arm  # (K, 15)
            worst = np.minimum(worst, np.min(np.minimum(dist - 0.45, 0.92 - dist), -1))
        size = np.linalg.norm(k, axis=-1)
        ok = worst >= 0
        i = int(np.argmin(size + 100.0 * ~ok)) if ok.any() else int(np.argmax(worst))
        return lift_t + extra[i]

    def obj_place(self, f0, dur, center, yaw, lift=0.05):
        """Held -> rest at (center, yaw) over dur (the body's posture at the end decides the reach)."""
        tl = self.tl
        n = self.sec(dur)
        post1 = self.posture_at(f0 + n)
        LA = self.to_trunk(*self.local_of_rest(center, yaw, self.center, self.yaw, 1.0), post1)
        lift_t = self.trunk_model(*post1)[1].T @ np.array([0.0, lift, 0.0])
        self._write_trunk_path(f0, n, self.B, LA, self.transition_offset(self.B, LA, lift_t, f0, n))
        tl.set("A_pos", f0, [center])
        tl.set("A_R", f0, [rot_axis(1, yaw)])
        k = min(n, self.sec(0.2))
        tl.ramp("s", f0 + n - k, k, 0.0)
        self.obj_state = "rest"
        self.rest_pose = (np.asarray(center, np.float64), float(yaw))
        return f0 + n

    def local_of_rest(self, center, yaw, body_center, body_yaw, lam):
        """A rest pose expressed in the heading frame of a stance (for lam = 0: floor-level origin)."""
        y0 = self.dims.stand_height * lam
        R_h = rot_axis(1, body_yaw)
        o = np.array([body_center[0], y0, body_center[1]])
        return R_h.T @ (np.asarray(center) - o), R_h.T @ rot_axis(1, yaw)


    def carryfront_two_hand(self, side_grasps):
        """Two-hand carry in front: choose the local centre so both wrists sit comfortably."""
        spec, d = self.spec, self.dims
        wl = spec.wrist_point(side_grasps[0])
        wr = spec.wrist_point(side_grasps[1])
        half_d = max(abs(q.center[2]) + (q.size[2] / 2 if q.kind == "box" else q.size[0]) for q in spec.parts)
        best = None
        for y in np.linspace(-0.05, 0.4, 10):
            for z in np.linspace(half_d + 0.14, half_d + 0.4, 8):
                c = np.array([0.0, y, z])
                dl = np.linalg.norm(c + wl - self.sh_local[0]) / d.arm
                dr = np.linalg.norm(c + wr - self.sh_local[1]) / d.arm
                cost = (dl - 0.7) ** 2 + (dr - 0.7) ** 2 + 0.3 * (y - 0.05) ** 2 + 0.2 * (z - half_d - 0.14)
                cost += 100 * (max(dl, dr) > 0.86)
                if best is None or cost < best[0]:
                    best = (cost, c)
        return best[1]

    def carry_one(self, hand, grasp, kind):
        """One-hand carry pose: 'hang' (top grasp, object beside the leg) or 'front' (side grasp)."""
        spec, d = self.spec, self.dims
        sgn = 1.0 if hand == 0 else -1.0
        wp = spec.wrist_point(grasp)
        sh = self.sh_local[hand]
        if kind == "hang":
            w = np.array([sh[0] + sgn * 0.06, sh[1] - 0.93 * d.arm, 0.06])
            w[0] = sgn * max(abs(w[0]), self.dims.hip_width / 2 + 0.09 + half_width(spec))
            dd = w - sh
            lim = 0.93 * d.arm
            if np.linalg.norm(dd) > lim:
                dd[1] = -math.sqrt(max(lim**2 - dd[0] ** 2 - dd[2] ** 2, 0.01))
                w = sh + dd
        else:
            half_d = max(abs(q.center[2]) + (q.size[2] / 2 if q.kind == "box" else q.size[0]) for q in spec.parts)
            w = np.array([sgn * self.U(0.12, 0.22), sh[1] - self.U(0.35, 0.5), max(self.U(0.3, 0.4), half_d + 0.2)])
        return w - wp

    def overhead_pose(self, side_grasps):
        spec, d = self.spec, self.dims
        wl = spec.wrist_point(side_grasps[0])
        dx = max(0.0, abs(wl[0]) - abs(self.sh_local[0][0]))
        dz = 0.08
        up = math.sqrt(max((0.86 * d.arm) ** 2 - dx**2 - dz**2, 0.01))
        return np.array([0.0, self.sh_local[0][1] + up - wl[1], dz - wl[2]])
