"""What a synthetic sequence may contain: the activity list, which objects each activity can
use, the supports an object rests on, and the generator settings (``SynthConfig``)."""

from __future__ import annotations

import dataclasses

from imuhoi_jax.motion.synth.shapes import half_width


ACTIVITIES = (
    "walk", "stand", "reach", "carry_one_hand", "carry_two_hand", "hand_transfer", "push",
    "lift_overhead", "swing_tool",
)  # fmt: skip

# which catalogue categories each activity can use
_ACTIVITY_OBJECTS = {
    "walk": ("small", "medium", "large", "tool"),
    "stand": ("small", "medium", "large", "tool"),
    "reach": ("small", "medium", "large", "tool"),
    "carry_one_hand": ("small", "medium"),
    "carry_two_hand": ("medium", "large"),
    "hand_transfer": ("small", "medium"),
    "push": ("large",),
    "lift_overhead": ("small", "medium"),
    "swing_tool": ("tool",),
}

SUPPORTS = ("floor", "table", "shelf")


def _object_fits(activity: str, spec) -> bool:
    """Can ``activity`` use this object? (category, and two-hand lifts need a wide enough object)."""
    if spec.category not in _ACTIVITY_OBJECTS[activity]:
        return False
    if activity in ("carry_two_hand", "lift_overhead"):
        return half_width(spec) >= 0.09
    return True

# joint-angle budget (deg) the reach search keeps the legs within (below the tested limits, so
# that sway and noise keep margin): hips, knees, ankles
LEG_LIMITS_SEARCH = {1: 122.0, 2: 122.0, 4: 138.0, 5: 138.0, 7: 38.0, 8: 38.0}


@dataclasses.dataclass(frozen=True)
class SynthConfig:
    """Generator settings (all lengths m, times s, angles rad).

    activity_weights: probability weights of the main activity of a sequence, in ``ACTIVITIES``
      order; later episodes of a long sequence are drawn with the same weights.
    height_range: body height range; proportion_sd: per-segment bone-length variation (fraction).
    walk_speed: range of walking speeds; push_speed: of pushing speeds.
    table_height, shelf_height: support heights; object_distance: initial body-object distance.
    slip_noise: amplitude of the slowly varying grasp slip (the wrist's object-frame offset
      varies by about twice this within a contact segment).
    near_miss_prob: chance that a reach first hovers near the object without touching it.
    idle_prob: chance of a long idle stretch (standing, walking about) before a pick-up.
    preroll: the plan starts up to this long before the returned window (random crop offset).
    sway: standing sway amplitude of the pelvis (m).
    grasp_random: share of sequences with randomised grasps (flagged "+grasp" in ``activity``): the
      object IMU strapped on in a uniformly random orientation (``obj_mount`` (3, 3) in the
      motion, the sensor frame in the object frame) and the one-hand grasps moved anywhere on the
      object (``shapes.randomise_grasps``); drawn from a generator of its own, so at 0 the output
      is exactly that of the generator without the option.
    grasp_speed_max: m/s, the wrist speed allowed at a pick-up / put-down of a randomised
      sequence (``ComposeConfig.grasp_speed_max``). The planner's reaches end at rest
      (minimum-jerk), so its pick-ups stay far below it.
    """

    activity_weights: tuple = (0.04, 0.04, 0.12, 0.18, 0.17, 0.12, 0.11, 0.10, 0.12)
    height_range: tuple = (1.5, 1.95)
    proportion_sd: float = 0.03
    walk_speed: tuple = (0.6, 1.5)
    push_speed: tuple = (0.35, 0.65)
    table_height: tuple = (0.68, 0.80)
    shelf_height: tuple = (1.10, 1.45)
    object_distance: tuple = (0.6, 1.8)
    slip_noise: float = 0.0025
    near_miss_prob: float = 0.35
    idle_prob: float = 0.2
    preroll: float = 3.0
    sway: float = 0.008
    grasp_random: float = 0.0
    grasp_speed_max: float = 1.5

    def __post_init__(self):
        if len(self.activity_weights) != len(ACTIVITIES):
            raise ValueError(
                f"SynthConfig.activity_weights: expected {len(ACTIVITIES)} weights (one per {ACTIVITIES}), "
                f"found {len(self.activity_weights)}"
            )
        if min(self.activity_weights) < 0 or sum(self.activity_weights) <= 0:
            raise ValueError("SynthConfig.activity_weights must be non-negative and not all zero")
        lo, hi = self.height_range
        if not (1.2 <= lo <= hi <= 2.2):
            raise ValueError(f"SynthConfig.height_range: expected 1.2 <= lo <= hi <= 2.2 m, found {self.height_range}")
        if not 0.0 <= self.grasp_random <= 1.0:
            raise ValueError(f"SynthConfig.grasp_random: expected a share in [0, 1], found {self.grasp_random!r}")
        if not self.grasp_speed_max > 0:
            raise ValueError(f"SynthConfig.grasp_speed_max: expected a speed > 0 m/s, found {self.grasp_speed_max!r}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["activities"] = list(ACTIVITIES)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "SynthConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items() if k in names})
