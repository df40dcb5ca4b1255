"""The planner: the body's and the object's state over one sequence and the primitives that move
it (the activity episodes built from them, and their sequencing, are in ``synth.activities``)."""

from __future__ import annotations

import numpy as np

from imuhoi_jax.motion.objects import ObjectSpec
from imuhoi_jax.motion.synth_motion import BodyDims, crouch_back, rot_axis, trunk_rotations, upper_chain
from imuhoi_jax.motion.synth.config import SynthConfig
from imuhoi_jax.motion.synth.hands import Hands
from imuhoi_jax.motion.synth.held import HeldObject
from imuhoi_jax.motion.synth.locomotion import Locomotion
from imuhoi_jax.motion.synth.placement import Placement
from imuhoi_jax.motion.synth.timeline import Timeline


class Planner(Locomotion, Hands, HeldObject, Placement):
    """Plans one sequence: the body's state evolves as activity episodes append to the timeline.

    The primitives come from the mix-ins (``Locomotion``, ``Hands``, ``HeldObject``,
    ``Placement``); an activity (``synth.activities``) is a function of the planner that appends
    one episode from the planning cursor ``f``; ``synth.activities.plan_sequence`` strings
    activities together."""

    def __init__(self, rng, cfg: SynthConfig, fps: float, n_frames: int, dims: BodyDims, spec: ObjectSpec):
        self.rng, self.cfg, self.fps, self.dims, self.spec = rng, cfg, fps, dims, spec
        self.tl = Timeline(n_frames)
        self.f = 0  # planning cursor (frame)
        self.episodes = []  # (start frame, end frame, activity)
        d = dims
        self.stance_w = d.hip_width + rng.uniform(0.02, 0.08)
        self.toe_out = rng.uniform(0.03, 0.15)
        self.arm_k = rng.uniform(0.9, 1.5)  # arm-swing gain
        # current stance
        yaw0 = rng.uniform(-np.pi, np.pi)
        self.center = np.zeros(2)
        self.yaw = yaw0
        self.feet = [self._stance_foot(self.center, yaw0, s) for s in (0, 1)]
        tl = self.tl
        tl.set("root_xz", 0, [self.center])
        tl.set("yaw", 0, [yaw0])
        for s in (0, 1):
            tl.set("foot_pos", 0, [self.feet[s][0]], index=s)
            tl.set("foot_yaw", 0, [self.feet[s][1]], index=s)
        self.held = [None, None]  # grasp name per hand (0 left, 1 right)
        self._trunk_cache = {}
        self.obj_state = "rest"
        self._neutral_shoulders()

    def sec(self, t):
        return max(1, int(round(t * self.fps)))

    def U(self, a, b):
        return float(self.rng.uniform(a, b))

    def _neutral_shoulders(self):
        self.sh_local = self.shoulders_carry()  # (2, 3)

    def shoulders_carry(self, crouch=0.0, pitch=0.0, twist=0.0):
        """Shoulder positions in the carry (heading) frame for a posture. -> (2, 3)."""
        d = self.dims
        R0, loc = trunk_rotations(0.0, pitch, twist, 0.0, crouch)
        root = np.array([0.0, -crouch * d.max_drop, -crouch_back(crouch, d)])
        sh, _, _ = upper_chain(d.offsets, root, R0, loc)
        return sh

    def held_grasps(self):
        return [(h, self.held[h]) for h in (0, 1) if self.held[h] is not None]

    def heading_to_world(self, p_local, center, yaw, root_y=None):
        y = self.dims.stand_height if root_y is None else root_y
        o = np.array([center[0], y, center[1]])
        return o + rot_axis(1, yaw) @ p_local
