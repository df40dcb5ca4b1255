"""The activities of the synthetic data, one small module per family.

An activity is a function ``act(P: Planner)`` that appends one episode to the plan, starting at
the planning cursor ``P.f`` and leaving ``P.f`` at its end: it records
``P.episodes.append([start, None, name])`` first and sets the end frame last, and it composes the
planner's primitives (``locomote_to``, ``approach``, ``hand_to_object``, ``obj_pick``,
``obj_move_local``, ``put_down``, ...). It leaves the object at rest and both hands free (the
next activity starts from there). Draw every random choice from ``P.rng`` (via ``P.U`` and
``P.sec``) so that a seed fixes the sequence.

To add one: write ``act_<name>`` in a module here, list it in ``ACTS`` below and ``name`` in
``synth.config.ACTIVITIES`` (with the object categories it can use in ``_ACTIVITY_OBJECTS`` and
a weight in ``SynthConfig.activity_weights``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from imuhoi_jax.motion.synth.config import ACTIVITIES
from imuhoi_jax.motion.synth.activities.carry import act_carry_one_hand, act_carry_two_hand, act_hand_transfer
from imuhoi_jax.motion.synth.activities.idle import act_stand, act_walk
from imuhoi_jax.motion.synth.activities.lift import act_lift_overhead
from imuhoi_jax.motion.synth.activities.push import act_push
from imuhoi_jax.motion.synth.activities.reach import act_reach
from imuhoi_jax.motion.synth.activities.swing import act_swing_tool

if TYPE_CHECKING:  # annotations only: the activities depend on the planner, never the reverse
    from imuhoi_jax.motion.synth.planner import Planner

ACTS = {
    "walk": act_walk, "stand": act_stand, "reach": act_reach, "carry_one_hand": act_carry_one_hand,
    "carry_two_hand": act_carry_two_hand, "hand_transfer": act_hand_transfer, "push": act_push,
    "lift_overhead": act_lift_overhead, "swing_tool": act_swing_tool,
}  # fmt: skip
if tuple(ACTS) != ACTIVITIES:
    raise ImportError(f"synth.activities.ACTS {tuple(ACTS)} and synth.config.ACTIVITIES {ACTIVITIES} differ")


def plan_sequence(P: Planner, first: str, activities, weights, max_episodes: int = 200):
    """Plan episodes on ``P`` until its timeline is full: ``first``, then activities drawn from
    ``activities`` (names in ``ACTS``) with probability ``weights`` (from ``P.rng``)."""
    w = np.asarray(weights, np.float64)
    act = first
    guard = 0
    while P.f < P.tl.n and guard < max_episodes:
        ACTS[act](P)
        act = str(P.rng.choice(activities, p=w / w.sum()))
        guard += 1


__all__ = ["ACTS", "plan_sequence", "act_carry_one_hand", "act_carry_two_hand", "act_hand_transfer",
           "act_lift_overhead", "act_push", "act_reach", "act_stand", "act_swing_tool", "act_walk"]
