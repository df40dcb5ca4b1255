"""Object-shape helpers of the planner (object frame, from ``objects.ObjectSpec.parts``)."""

from __future__ import annotations

import math

import numpy as np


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
