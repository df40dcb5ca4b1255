"""Carrying: ``carry_one_hand``, ``carry_two_hand`` and ``hand_transfer`` (pick up with one hand,
bimanual hand-over to the other, carry on)."""

from __future__ import annotations

from imuhoi_jax.motion.synth_motion import rot_axis
from imuhoi_jax.motion.synth.activities.grasp import carry_walk, front_two_hand, hover_then_grasp, pick_one, pick_two
from imuhoi_jax.motion.synth.activities.idle import maybe_idle_first

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from imuhoi_jax.motion.synth.planner import Planner


def act_carry_one_hand(P: Planner):
    maybe_idle_first(P)
    P.episodes.append([P.f, None, "carry_one_hand"])
    hand = int(P.rng.integers(2))
    pick_one(P, hand)
    carry_walk(P)
    P.f = P.put_down([hand])
    P.f += P.sec(P.U(0.2, 0.8))
    P.episodes[-1][1] = P.f


def act_carry_two_hand(P: Planner):
    maybe_idle_first(P)
    P.episodes.append([P.f, None, "carry_two_hand"])
    pick_two(P)
    carry_walk(P)
    P.f = P.put_down([0, 1])
    P.f += P.sec(P.U(0.2, 0.8))
    P.episodes[-1][1] = P.f


def act_hand_transfer(P: Planner):
    maybe_idle_first(P)
    P.episodes.append([P.f, None, "hand_transfer"])
    first = 0 if P.rng.random() < 0.7 else 1
    yaw = P.facing_for("side")
    gl, gr = P.side_grasps_for(yaw)
    grasps = (gl, gr)
    lat = (-0.25, -0.05) if first == 0 else (0.05, 0.25)
    f, _ = P.approach([(first, grasps[first])], yaw, lat=lat)
    f = hover_then_grasp(P, first, grasps[first], f - P.sec(0.3))
    f += P.sec(P.U(0.1, 0.3))
    BR = rot_axis(1, P.rest_pose[1] - P.yaw)
    Bp = P.carry_one(first, grasps[first], "front")
    Bp = Bp + P.spec.wrist_point(grasps[first]) - BR @ P.spec.wrist_point(grasps[first])
    dur = P.U(0.9, 1.3)
    P.posture(f, dur)
    f = P.obj_pick(f, dur, Bp, BR)
    P.f = f
    if P.rng.random() < 0.5:
        carry_walk(P)
    # bring it to the middle, the other hand takes it, the first lets go
    f = P.obj_move_local(P.f, P.U(0.6, 1.0), front_two_hand(P, grasps, BR), BR)
    other = 1 - first
    f = P.hand_to_object(other, f - P.sec(0.3), P.U(0.5, 0.8), grasps[other])
    f += P.sec(P.U(0.3, 1.2))  # bimanual hold
    f = P.hand_release(first, f, P.U(0.5, 0.8))
    Bp2 = P.carry_one(other, grasps[other], "front")
    Bp2 = Bp2 + P.spec.wrist_point(grasps[other]) - BR @ P.spec.wrist_point(grasps[other])
    P.f = P.obj_move_local(f - P.sec(0.4), P.U(0.7, 1.0), Bp2, BR)
    carry_walk(P)
    P.f = P.put_down([other])
    P.f += P.sec(P.U(0.2, 0.8))
    P.episodes[-1][1] = P.f
