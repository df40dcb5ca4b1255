"""``reach``: a static touch, a near miss (hovering without contact) or a nudge (sliding the object
a little on its support)."""

from __future__ import annotations

import numpy as np

from imuhoi_jax.motion.synth_motion import fwd, minjerk
from imuhoi_jax.motion.synth.activities.idle import maybe_idle_first

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from imuhoi_jax.motion.synth.planner import Planner


def act_reach(P: Planner):
    """Touch (static contact), near miss (hover without contact), or nudge (slide on the support)."""
    maybe_idle_first(P)
    P.episodes.append([P.f, None, "reach"])
    spec, rng = P.spec, P.rng
    hand = int(rng.integers(2))
    mode = str(rng.choice(["touch", "near_miss", "nudge"], p=[0.4, 0.3, 0.3]))
    if spec.category == "tool":
        mode = "touch" if mode == "nudge" else mode
    lat = (-0.25, -0.05) if hand == 0 else (0.05, 0.25)
    center, oyaw = P.rest_pose
    if mode == "nudge":
        yaw = P.facing_for("push")
        grasp = "push_l" if hand == 0 else "push_r"
        shift = fwd(yaw) * P.U(0.08, 0.3)
        shift[1] = 0.0
        tg = P.world_wrist_points(center, oyaw, [(hand, grasp)])
        tg2 = P.world_wrist_points(center + shift, oyaw, [(hand, grasp)])
        st, c, p, ok = P.search_stance(tg + tg2, center[[0, 2]], yaw,
                                       (spec.size_hint + 0.25, spec.size_hint + 0.6), lat)  # fmt: skip
        P.feasible &= ok
        f = P.locomote_to(st, yaw)
        f = max(f, P.posture(max(P.f, f - P.sec(0.3)), P.U(0.6, 0.9), crouch=c, pitch=p))
        f = P.hand_to_object(hand, f - P.sec(0.3), P.U(0.5, 0.8), grasp)
        f += P.sec(P.U(0.1, 0.3))
        n = P.sec(P.U(0.6, 1.1))
        u = minjerk(np.arange(1, n + 1) / n)
        P.tl.set("A_pos", f, center[None] + u[:, None] * shift[None])
        P.rest_pose = (center + shift, oyaw)
        f += n + P.sec(P.U(0.1, 0.3))
    else:
        grasp = "top"
        yaw = P.facing_for("top")
        f, _ = P.approach([(hand, grasp)], yaw, lat=lat)
        if mode == "touch":
            f = P.hand_to_object(hand, f - P.sec(0.3), P.U(0.5, 0.9), grasp)
            f += P.sec(P.U(0.5, 2.0))
        else:
            hov = P.U(0.06, 0.2)
            f = P.hand_to_object(hand, f - P.sec(0.3), P.U(0.5, 0.9), grasp, hover_from=hov + 0.12,
                                 hover_to=hov, contact=False)  # fmt: skip
            f += P.sec(P.U(0.3, 1.2))
            P.held[hand] = grasp  # so the release backs off along the normal
    f = P.hand_release(hand, f, P.U(0.5, 0.8))
    P.posture(f - P.sec(0.4), P.U(0.7, 1.0))
    P.f = f + P.sec(P.U(0.2, 0.6))
    P.episodes[-1][1] = P.f
