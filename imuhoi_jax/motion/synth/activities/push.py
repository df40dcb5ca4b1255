"""``push``: both hands on a large object's back face, sliding it along the floor while walking."""

from __future__ import annotations

import math

import numpy as np

from imuhoi_jax.motion.synth_motion import fwd, rot_axis
from imuhoi_jax.motion.synth.locomotion import hermite
from imuhoi_jax.motion.synth.shapes import yaw_of
from imuhoi_jax.motion.synth.activities.idle import maybe_idle_first

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from imuhoi_jax.motion.synth.planner import Planner


def act_push(P: Planner):
    maybe_idle_first(P)
    P.episodes.append([P.f, None, "push"])
    spec = P.spec
    yaw = P.facing_for("push")
    center, oyaw = P.rest_pose
    half_d = spec.size_hint
    tg = P.world_wrist_points(center, oyaw, [(0, "push_l"), (1, "push_r")])
    st, c, p, ok = P.search_stance(tg, center[[0, 2]], yaw, (half_d + 0.5, half_d + 0.8), crouch_max=0.5)
    P.feasible &= ok
    f = P.locomote_to(st, yaw)
    f0 = max(P.f, f - P.sec(0.3))
    f = max(f, P.posture(f0, P.U(0.6, 0.9), crouch=c, pitch=p))
    fa = P.hand_to_object(0, f - P.sec(0.3), P.U(0.5, 0.8), "push_l")
    fb = P.hand_to_object(1, f - P.sec(0.3) + P.sec(P.U(0, 0.15)), P.U(0.5, 0.8), "push_r")
    f = max(fa, fb) + P.sec(P.U(0.15, 0.4))
    Bp, BR = P.local_of_rest(center, oyaw, P.center, P.yaw, lam=0.0)
    f = P.obj_pick(f, 1.0 / P.fps, Bp, BR, lift=0.0, lam=0.0)
    dist = P.U(0.8, 2.5)
    turn = P.U(-0.5, 0.5)
    end_yaw = P.yaw + turn
    tgt = P.center + dist * np.array([math.sin(P.yaw + turn / 2), math.cos(P.yaw + turn / 2)])
    pts = hermite(P.center, P.yaw, tgt, end_yaw, dist)
    f = P.walk_path(pts, P.U(*P.cfg.push_speed), f)
    # the object comes to rest where the push left it
    R_h = rot_axis(1, P.yaw)
    o = np.array([P.center[0], 0.0, P.center[1]])
    rest_c = o + R_h @ Bp
    rest_yaw = P.yaw + yaw_of(BR)
    P.tl.set("A_pos", f, [rest_c])
    P.tl.set("A_R", f, [rot_axis(1, rest_yaw)])
    P.tl.set("s", f, [0.0])
    P.obj_state, P.rest_pose = "rest", (rest_c, rest_yaw)
    f += P.sec(P.U(0.1, 0.4))
    fe = max(P.hand_release(0, f, P.U(0.5, 0.8)), P.hand_release(1, f + P.sec(0.1), P.U(0.5, 0.8)))
    P.posture(f + P.sec(0.2), P.U(0.7, 1.0))
    P.f = fe
    if P.rng.random() < 0.6:
        P.f = P.step_to(P.center - fwd(P.yaw)[[0, 2]] * P.U(0.2, 0.4), P.yaw, P.f)
    P.f += P.sec(P.U(0.2, 0.8))
    P.episodes[-1][1] = P.f
