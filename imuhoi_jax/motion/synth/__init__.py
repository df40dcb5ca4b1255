"""Procedural synthetic human-object-interaction motion: the embedded default data (DESIGN section 4).

``generate_motion(seed, duration_s, fps, config)`` plans a sequence of activities for one body and
one catalogue object (``imuhoi_jax.motion.objects``) and solves it into SMPL-24 local rotations, root,
joints, the object's 6-DoF trajectory and labels (contact per hand, foot contact, object moving),
all by construction:

* Locomotion is planned as footsteps: the root follows a smooth path (Hermite curves, minimum-jerk
  speed profiles, in-place step turns); each foot is planted on the floor for its stance phase and
  swings between plants, so stance feet do not slip. Legs are solved by analytic two-bone IK onto
  the planted ankles; the pelvis height is capped (smoothly) by what the legs can reach.
* Arms are solved by two-bone IK towards a wrist target: a relaxed hanging pose (swinging against
  the legs while walking), a gesture point, or a grasp point on the object (surface point + a
  wrist standoff, plus slowly varying slip noise while in contact).
* Objects are planned first and the hands follow them. While held, the object's pose is given in
  the trunk (spine3) frame (carry poses, swing arcs, overhead lifts: a path between reachable
  poses stays reachable there, since the shoulders are fixed in it) or slides on the floor with the
  body (pushing); while free, it rests on a support (floor, table or shelf top) and does not move.
  Hand-overs, bimanual holds, static touches (contact without motion), slides (contact with motion
  on a support), near misses (a hand hovering close to the object without touching) and long idle
  stretches before a pick-up are all part of the activity plans.
* The plan is cropped from a random offset so that a window can begin in any state (mid-carry,
  mid-walk), as a crop of a long recording would.

All of it is numpy (``synth_motion``); a 5-10 s sequence takes 30-100 ms. See docs/synthetic-data.md.

Layout: ``config`` (activities, ``SynthConfig``), ``timeline`` (per-frame control channels),
``planner`` (``Planner``: the state) with its primitives in ``locomotion``, ``hands``, ``held``
(the object picked up, carried, put down), ``placement`` (where things are, where to stand) and
``legs`` (the legs' two-bone IK); ``activities`` (one module per activity family, and
``plan_sequence``, the sequencing of episodes; how to add one is written there) and ``solve``
(channels -> joint rotations, object pose, labels).
"""

from __future__ import annotations

import numpy as np

from imuhoi_jax.motion.objects import OBJECTS
from imuhoi_jax.rotations_np import quat_to_matrix
from imuhoi_jax.motion.synth_motion import BodyDims, sample_body
from imuhoi_jax.motion.synth.activities import ACTS, act_carry_one_hand, act_carry_two_hand, act_hand_transfer, act_lift_overhead, act_push, act_reach, act_stand, act_swing_tool, act_walk, plan_sequence  # fmt: skip
from imuhoi_jax.motion.synth.config import ACTIVITIES, LEG_LIMITS_SEARCH, SUPPORTS, SynthConfig, _object_fits
from imuhoi_jax.motion.synth.planner import Planner
from imuhoi_jax.motion.synth.shapes import randomise_grasps
from imuhoi_jax.motion.synth.legs import pelvis_height, solve_legs
from imuhoi_jax.motion.synth.solve import SLIP_MAX, solve
from imuhoi_jax.motion.synth.timeline import Timeline

_ACTS = ACTS  # the name before the package split

__all__ = [
    "ACTIVITIES", "ACTS", "LEG_LIMITS_SEARCH", "SLIP_MAX", "SUPPORTS", "Planner", "SynthConfig", "Timeline",
    "act_carry_one_hand", "act_carry_two_hand", "act_hand_transfer", "act_lift_overhead", "act_push",
    "act_reach", "act_stand", "act_swing_tool", "act_walk", "generate_motion", "pelvis_height", "plan_sequence",
    "solve",
    "solve_legs",
]  # fmt: skip


def generate_motion(seed: int, duration_s: float, fps: float = 30.0, config: SynthConfig | None = None) -> dict:
    """One synthetic HOI sequence, deterministic from ``seed``.

    -> dict of numpy arrays: ``pose`` (T, 24, 3, 3) float32 local rotations, ``root`` (T, 3),
    ``joints`` (T, 24, 3) (= body.forward_kinematics(offsets, pose, root)), ``global_rot``
    (T, 24, 3, 3), ``offsets`` (24, 3), ``obj_pos`` (T, 3) (the object IMU's mounting point, see
    ``imuhoi_jax.motion.objects``), ``obj_rot`` (T, 3, 3), ``contact`` (T, 2) bool [left, right],
    ``foot_contact`` (T, 2) bool, ``obj_moving`` (T,) bool; and str ``object`` (catalogue name),
    ``activity`` (the activities the window shows, "+"-joined, in order), ``subject``
    ("synth_h1.72": the body height); with randomised grasps (``config.grasp_random``) also
    ``obj_mount`` (3, 3), the object IMU's frame in the object frame. T = round(duration_s * fps).
    """
    return _generate(seed, duration_s, fps, config)[0]


def _generate(seed, duration_s, fps=30.0, config=None):
    """generate_motion plus the planner and the uncropped solver output (for diagnostics)."""
    cfg = SynthConfig() if config is None else config
    if not (duration_s > 0 and fps > 0):
        raise ValueError(f"generate_motion: duration_s and fps must be positive, found {duration_s}, {fps}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EED]))
    T = max(2, int(round(duration_s * fps)))
    pre = int(round(rng.uniform(0.0, cfg.preroll) * fps))
    N = T + pre
    height, offsets = sample_body(rng, cfg.height_range, cfg.proportion_sd)
    dims = BodyDims(offsets, height)
    w = np.asarray(cfg.activity_weights, np.float64)
    activity = str(rng.choice(ACTIVITIES, p=w / w.sum()))
    cands = sorted(k for k, v in OBJECTS.items() if _object_fits(activity, v))
    obj_name = str(rng.choice(cands))
    spec = OBJECTS[obj_name]
    grng = None  # randomised grasps: a generator of their own, the plan's draws stay as they are
    if cfg.grasp_random > 0:
        grng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EED, 0x6A5]))
        if grng.random() < cfg.grasp_random:
            spec = randomise_grasps(spec, grng)
        else:
            grng = None
    P = Planner(rng, cfg, fps, N, dims, spec)
    P.feasible = True
    P.place_object_initially(activity)
    ok_acts = [a for a in ACTIVITIES if _object_fits(a, spec)]
    plan_sequence(P, activity, ok_acts, [w[ACTIVITIES.index(a)] for a in ok_acts])
    out = solve(P, rng)
    sl = slice(pre, pre + T)
    names = []
    for a, b, name in P.episodes:
        if b is None or (a < pre + T and b > pre):
            if not names or names[-1] != name:
                names.append(name)
    f32 = lambda x: np.ascontiguousarray(x[sl], np.float32)
    res = {k: f32(out[k]) for k in ("pose", "root", "joints", "global_rot", "obj_pos", "obj_rot")}
    res["offsets"] = offsets.astype(np.float32)
    for k in ("contact", "foot_contact", "obj_moving"):
        res[k] = np.ascontiguousarray(out[k][sl], bool)
    res["object"] = obj_name
    res["activity"] = "+".join(names) if names else "stand"
    res["subject"] = f"synth_h{height:.2f}"
    if grng is not None:
        res["activity"] += "+grasp"
        res["obj_mount"] = quat_to_matrix(grng.standard_normal(4))  # uniform over rotations
    return res, P, out, sl
