"""``lift_overhead``: a two-hand pick-up, lifted overhead (once or twice) and brought back down."""

from __future__ import annotations

import numpy as np

from imuhoi_jax.motion.synth.activities.grasp import carry_walk, pick_two
from imuhoi_jax.motion.synth.activities.idle import maybe_idle_first

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from imuhoi_jax.motion.synth.planner import Planner


def act_lift_overhead(P: Planner):
    maybe_idle_first(P)
    P.episodes.append([P.f, None, "lift_overhead"])
    gl, gr = pick_two(P)
    BR = P.Bh[1]
    front = P.Bh[0]
    up = P.overhead_pose(("side_l", "side_r"))
    up = up + (P.spec.wrist_point("side_l") - BR @ P.spec.wrist_point(gl) + P.spec.wrist_point("side_r")
               - BR @ P.spec.wrist_point(gr)) / 2  # fmt: skip
    for _ in range(int(P.rng.integers(1, 3))):
        bulge = np.array([0.0, 0.0, P.U(0.1, 0.2)])
        f = P.obj_move_local(P.f, P.U(0.9, 1.4), up, BR, bulge=bulge)
        f += P.sec(P.U(0.3, 1.2))
        P.f = P.obj_move_local(f, P.U(0.9, 1.3), front, BR, bulge=bulge)
    P.f += P.sec(P.U(0.1, 0.5))
    if P.rng.random() < 0.4:
        carry_walk(P)
    P.f = P.put_down([0, 1])
    P.f += P.sec(P.U(0.2, 0.8))
    P.episodes[-1][1] = P.f
