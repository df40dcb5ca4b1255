"""Shared pieces of the object activities: reaching and picking the object up with one hand or
two, holding it while standing or walking, and the ready pose of a tool."""

from __future__ import annotations

import math

import numpy as np

from imuhoi_jax.motion.synth_motion import ortho_frame, rot_axis

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from imuhoi_jax.motion.synth.planner import Planner


def hover_then_grasp(P: Planner, hand, grasp, f):
    """Optionally a near miss first (hover close without touching), then the grasp. -> frame in contact."""
    if P.rng.random() < P.cfg.near_miss_prob:
        hov = P.U(0.06, 0.18)
        f = P.hand_to_object(hand, f, P.U(0.5, 0.8), grasp, hover_from=hov + 0.1, hover_to=hov, contact=False)
        f += P.sec(P.U(0.2, 0.9))
        return P.hand_to_object(hand, f, P.U(0.3, 0.5), grasp, hover_from=hov, hover_to=0.0)
    return P.hand_to_object(hand, f, P.U(0.5, 0.85), grasp)


def pick_one(P: Planner, hand):
    """Approach and pick the object with one hand. -> the grasp used."""
    spec = P.spec
    top_ok = spec.category != "tool"
    on_floor = P.rest_pose[0][1] - spec.bottom < 0.05
    kind = "top" if (top_ok and (P.rng.random() < 0.5 or (on_floor and spec.category == "small"))) else "side"
    if spec.category == "tool":
        kind = "tool"
    yaw = P.facing_for(kind)
    if kind == "side":
        gl, gr = P.side_grasps_for(yaw)
        grasp = gl if hand == 0 else gr
    elif kind == "tool":
        grasp = "handle"
    else:
        grasp = "top"
    lat = (-0.25, -0.05) if hand == 0 else (0.05, 0.25)
    f, _ = P.approach([(hand, grasp)], yaw, lat=lat)
    f = hover_then_grasp(P, hand, grasp, f - P.sec(0.3))
    f += P.sec(P.U(0.1, 0.35))
    rel = rot_axis(1, P.rest_pose[1] - P.yaw)
    if kind == "tool":
        Bp, BR = tool_ready(P)
    else:
        carry = "hang" if (kind == "top" and P.rng.random() < 0.6) else "front"
        if kind == "side":
            carry = "front"
        BR = rel
        Bp = P.carry_one(hand, grasp, carry)
        Bp = Bp + P.spec.wrist_point(grasp) - BR @ P.spec.wrist_point(grasp)
    dur = P.U(0.9, 1.4)
    P.posture(f, dur)
    P.f = P.obj_pick(f, dur, Bp, BR)
    return grasp


def pick_two(P: Planner):
    """Approach and pick the object with both hands on its sides, to a front carry."""
    yaw = P.facing_for("side")
    gl, gr = P.side_grasps_for(yaw)
    f, _ = P.approach([(0, gl), (1, gr)], yaw)
    f0 = f - P.sec(0.35)
    fa = P.hand_to_object(0, f0, P.U(0.6, 0.9), gl)
    fb = P.hand_to_object(1, f0 + P.sec(P.U(0, 0.2)), P.U(0.6, 0.9), gr)
    f = max(fa, fb) + P.sec(P.U(0.1, 0.35))
    BR = rot_axis(1, P.rest_pose[1] - P.yaw)
    Bp = front_two_hand(P, (gl, gr), BR)
    dur = P.U(1.0, 1.5)
    P.posture(f, dur)
    P.f = P.obj_pick(f, dur, Bp, BR)
    return gl, gr


def front_two_hand(P: Planner, grasps, BR):
    """Front two-hand carry centre for an object held with rotation BR (heading frame)."""
    spec = P.spec
    wl, wr = BR @ spec.wrist_point(grasps[0]), BR @ spec.wrist_point(grasps[1])
    base = P.carryfront_two_hand(("side_l", "side_r"))
    # carryfront_two_hand assumes BR = I; correct for the (0 or pi) yaw of the held object
    return base + (spec.wrist_point("side_l") - wl + spec.wrist_point("side_r") - wr) / 2


def carry_walk(P: Planner):
    """Hold the object: stand still with it, and usually walk somewhere with it."""
    P.f += P.sec(P.U(0.2, 1.5))
    if P.rng.random() < 0.85:
        dist = P.U(1.0, 3.5)
        ang = P.yaw + P.U(-1.5, 1.5)
        tgt = P.center + dist * np.array([math.sin(ang), math.cos(ang)])
        P.f = P.locomote_to(tgt, ang + P.U(-0.5, 0.5), speed=P.U(0.6, 1.2))
    P.f += P.sec(P.U(0.3, 1.5))



def tool_pose(P: Planner, phi, elev, radius, y_rel, centre_x=-0.05, two=True, twist=0.0):
    """Tool pose (heading frame) with the handle wrist on an arc: angle phi (0 ahead, + to the
    left), shaft elevation elev. -> (B_pos, B_R)."""
    spec = P.spec
    sh_y = P.sh_local[1][1]
    H = np.array([centre_x + radius * math.sin(phi), sh_y + y_rel, 0.05 + radius * math.cos(phi)])
    shaft = np.array([math.sin(phi) * math.cos(elev), math.sin(elev), math.cos(phi) * math.cos(elev)])
    R = ortho_frame(shaft[None], np.array([[0.0, 1.0, 0.0]]))[0]
    Bp = H - R @ spec.wrist_point("handle")
    grasps = [(1, "handle")] + ([(0, "handle2")] if two else [])
    return P.fit_reach(Bp, R, grasps, (0.0, 0.0, twist)), R


def tool_ready(P: Planner):
    name = P.spec.name
    if name == "broom":
        return tool_pose(P, -0.2, -0.8, 0.3, -0.6)
    return tool_pose(P, -0.35, 0.9, 0.3, -0.4)
