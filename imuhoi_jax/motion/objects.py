"""The synthetic object catalogue: boxes, cylinders and long tools built from trimesh primitives.

Object frame: the origin is the object's geometric centre, +Y is "up" when the object rests
(a resting object's rotation is a pure yaw about world Y), and its bottom face sits at
``y = -bottom`` in the object frame, so a resting object's centre is ``bottom`` above its support.
Long tools rest lying on their side with the shaft along the object's +Z axis.

Reference point ``ref`` (object frame) = the object IMU's mounting point, i.e. what a sequence's
``obj_pos`` tracks (DESIGN section 2): the centre of the top face for boxes and upright cylinders
(a sensor taped to the lid), and a point on the shaft surface 0.2 of the shaft length from the
handle end for tools. World position of an object-frame point q:
``obj_pos + obj_rot @ (q - ref)``.

Grasp points (object frame, on the surface): ``side_l`` / ``side_r`` pairs for two-hand holds
(the object's -X / +X faces ... the left hand (+X side of the body) takes the +X face when the
object is held in front of the body facing the same way), ``top`` for one-hand holds and touches,
``handle`` / ``handle2`` for tools. Each comes with an outward surface normal; the wrist is placed
``WRIST_STANDOFF`` metres off the surface along that normal (the palm lies between the wrist
joint and the surface).
"""

from __future__ import annotations

import dataclasses

import numpy as np

WRIST_STANDOFF = 0.075  # m, wrist joint to the grasped surface
# randomised grasps (ComposeConfig / SynthConfig ``grasp_random``, ``grasp_ok``): the wrist 6-12 cm
# from the object's centre, or where the surface is farther than that, 2-5 cm off the surface
GRASP_DIST = (0.06, 0.12)
GRASP_CLEARANCE = (0.02, 0.05)
_C30 = 3**0.5 / 2


@dataclasses.dataclass(frozen=True)
class Part:
    """One primitive in the object frame. kind 'box' (size = full extents x, y, z) or 'cylinder'
    (size = (radius, length, 0), axis 'y' or 'z'), centred at ``center``."""

    kind: str
    size: tuple
    center: tuple = (0.0, 0.0, 0.0)
    axis: str = "y"


@dataclasses.dataclass(frozen=True)
class ObjectSpec:
    """A catalogue entry. ``category``: 'small' (one hand), 'medium' (one or two hands), 'large'
    (two hands, pushed/slid on the floor), 'tool' (swung). ``bottom``: centre height above the
    support when resting. ``grasps``: name -> (point (3,), outward normal (3,)) in the object frame.
    """

    name: str
    category: str
    parts: tuple
    bottom: float
    ref: tuple
    grasps: dict
    size_hint: float  # a radius in the horizontal plane (m): how far a body must stand off

    def grasp(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(point (3,), normal (3,)) of a named grasp in the object frame."""
        p, n = self.grasps[name]
        return np.asarray(p, np.float64), np.asarray(n, np.float64)

    def wrist_point(self, name: str) -> np.ndarray:
        """Where the wrist joint sits (object frame) for a grasp: surface point + standoff * normal."""
        p, n = self.grasp(name)
        return p + WRIST_STANDOFF * n

    @property
    def ref_point(self) -> np.ndarray:
        return np.asarray(self.ref, np.float64)


def _box(name, category, sx, sy, sz):
    hx, hy, hz = sx / 2, sy / 2, sz / 2
    grasps = {
        # two-hand: side faces, 80 % up the box (lifting a box by its sides, near the top edge)
        "side_l": ((hx, 0.6 * hy, 0.0), (1.0, 0.0, 0.0)),
        "side_r": ((-hx, 0.6 * hy, 0.0), (-1.0, 0.0, 0.0)),
        "top": ((0.0, hy, 0.0), (0.0, 1.0, 0.0)),
        # hands on the back face (the face towards the body) for pushing
        "push_l": ((0.3 * sx, 0.75 * hy, -hz), (0.0, 0.0, -1.0)),
        "push_r": ((-0.3 * sx, 0.75 * hy, -hz), (0.0, 0.0, -1.0)),
    }
    return ObjectSpec(name, category, (Part("box", (sx, sy, sz)),), hy, (0.0, hy, 0.0), grasps,
                      0.5 * max(sx, sz))


def _cylinder(name, category, r, h):
    grasps = {
        "side_l": ((r, 0.5 * h / 2, 0.0), (1.0, 0.0, 0.0)),
        "side_r": ((-r, 0.5 * h / 2, 0.0), (-1.0, 0.0, 0.0)),
        "top": ((0.0, h / 2, 0.0), (0.0, 1.0, 0.0)),
        "push_l": ((0.5 * r, 0.75 * h / 2, -_C30 * r), (0.5, 0.0, -_C30)),
        "push_r": ((-0.5 * r, 0.75 * h / 2, -_C30 * r), (-0.5, 0.0, -_C30)),
    }
    return ObjectSpec(name, category, (Part("cylinder", (r, h, 0.0), axis="y"),), h / 2,
                      (0.0, h / 2, 0.0), grasps, r)


def _tool(name, r, length, head=None):
    """A shaft along +Z from z = -L/2 (handle end) to +L/2, optionally a flat head box at the far end."""
    parts = [Part("cylinder", (r, length, 0.0), axis="z")]
    if head is not None:  # (sx, sy, sz) e.g. a racket head or a broom head
        parts.append(Part("box", head, (0.0, 0.0, length / 2 + head[2] / 2)))
    bottom = max([r] + [h[1] / 2 for h in ([head] if head else [])])
    z0 = -length / 2
    grasps = {  # on top of the shaft when resting (+Y), one hand near the end, the other above it
        "handle": ((0.0, r, z0 + 0.06), (0.0, 1.0, 0.0)),
        "handle2": ((0.0, r, z0 + 0.20), (0.0, 1.0, 0.0)),
        "top": ((0.0, r, 0.0), (0.0, 1.0, 0.0)),
    }
    ref = (r, 0.0, z0 + 0.2 * length)
    return ObjectSpec(name, "tool", tuple(parts), bottom, ref, grasps, 0.15)


OBJECTS: dict[str, ObjectSpec] = {
    s.name: s
    for s in (
        _box("box_small", "small", 0.22, 0.16, 0.18),
        _box("box_medium", "medium", 0.40, 0.28, 0.32),
        _box("box_large", "large", 0.62, 0.55, 0.48),
        _box("crate", "large", 0.50, 0.40, 0.40),
        _cylinder("bottle", "small", 0.04, 0.26),
        _cylinder("bucket", "medium", 0.14, 0.32),
        _cylinder("drum", "large", 0.24, 0.60),
        _tool("bat", 0.028, 0.84),
        _tool("broom", 0.014, 1.10, head=(0.30, 0.05, 0.08)),
        _tool("racket", 0.015, 0.40, head=(0.25, 0.02, 0.28)),
    )
}


def object_mesh(name: str):
    """The object's mesh in its object frame (trimesh primitives, concatenated). -> trimesh.Trimesh."""
    import trimesh

    spec = _spec(name)
    meshes = []
    for part in spec.parts:
        if part.kind == "box":
            m = trimesh.creation.box(extents=part.size)
        else:
            m = trimesh.creation.cylinder(radius=part.size[0], height=part.size[1], sections=24)
            if part.axis == "y":  # trimesh cylinders run along z
                m.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
        m.apply_translation(part.center)
        meshes.append(m)
    return meshes[0] if len(meshes) == 1 else trimesh.util.concatenate(meshes)


def _spec(name: str) -> ObjectSpec:
    if name not in OBJECTS:
        raise ValueError(f"unknown object {name!r}; the catalogue has {sorted(OBJECTS)}")
    return OBJECTS[name]


def surface_distance(name: str, points: np.ndarray) -> np.ndarray:
    """Unsigned distance from object-frame points to the object's surface (0 inside), analytic.

    points: (..., 3) in the object frame -> (...,).
    """
    spec = _spec(name)
    q = np.asarray(points, np.float64)
    d = np.full(q.shape[:-1], np.inf)
    for part in spec.parts:
        p = q - np.asarray(part.center)
        if part.kind == "box":
            e = np.abs(p) - np.asarray(part.size) / 2
        else:
            r, length = part.size[0], part.size[1]
            ax = 1 if part.axis == "y" else 2
            radial = np.sqrt(np.sum(np.delete(p, ax, axis=-1) ** 2, -1))
            e = np.stack([radial - r, np.abs(p[..., ax]) - length / 2], -1)
        d = np.minimum(d, np.linalg.norm(np.maximum(e, 0.0), axis=-1))
    return d


def extent(name: str) -> float:
    """Radius of the smallest centred ball holding the object (m)."""
    r = 0.0
    for part in _spec(name).parts:
        if part.kind == "box":
            far = np.linalg.norm(np.asarray(part.size) / 2)
        else:
            far = np.hypot(part.size[0], part.size[1] / 2)
        r = max(r, float(np.linalg.norm(part.center) + far))
    return r


def grasp_ok(name: str, q) -> np.ndarray:
    """Is an object-frame wrist position a randomised grasp? Outside the object by at least
    ``GRASP_CLEARANCE[0]``, at least ``GRASP_DIST[0]`` from the centre, and either at most
    ``GRASP_DIST[1]`` from the centre or (surface-limited, a large object) at most
    ``GRASP_CLEARANCE[1]`` off the surface. q: (..., 3) -> (...,) bool."""
    q = np.asarray(q, np.float64)
    sd = surface_distance(name, q)
    r = np.linalg.norm(q, axis=-1)
    return (sd >= GRASP_CLEARANCE[0]) & (r >= GRASP_DIST[0]) & ((r <= GRASP_DIST[1]) | (sd <= GRASP_CLEARANCE[1]))


def grasp_candidates(name: str, rng, n: int = 512) -> np.ndarray:
    """Random wrist positions (object frame) of a grasp anywhere on the object: directions uniform
    on the sphere, distances from the centre uniform in [GRASP_DIST[0], the object's extent +
    GRASP_CLEARANCE[1]], kept where ``grasp_ok``. -> (k, 3), k <= n, in draw order."""
    u = rng.standard_normal((n, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    far = max(GRASP_DIST[1], extent(name) + GRASP_CLEARANCE[1])
    q = u * rng.uniform(GRASP_DIST[0], far, n)[:, None]
    return q[grasp_ok(name, q)]


def outward_normal(name: str, points, h: float = 1e-5) -> np.ndarray:
    """Unit direction from the nearest surface point to object-frame points outside the object
    (the gradient of ``surface_distance``, central differences). points: (..., 3) -> (..., 3)."""
    q = np.asarray(points, np.float64)
    e = np.eye(3) * h
    g = np.stack([surface_distance(name, q + e[i]) - surface_distance(name, q - e[i]) for i in range(3)], -1)
    return g / np.maximum(np.linalg.norm(g, axis=-1, keepdims=True), 1e-12)


def wireframe_edges(name: str) -> np.ndarray:
    """Line segments outlining the object, object frame, for quick-look renders. -> (E, 2, 3)."""
    spec = _spec(name)
    segs = []
    for part in spec.parts:
        c = np.asarray(part.center)
        if part.kind == "box":
            h = np.asarray(part.size) / 2
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
            for i in range(8):
                for j in range(i + 1, 8):
                    if np.sum(np.abs(corners[i] - corners[j]) > 1e-9) == 1:
                        segs.append((corners[i] + c, corners[j] + c))
        else:
            r, length = part.size[0], part.size[1]
            a = np.linspace(0, 2 * np.pi, 17)
            ring = np.stack([r * np.cos(a), r * np.sin(a)], -1)
            for s in (-1, 1):
                if part.axis == "y":
                    pts = np.stack([ring[:, 0], np.full(17, s * length / 2), ring[:, 1]], -1)
                else:
                    pts = np.stack([ring[:, 0], ring[:, 1], np.full(17, s * length / 2)], -1)
                segs += [(pts[i] + c, pts[i + 1] + c) for i in range(16)]
            for k in range(0, 16, 4):
                lo, hi = np.zeros(3), np.zeros(3)
                if part.axis == "y":
                    lo[[0, 2]] = ring[k]; hi[[0, 2]] = ring[k]  # noqa: E702
                    lo[1], hi[1] = -length / 2, length / 2
                else:
                    lo[[0, 1]] = ring[k]; hi[[0, 1]] = ring[k]  # noqa: E702
                    lo[2], hi[2] = -length / 2, length / 2
                segs.append((lo + c, hi + c))
    return np.asarray(segs, np.float64)
