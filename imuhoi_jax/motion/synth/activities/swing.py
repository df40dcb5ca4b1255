"""``swing_tool``: bat / racket swings (wind-up, fast swing along an arc, settle) and broom sweeps."""

from __future__ import annotations

import math

import numpy as np

from imuhoi_jax.motion.synth_motion import minjerk
from imuhoi_jax.motion.synth.activities.grasp import pick_one, tool_pose, tool_ready
from imuhoi_jax.motion.synth.activities.idle import maybe_idle_first

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from imuhoi_jax.motion.synth.planner import Planner


def act_swing_tool(P: Planner):
    maybe_idle_first(P)
    P.episodes.append([P.f, None, "swing_tool"])
    spec, rng = P.spec, P.rng
    pick_one(P, 1)
    two = spec.name in ("bat", "broom") or rng.random() < 0.3
    if two:
        P.f = P.hand_to_object(0, P.f - P.sec(0.3), P.U(0.5, 0.8), "handle2")
    if spec.name == "broom":
        # sweeping: shaft down to the floor, head sweeping side to side
        y_rel = -0.6
        radius = 0.3
        length = spec.parts[0].size[1] + spec.parts[1].size[2]
        sh_y = P.sh_local[1][1] + P.dims.stand_height
        hy = sh_y + y_rel
        elev = -math.asin(min(0.95, (hy - 0.06) / (length * 0.9)))
        arc = (-0.6, 0.6)
        period = (0.7, 1.1)
    elif spec.name == "racket":
        y_rel, radius, elev, arc, period = -0.3, 0.32, 0.15, (-1.3, 0.5), (0.35, 0.55)
    else:
        y_rel, radius, elev, arc, period = -0.3, 0.3, 0.25, (-1.2, 0.9), (0.3, 0.5)
    n_sw = int(rng.integers(2, 5))
    f = P.f
    tl = P.tl
    for k in range(n_sw):
        a0, a1 = arc[0] + P.U(0, 0.3), arc[1] - P.U(0, 0.3)
        if spec.name == "broom" and k % 2 == 1:
            a0, a1 = a1, a0
        # wind up (slow), swing (fast), settle
        for pa, pb, dur in ((None, a0, P.U(0.5, 0.8)), (a0, a1, P.U(*period))):
            n = P.sec(dur)
            u = minjerk(np.arange(1, n + 1) / n)
            if pa is None:
                tw = float(np.clip(0.45 * pb, -0.6, 0.6))
                tl.ramp("twist", f, n, tw)
                Bp1, BR1 = tool_pose(P, pb, elev, radius, y_rel, two=two, twist=tw)
                P.f = P.obj_move_local(f, dur, Bp1, BR1, posture=(0.0, 0.0, tw))
            else:
                phis = pa + (pb - pa) * u
                tws = np.clip(0.45 * phis, -0.6, 0.6)
                tl.set("twist", f, tws)
                poses = [P.to_trunk(*tool_pose(P, ph, elev, radius, y_rel, two=two, twist=float(tw)), (0.0, 0.0, float(tw)))
                         for ph, tw in zip(phis, tws)]  # fmt: skip
                tl.set("B_pos", f, np.stack([q[0] for q in poses]))
                tl.set("B_R", f, np.stack([q[1] for q in poses]))
                P.B = poses[-1]
                P.Bh = tool_pose(P, phis[-1], elev, radius, y_rel, two=two, twist=float(tws[-1]))
            f += n
        f += P.sec(P.U(0.1, 0.5))
    Bp, BR = tool_ready(P)
    f = P.obj_move_local(f, P.U(0.7, 1.0), Bp, BR)
    tl.ramp("twist", f - P.sec(0.8), P.sec(0.8), 0.0)
    if two:
        f = P.hand_release(0, f, P.U(0.5, 0.7))
    P.f = f + P.sec(P.U(0.1, 0.4))
    P.f = P.put_down([h for h in (0, 1) if P.held[h] is not None])
    P.f += P.sec(P.U(0.2, 0.8))
    P.episodes[-1][1] = P.f
