"""Idle activities: ``stand`` (sway, squats, free-arm gestures without contact) and ``walk``
(walking about with turns and stops)."""

from __future__ import annotations

import math

import numpy as np

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from imuhoi_jax.motion.synth.planner import Planner


def idle(P: Planner, dur):
    """Stand with sway; maybe a squat or a free-arm gesture (arm motion without any contact)."""
    f, rng = P.f, P.rng
    end = f + P.sec(dur)
    r = rng.random()
    if r < 0.3 and dur > 1.6:
        P.posture(f + P.sec(0.2), P.U(0.7, 1.1), crouch=P.U(0.45, 0.95), pitch=P.U(0.15, 0.55))
        P.posture(end - P.sec(0.9), 0.8)
    elif r < 0.65 and dur > 1.2:
        hand = int(rng.integers(2))
        sgn = 1.0 if hand == 0 else -1.0
        sh = P.sh_local[hand]
        dirn = np.array([sgn * P.U(0.0, 0.8), P.U(-0.6, 0.9), P.U(0.3, 1.0)])
        dirn /= np.linalg.norm(dirn)
        loc = sh + dirn * P.U(0.55, 0.85) * P.dims.arm
        pt = P.heading_to_world(loc, P.center, P.yaw)
        end = max(end, P.hand_to_world(hand, f + P.sec(0.2), P.U(0.5, 0.9), pt, P.U(0.2, 0.8)))
    P.f = end


def act_stand(P: Planner):
    P.episodes.append([P.f, None, "stand"])
    for _ in range(int(P.rng.integers(1, 3))):
        idle(P, P.U(1.5, 3.5))
    P.episodes[-1][1] = P.f


def act_walk(P: Planner):
    P.episodes.append([P.f, None, "walk"])
    for _ in range(int(P.rng.integers(1, 3))):
        dist = P.U(1.2, 4.0)
        ang = P.yaw + P.U(-1.6, 1.6)
        tgt = P.center + dist * np.array([math.sin(ang), math.cos(ang)])
        P.f = P.locomote_to(tgt, ang + P.U(-0.6, 0.6))
        idle(P, P.U(0.3, 1.5))
    P.episodes[-1][1] = P.f


def maybe_idle_first(P: Planner):
    if P.rng.random() < P.cfg.idle_prob:
        (act_walk if P.rng.random() < 0.5 else act_stand)(P)
