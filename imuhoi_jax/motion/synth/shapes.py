"""Object-shape helpers of the planner (object frame, from ``objects.ObjectSpec.parts``)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from imuhoi_jax.motion import objects


def corners(spec):
    """Corners of the bounding boxes of an object's parts (object frame). -> (8 * parts, 3)."""
    out = []
    for q in spec.parts:
        if q.kind == "box":
            h = np.asarray(q.size) / 2
        else:
            r, hl = q.size[0], q.size[1] / 2
            h = np.array([r, hl, r]) if q.axis == "y" else np.array([r, r, hl])
        out.append(np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * h + q.center)
    return np.concatenate(out)


def yaw_of(R):
    """Heading (rotation about Y) of a rotation's Z axis."""
    z = R[..., :, 2]
    return math.atan2(z[0], z[2])


def half_width(spec):
    return max(abs(q.center[0]) + (q.size[0] / 2 if q.kind == "box" else q.size[0]) for q in spec.parts)


def randomise_grasps(spec, rng):
    """The object with randomised one-hand grasps (``SynthConfig.grasp_random``), object frame:

    * ``top`` (one-hand carries, touches, near misses): a wrist point anywhere on the object
      (``objects.grasp_candidates``: 6-12 cm from the centre, or 2-5 cm off a larger object's
      surface) at least 5 cm above the support of the upright resting object, approached along
      the outward direction from the nearest surface point; its point is the wrist point less
      ``WRIST_STANDOFF`` along that direction, so ``spec.wrist_point("top")`` is the drawn one;
    * tools' ``handle`` / ``handle2`` (the swing needs the handle): turned about the shaft by up
      to 90 degrees either way and moved along it (the handle 3-12 cm from the end, the second
      hand 14 cm above it).

    Side and push grasps (two-hand holds, pushing) stay. -> ObjectSpec."""
    grasps = dict(spec.grasps)
    q = objects.grasp_candidates(spec.name, rng)
    q = q[q[:, 1] >= 0.05 - spec.bottom]
    if len(q):
        n = objects.outward_normal(spec.name, q[0])
        grasps["top"] = (tuple(q[0] - objects.WRIST_STANDOFF * n), tuple(n))
    if spec.category == "tool":
        r, length = spec.parts[0].size[0], spec.parts[0].size[1]
        phi, z = rng.uniform(-np.pi / 2, np.pi / 2), -length / 2 + rng.uniform(0.03, 0.12)
        n = (math.sin(phi), math.cos(phi), 0.0)
        grasps["handle"] = ((r * n[0], r * n[1], z), n)
        grasps["handle2"] = ((r * n[0], r * n[1], z + 0.14), n)
    return dataclasses.replace(spec, grasps=grasps)
