"""Placement primitives of the planner: where the object starts and is put down (floor, table,
shelf), which way the body faces it, and where to stand to reach it (a grid search over
stand-off, lateral shift, crouch and trunk pitch)."""

from __future__ import annotations

import math

import numpy as np

from imuhoi_jax.motion import objects
from imuhoi_jax.motion.synth_motion import angle_of, crouch_back, fwd, left, rot_axis, trunk_rotations, upper_chain, wrap
from imuhoi_jax.motion.synth.config import LEG_LIMITS_SEARCH, SUPPORTS
from imuhoi_jax.motion.synth.shapes import yaw_of
from imuhoi_jax.motion.synth.legs import pelvis_height, solve_legs


class Placement:
    """Planner mix-in: object placement and reach planning."""

    def search_stance(self, targets, anchor, yaw, f_range, lat_range=(0.0, 0.0), crouch_max=1.0):
        """Choose where to stand and how to bend so wrist targets are comfortably reachable.

        targets: list of (hand, world point (3,)); anchor (2,): the object's xz; yaw: facing.
        Grid search over stand-off f, lateral shift, crouch and trunk pitch; cost = effort + reach
        comfort. -> (center (2,), crouch, pitch, feasible).
        """
        d = self.dims
        fs = np.linspace(*f_range, 5)
        lats = np.unique(np.linspace(*lat_range, 3))
        cs = np.linspace(0.0, crouch_max, 7)
        ps = np.linspace(0.0, 2.2, 9)
        F, Lt, C, Pp = np.meshgrid(fs, lats, cs, ps, indexing="ij")
        F, Lt, C, Pp = F.ravel(), Lt.ravel(), C.ravel(), Pp.ravel()
        fw, lf = fwd(yaw), left(yaw)
        cx = anchor[0] - fw[0] * F + lf[0] * Lt
        cz = anchor[1] - fw[2] * F + lf[2] * Lt
        back = crouch_back(C, d)
        root = np.stack([cx - fw[0] * back, d.stand_height - C * d.max_drop, cz - fw[2] * back], -1)
        R0, loc = trunk_rotations(np.full_like(C, yaw), Pp, 0 * C, 0 * C, C)
        # feet stay on the stance around the (un-shifted) centre; legs must stay in range
        feet = np.stack([self._stance_foot_v(cx, cz, yaw, side)[0] for side in (0, 1)], 1)
        fyaw = np.stack([np.full_like(C, yaw + sgn * self.toe_out) for sgn in (1.0, -1.0)], 1)
        root[:, 1] = pelvis_height(d, root[:, 0], root[:, 2], R0, root[:, 1], feet)
        legs = solve_legs(d, root, R0, feet, fyaw, np.zeros_like(fyaw))
        sh, _, _ = upper_chain(d.offsets, root, R0, loc)
        cost = 1.2 * C**2 + 0.8 * (Pp / 2.2) ** 2 + 0.1 * (F - fs[0])
        over = 0.0
        for j, lim in LEG_LIMITS_SEARCH.items():
            over = over + np.maximum(np.degrees(angle_of(legs[j])) - lim, 0.0)
        cost += 100.0 * (over > 0) + over
        ok = np.ones_like(C, bool)
        for hand, tgt in targets:
            dist = np.linalg.norm(sh[:, hand] - tgt, axis=-1) / d.arm
            ok &= (dist < 0.9) & (dist > 0.4)
            cost += 2.0 * (dist - 0.72) ** 2 + 10.0 * np.maximum(dist - 0.9, 0) + 10.0 * np.maximum(0.4 - dist, 0)
        cost = cost + np.where(ok, 0.0, 100.0)
        i = int(np.argmin(cost))
        self._last_search = dict(C=C, Pp=Pp, F=F, over=over, sh=sh, root=root, cost=cost, ok=ok)
        return np.array([cx[i], cz[i]]), float(C[i]), float(Pp[i]), bool(ok[i])

    def world_wrist_points(self, center, yaw, grasps):
        R = rot_axis(1, yaw)
        return [(h, center + R @ self.spec.wrist_point(g)) for h, g in grasps]

    def approach(self, grasps, yaw, f_extra=(0.0, 0.35), lat=(0.0, 0.0), lead=0.35):
        """Walk to a stance from which ``grasps`` [(hand, grasp)] on the resting object are reachable,
        bending into the reach posture on arrival. -> (frame at which the posture is reached, (c, p))."""
        center, oyaw = self.rest_pose
        sup_floor = center[1] - self.spec.bottom < 0.05
        fmin = self.spec.size_hint + (0.22 if sup_floor else 0.12)
        tg = self.world_wrist_points(center, oyaw, grasps)
        st, c, p, ok = self.search_stance(tg, center[[0, 2]], yaw, (fmin, fmin + f_extra[1]), lat)
        self.feasible &= ok
        f = self.locomote_to(st, yaw)
        f_post = max(self.f, f - self.sec(lead))
        end = self.posture(f_post, self.U(0.6, 1.0), crouch=c, pitch=p)
        return max(end, f), (c, p)


    def place_object_initially(self, activity):
        spec, rng = self.spec, self.rng
        cat = spec.category
        sup_p = {"small": (0.3, 0.45, 0.25), "medium": (0.55, 0.45, 0.0), "large": (1.0, 0.0, 0.0),
                 "tool": (0.0, 1.0, 0.0)}[cat]  # fmt: skip
        support = str(rng.choice(SUPPORTS, p=sup_p))
        if support == "floor" and activity in ("hand_transfer", "carry_two_hand", "lift_overhead") and not self._floor_ok(
            ("side_l", "side_r")
        ):
            support = "table"
        dist = self.U(*self.cfg.object_distance)
        ang = self.yaw + self.U(-1.2, 1.2)
        xz = self.center + dist * np.array([math.sin(ang), math.cos(ang)])
        oyaw = self._object_yaw_for(activity, ang)
        self.obj_rest(0, self._rest_center(xz, support), oyaw)

    def _floor_ok(self, grasps, min_wrist=0.2):
        """Can these grasps be reached with the object on the floor (wrist >= min_wrist m high)?"""
        return all(self.spec.bottom + self.spec.wrist_point(g)[1] >= min_wrist for g in grasps)

    def _support_height(self, support):
        if support == "floor":
            return 0.0
        if support == "table":
            return self.U(*self.cfg.table_height)
        # a shelf low enough that the object's top is within reach of this body's shoulder
        sh_y = self.dims.stand_height + self.sh_local[0][1]
        cap = sh_y + 0.8 * self.dims.arm - 2 * self.spec.bottom - objects.WRIST_STANDOFF
        lo, hi = self.cfg.shelf_height
        if cap < lo:
            return self.U(*self.cfg.table_height)
        return self.U(lo, min(hi, cap))

    def _rest_center(self, xz, support):
        return np.array([xz[0], self._support_height(support) + self.spec.bottom, xz[1]])

    def _object_yaw_for(self, activity, approach_dir):
        """Rest yaw so the faces the activity needs look roughly towards where the body comes from."""
        cat = self.spec.category
        if cat == "tool":  # shaft across the approach, handle on the right hand's side
            return approach_dir + np.pi / 2 + self.U(-0.3, 0.3)
        if cat == "large":  # the back face (-Z) towards the approach
            return approach_dir + self.U(-0.5, 0.5)
        return approach_dir + self.U(-0.6, 0.6) + (np.pi if self.rng.random() < 0.5 else 0.0)

    def facing_for(self, grasp_kind):
        """The body yaw for approaching the resting object, given which faces are grasped."""
        center, oyaw = self.rest_pose
        toward = math.atan2(center[0] - self.center[0], center[2] - self.center[1])
        if grasp_kind in ("push", "side"):
            cands = [oyaw] if grasp_kind == "push" else [oyaw, oyaw + np.pi]
            yaw = min(cands, key=lambda y: abs(wrap(y - toward)))
        elif grasp_kind == "tool":
            yaw = oyaw - np.pi / 2
        else:
            yaw = toward + self.U(-0.3, 0.3)
        return self.yaw + wrap(yaw - self.yaw)

    def side_grasps_for(self, body_yaw):
        """(left-hand grasp, right-hand grasp) for a two-hand side hold, given the body yaw."""
        _, oyaw = self.rest_pose
        ox = rot_axis(1, oyaw)[:, 0]
        return ("side_l", "side_r") if np.dot(ox, left(body_yaw)) > 0 else ("side_r", "side_l")

    def new_rest_spot(self, dist_range=(1.0, 2.8), supports=None):
        """A new place for the object: (center (3,), support name), 1-3 m away."""
        cat = self.spec.category
        if supports is None:
            supports = {"small": SUPPORTS, "medium": ("floor", "table"), "large": ("floor",),
                        "tool": ("table",)}[cat]  # fmt: skip
        support = str(self.rng.choice(supports))
        dist = self.U(*dist_range)
        ang = self.yaw + self.U(-2.2, 2.2)
        xz = self.center + dist * np.array([math.sin(ang), math.cos(ang)])
        return self._rest_center(xz, support), support

    def put_down(self, hands, f=None):
        """Carry the held object to a new spot (or put it down here) and release it."""
        f = self.f if f is None else f
        rng = self.rng
        here = rng.random() < 0.3
        if here:
            xz = self.center + fwd(self.yaw)[[0, 2]] * (self.spec.size_hint + 0.5)
            sup = {"large": "floor", "tool": "table"}.get(self.spec.category) or str(rng.choice(["floor", "table"]))
            center = self._rest_center(xz, sup)
        else:
            center, sup = self.new_rest_spot()
        if sup == "floor" and not self._floor_ok([g for g in self.held if g is not None]):
            center = self._rest_center(center[[0, 2]], "table")
        # keep the object's yaw relative to the body (held pose), body faces the spot
        toward = math.atan2(center[0] - self.center[0], center[2] - self.center[1])
        body_yaw = self.yaw + wrap(toward + self.U(-0.3, 0.3) - self.yaw)
        oyaw = body_yaw + yaw_of(self.Bh[1])
        grasps = [(h, self.held[h]) for h in (0, 1) if self.held[h] is not None]
        sup_floor = center[1] - self.spec.bottom < 0.05
        fmin = self.spec.size_hint + (0.22 if sup_floor else 0.12)
        tg = self.world_wrist_points(center, oyaw, grasps)
        st, c, p, ok = self.search_stance(tg, center[[0, 2]], body_yaw, (fmin, fmin + 0.3))
        self.feasible &= ok
        self.f = f
        f = self.locomote_to(st, body_yaw)
        dur = self.U(0.9, 1.4)
        f0 = max(self.f, f - self.sec(0.2))
        self.posture(f0, dur, crouch=c, pitch=p)
        f = self.obj_place(f0, dur, center, oyaw, lift=0.04 if sup_floor else 0.08)
        f += self.sec(self.U(0.1, 0.35))
        fe = f
        for h, _ in grasps:
            fe = max(fe, self.hand_release(h, f + self.sec(self.U(0, 0.15)), self.U(0.5, 0.8)))
        self.posture(f + self.sec(0.2), self.U(0.7, 1.0))
        return fe
