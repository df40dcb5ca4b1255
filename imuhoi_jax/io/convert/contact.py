"""Contact heuristics where a dataset has no labels (DESIGN 9, the official heuristic): hand-object
contact from wrist-surface distance, object motion and hand-object velocity similarity, object
moving, foot contact; thresholds in ``LabelConfig``."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from imuhoi_jax.model.body import FOOT_JOINTS
from imuhoi_jax.io.convert.axes import rotation_angle


@dataclasses.dataclass(frozen=True)
class LabelConfig:
    """Thresholds of the contact / motion heuristics (official values; per-frame ones at 30 fps
    and rescaled to the output rate).

    contact_dist: wrist to nearest object-mesh vertex, m (0.25).
    moving_trans: object displacement per 30-fps frame above which it moves, m (0.0008 = 0.8 mm).
    moving_rot: object rotation per 30-fps frame above which it moves, rad (0.005 / sqrt 2: the
        official ``|R_t - R_{t-1}|_F > 0.005``, |R_t - R_{t-1}|_F = 2 sqrt 2 sin(θ/2) ≈ sqrt 2 θ).
    vel_sim_min: hand-object velocity similarity (cosine x (1 - relative speed difference)) below
        which it counts as 0 (0.3).
    w_dist, w_vel: confidence = w_dist (1 - d / contact_dist) + w_vel similarity (0.4, 0.6).
    confidence_min: contact when the object moves, d < contact_dist and confidence > this (0.4).
    min_segment: contact / moving runs shorter than this many frames are dropped (3).
    foot_speed: ball-of-foot joint (10 / 11) displacement per 30-fps frame below which a foot is
        in contact, m (0.008).
    no_mesh_radius: added to contact_dist when the object mesh is missing and the distance is
        taken to the object's reference point instead (0.3 m).
    """

    contact_dist: float = 0.25
    moving_trans: float = 0.0008
    moving_rot: float = 0.005 / math.sqrt(2.0)
    vel_sim_min: float = 0.3
    w_dist: float = 0.4
    w_vel: float = 0.6
    confidence_min: float = 0.4
    min_segment: int = 3
    foot_speed: float = 0.008
    no_mesh_radius: float = 0.3

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def surface_distance(points, parts, chunk: int = 256, max_vertices: int = 6000) -> np.ndarray:
    """Distance from each point to the nearest vertex of the posed object mesh.

    points: (T, K, 3) world; parts: list of `ObjectPart` (world = scale * rot @ v + trans).
    Meshes above ``max_vertices`` are thinned by a fixed stride. -> (T, K) m (inf without parts).
    """
    P = np.asarray(points, np.float64)
    T, K = P.shape[:2]
    out = np.full((T, K), np.inf)
    for part in parts:
        V = np.asarray(part.vertices, np.float64)
        if len(V) > max_vertices:
            V = V[:: int(math.ceil(len(V) / max_vertices))]
        R = np.asarray(part.rot, np.float64)
        t = np.asarray(part.trans, np.float64)
        s = np.ones(T) if part.scale is None else np.asarray(part.scale, np.float64).reshape(T)
        for a in range(0, T, chunk):
            b = min(T, a + chunk)
            q = np.einsum("tji,tkj->tki", R[a:b], P[a:b] - t[a:b, None]) / s[a:b, None, None]
            d2 = np.sum(q * q, -1)[..., None] - 2 * q @ V.T + np.sum(V * V, -1)
            out[a:b] = np.minimum(out[a:b], np.sqrt(np.maximum(d2.min(-1), 0.0)) * s[a:b, None])
    return out


def drop_short_segments(mask, min_len: int) -> np.ndarray:
    """Set runs of True shorter than ``min_len`` frames to False. mask: (T, ...) bool, per column."""
    m = np.asarray(mask, bool)
    flat = m.reshape(m.shape[0], -1).copy()
    for c in range(flat.shape[1]):
        x = flat[:, c]
        d = np.diff(np.concatenate([[0], x.astype(np.int8), [0]]))
        starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        for s, e in zip(starts, ends):
            if e - s < min_len:
                x[s:e] = False
    return flat.reshape(m.shape)


def _per_frame_velocity(x):
    """Backward difference x[t] - x[t-1] (per frame), frame 0 copies frame 1. (T, ...) -> (T, ...)."""
    x = np.asarray(x, np.float64)
    v = np.zeros_like(x)
    if len(x) > 1:
        v[1:] = x[1:] - x[:-1]
        v[0] = v[1]
    return v


def object_moving(obj_pos, obj_rot, fps: float, cfg: LabelConfig = LabelConfig()) -> np.ndarray:
    """Object in motion: displacement > moving_trans or rotation > moving_rot per 30-fps frame.

    obj_pos: (T, 3); obj_rot: (T, 3, 3). -> raw (T,) bool (no segment filtering)."""
    scale = float(fps) / 30.0  # per-frame quantities -> per 30-fps frame
    dp = np.linalg.norm(_per_frame_velocity(obj_pos), axis=-1) * scale
    R = np.asarray(obj_rot, np.float64)
    ang = np.zeros(len(R))
    if len(R) > 1:
        ang[1:] = rotation_angle(R[:-1], R[1:])
        ang[0] = ang[1]
    return (dp > cfg.moving_trans) | (ang * scale > cfg.moving_rot)


def velocity_similarity(v_hand, v_obj, eps: float = 1e-8) -> np.ndarray:
    """cos(v_h, v_o) * (1 - |‖v_h‖ - ‖v_o‖| / (‖v_h‖ + ‖v_o‖)). (..., 3), (..., 3) -> (...)."""
    nh = np.linalg.norm(v_hand, axis=-1)
    no = np.linalg.norm(v_obj, axis=-1)
    cos = np.sum(v_hand * v_obj, -1) / ((nh + eps) * (no + eps))
    return cos * (1.0 - np.abs(nh - no) / (nh + no + eps))


def contact_labels(wrists, obj_pos, obj_rot, dist, fps: float, cfg: LabelConfig = LabelConfig(),
                   dist_threshold: float | None = None):
    """The official hand-object contact heuristic (DESIGN 9).

    wrists: (T, 2, 3) left / right wrist; obj_pos (T, 3); obj_rot (T, 3, 3); dist: (T, 2) wrist to
    object surface, m. A hand is in contact at frame t when the object moves (`object_moving`),
    d < threshold (default cfg.contact_dist) and
    ``w_dist (1 - d / threshold) + w_vel s > confidence_min``, s = `velocity_similarity` of the
    per-frame hand and object displacements counted only above ``vel_sim_min``. Runs shorter
    than ``min_segment`` frames are dropped, for contact and for the moving flag.
    -> (contact (T, 2) bool, obj_moving (T,) bool).
    """
    thr = cfg.contact_dist if dist_threshold is None else float(dist_threshold)
    moving = object_moving(obj_pos, obj_rot, fps, cfg)
    vo = _per_frame_velocity(obj_pos)
    vh = _per_frame_velocity(wrists)
    sim = velocity_similarity(vh, vo[:, None])
    vel_f = np.where(sim > cfg.vel_sim_min, np.maximum(sim, 0.0), 0.0)
    dist = np.asarray(dist, np.float64)
    near = dist < thr
    conf = cfg.w_dist * np.maximum(0.0, 1.0 - dist / thr) + cfg.w_vel * vel_f
    contact = moving[:, None] & near & (conf > cfg.confidence_min)
    return (drop_short_segments(contact, cfg.min_segment),
            drop_short_segments(moving, cfg.min_segment))


def foot_contact_labels(joints, fps: float, cfg: LabelConfig = LabelConfig(), floor_margin=None,
                        foot=FOOT_JOINTS) -> np.ndarray:
    """Foot on the ground while its ball-of-foot joint (10 / 11, ``body.FOOT_JOINTS``) moves
    < foot_speed per 30-fps frame: flat stance and heel-off, as the generator labels its feet and
    as the stance-foot rule (`stage2.translation_apply`) needs, since it takes that joint's
    velocity. (The ankle lifts and moves forward at heel-off: an ankle-speed label called a
    fifth of walking frames footless, and the root then followed the trunk branch.)

    joints: (T, 24, 3); floor_margin: if given, a foot also counts only while that joint is
    within floor_margin (m) of its own 2nd-percentile height; foot: the (left, right) joints
    whose speed decides. -> (T, 2) bool [left, right] (frame 0 takes frame 1's velocity)."""
    pts = np.asarray(joints, np.float64)[:, list(foot)]
    speed = np.linalg.norm(_per_frame_velocity(pts), axis=-1) * (float(fps) / 30.0)
    planted = speed < cfg.foot_speed
    if floor_margin is not None:
        y = pts[..., 1]
        planted &= y < np.percentile(y, 2, axis=0) + float(floor_margin)
    return planted
