"""Hand primitives of the planner: trunk posture ramps, reaching onto a grasp (with hovering),
releasing, and free-arm gestures to a world point."""

from __future__ import annotations

import math

import numpy as np

from imuhoi_jax.motion.synth_motion import minjerk, rot_axis


class Hands:
    """Planner mix-in: posture and hand channels (``crouch`` ... ``lean``, ``hand_*``)."""

    def posture(self, f0, dur, crouch=0.0, pitch=0.0, twist=0.0, lean=0.0):
        n = self.sec(dur)
        for name, v in (("crouch", crouch), ("pitch", pitch), ("twist", twist), ("lean", lean)):
            self.tl.ramp(name, f0, n, v)
        return f0 + n

    def hand_to_object(self, hand, f0, dur, grasp, hover_from=None, hover_to=0.0, contact=True):
        """Move hand (0 left, 1 right) onto an object grasp (hover_to = 0: contact at the end)."""
        spec = self.spec
        p, nrm = spec.grasp(grasp)
        tl = self.tl
        was_w = tl.get("hand_w", f0, hand)
        if was_w < 0.5:
            dur = max(dur, self.reach_time(hand, grasp, f0))
        n = self.sec(dur)
        hover_from = (0.15 if was_w < 0.5 else hover_to) if hover_from is None else hover_from
        u = minjerk(np.arange(1, n + 1) / n)
        hov = hover_from + u * (hover_to - hover_from)
        rel = spec.wrist_point(grasp)[None] + hov[:, None] * nrm[None]
        # keep the old grasp's rel while w is still ramping up from zero
        tl.set("hand_rel", f0, rel, index=hand)
        tl.set("hand_aim", f0, [-nrm], index=hand)
        tl.set("hand_use_world", f0, [False], index=hand)
        tl.ramp("hand_w", f0, n, 1.0, index=hand)
        c = np.zeros(n, bool)
        if contact and hover_to == 0.0:
            c[-1] = True
            self.held[hand] = grasp
        tl.set("hand_contact", f0, c, index=hand)
        return f0 + n

    def reach_time(self, hand, grasp, f0, speed=1.1):
        """A duration (s) for moving the hand between its free pose and a grasp at a moderate
        peak speed (~1.9 x ``speed`` m/s with the minimum-jerk profile), from the planned state."""
        tl = self.tl
        c, p = float(tl.get("crouch", f0)), float(tl.get("pitch", f0))
        sh = self.shoulders_carry(c, p)[hand]
        sgn = 1.0 if hand == 0 else -1.0
        free = sh + np.array([sgn * 0.05, -0.97 * self.dims.arm, 0.03])
        wp = self.spec.wrist_point(grasp)
        if self.obj_state == "rest":
            cen, oyaw = self.rest_pose
            tgt_w = cen + rot_axis(1, oyaw) @ wp
            o = np.array([self.center[0], self.dims.stand_height, self.center[1]])
            tgt = rot_axis(1, self.yaw).T @ (tgt_w - o)
        else:
            bp, bR = self.from_trunk(*self.B, (c, p, 0.0))
            tgt = bp + bR @ wp
        a, b = free - sh, tgt - sh
        ang = math.acos(np.clip(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-9), -1, 1))
        travel = ang * 0.5 * (np.linalg.norm(a) + np.linalg.norm(b)) + abs(np.linalg.norm(a) - np.linalg.norm(b))
        return 0.3 + travel / speed

    def hand_release(self, hand, f0, dur, hover=0.1):
        """Let go: the hand backs off along the grasp normal and returns to its free pose."""
        spec = self.spec
        tl = self.tl
        g = self.held[hand]
        if g is not None:
            dur = max(dur, self.reach_time(hand, g, f0))
        n = self.sec(dur)
        if g is not None:
            p, nrm = spec.grasp(g)
            u = minjerk(np.arange(1, n + 1) / n)
            rel0 = np.array(tl.get("hand_rel", max(f0 - 1, 0), hand))  # (a hovering hand starts off the surface)
            rel = rel0[None] + (hover * np.minimum(1.0, 2 * u))[:, None] * nrm[None]
            tl.set("hand_rel", f0, rel, index=hand)
        tl.set("hand_contact", f0, [False], index=hand)
        tl.ramp("hand_w", f0, n, 0.0, index=hand)
        self.held[hand] = None
        return f0 + n

    def hand_to_world(self, hand, f0, dur, point, hold):
        """A gesture: the hand goes to a world point, holds, and returns to its free pose."""
        tl = self.tl
        sh = self.sh_local[hand]
        loc = rot_axis(1, self.yaw).T @ (np.asarray(point) - np.array([self.center[0], self.dims.stand_height,
                                                                        self.center[1]]))  # fmt: skip
        a, b = np.array([0.0, -0.97 * self.dims.arm, 0.03]), loc - sh
        ang = math.acos(np.clip(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-9), -1, 1))
        dur = max(dur, 0.3 + ang * 0.5 * (np.linalg.norm(a) + np.linalg.norm(b)) / 1.1)
        n, h = self.sec(dur), self.sec(hold)
        tl.set("hand_world", f0, [point], index=hand)
        tl.set("hand_use_world", f0, [True], index=hand)
        tl.set("hand_aim", f0, [np.zeros(3)], index=hand)
        tl.ramp("hand_w", f0, n, 1.0, index=hand)
        tl.ramp("hand_w", f0 + n + h, n, 0.0, index=hand)
        return f0 + 2 * n + h
