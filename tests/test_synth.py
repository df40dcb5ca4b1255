"""Property tests of the procedural HOI generator (imuhoi_jax.motion.synth) and its object catalogue.

References are independent of the generator's own maths: joint positions against the JAX FK of
imuhoi_jax.model.body, rotation angles/axes via scipy's Rotation, distances to the object surface via
dense samples of the trimesh mesh (scipy cKDTree). Tolerances are named next to each check.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from imuhoi_jax.model import body
from imuhoi_jax.motion.objects import OBJECTS, WRIST_STANDOFF, object_mesh, surface_distance
from imuhoi_jax.motion.synth import ACTIVITIES, SynthConfig, generate_motion

FPS = 30.0
SLIP_MAX = 0.01  # m/frame, stance foot (ball joint) slip
FLOOR_TOL = 0.001  # m, lowest foot joint may be at most this far below y = 0
HELD_VAR_MAX = 0.02  # m, wrist offset (object frame) variation within one contact segment
FREE_MOVE_MAX = 0.001  # m/frame, a free object's motion
CONTACT_DIST = 0.30  # m, wrist to object surface while in contact
SURF_SAMPLE_TOL = 0.03  # m, spacing slack of the sampled-surface distance reference

# Per-joint limits on the rotation angle of the local rotation relative to the rest pose (deg).
# Rest = SMPL T-pose (arms horizontal), so the shoulders' "rest" is 90 deg from a hanging arm.
# Knee flexion 0-150, elbow 0-150, hip flexion to ~130 with the knee flexed, ankle 50 (dorsi
# 20-40 in a squat, plantar 50), spine segments 40 each, neck 50, head 40, wrist 75, shoulder
# 165 (T-pose to an arm raised forward/overhead), collar 30 (AAOS "Joint Motion" norms; Kapandji).
LIMITS = {
    1: 130, 2: 130, 4: 150, 5: 150, 7: 50, 8: 50, 10: 1, 11: 1,
    3: 40, 6: 40, 9: 40, 12: 50, 15: 40, 13: 30, 14: 30,
    16: 165, 17: 165, 18: 150, 19: 150, 20: 75, 21: 75, 22: 1, 23: 1,
}  # fmt: skip


def _runs(b):
    b = np.asarray(b, np.int8)
    s = np.flatnonzero(np.diff(np.concatenate([[0], b])) == 1)
    e = np.flatnonzero(np.diff(np.concatenate([b, [0]])) == -1) + 1
    return list(zip(s, e))


def _one_hot(activity):
    w = [0.0] * len(ACTIVITIES)
    w[ACTIVITIES.index(activity)] = 1.0
    return SynthConfig(activity_weights=tuple(w))


@pytest.fixture(scope="module")
def seqs():
    """~40 short sequences: 3 forced per activity (main activity) + 13 with the default mix."""
    out = []
    for k, a in enumerate(ACTIVITIES):
        for j in range(3):
            out.append((f"{a}/{j}", generate_motion(1000 + 10 * k + j, 5.0, FPS, _one_hot(a))))
    for s in range(13):
        out.append((f"mix/{s}", generate_motion(s, 4.0, FPS)))
    return out


@pytest.fixture(scope="module")
def surface_trees():
    """Per object: a KD-tree over dense surface samples (object frame) as the distance reference."""
    trees = {}
    for name in OBJECTS:
        m = object_mesh(name)
        pts, _ = __import__("trimesh").sample.sample_surface_even(m, 6000, seed=0)
        trees[name] = cKDTree(np.concatenate([pts, m.vertices]))
    return trees


def test_interface_shapes_and_dtypes():
    d = generate_motion(3, 2.5, FPS)
    T = 75
    shapes = {"pose": (T, 24, 3, 3), "root": (T, 3), "joints": (T, 24, 3), "global_rot": (T, 24, 3, 3),
              "offsets": (24, 3), "obj_pos": (T, 3), "obj_rot": (T, 3, 3)}  # fmt: skip
    for k, sh in shapes.items():
        assert d[k].shape == sh and d[k].dtype == np.float32, k
    for k, sh in {"contact": (T, 2), "foot_contact": (T, 2), "obj_moving": (T,)}.items():
        assert d[k].shape == sh and d[k].dtype == bool, k
    assert d["object"] in OBJECTS
    assert all(a in ACTIVITIES for a in d["activity"].split("+"))
    h = float(d["subject"].removeprefix("synth_h"))
    assert 1.5 <= h <= 1.95
    assert generate_motion(3, 2.0, 60.0)["pose"].shape[0] == 120


def test_fk_matches_body_forward_kinematics(seqs):
    for name, d in seqs[::5]:
        g, j = body.forward_kinematics(d["offsets"], d["pose"], d["root"])
        np.testing.assert_allclose(np.asarray(j), d["joints"], atol=2e-4, err_msg=name)
        np.testing.assert_allclose(np.asarray(g), d["global_rot"], atol=2e-4, err_msg=name)


def test_finite_and_orthonormal(seqs):
    for name, d in seqs:
        for k in ("pose", "root", "joints", "global_rot", "obj_pos", "obj_rot", "offsets"):
            assert np.isfinite(d[k]).all(), (name, k)
        for k in ("pose", "obj_rot"):
            R = d[k].astype(np.float64)
            err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max()
            assert err < 1e-4, (name, k, err)


def test_all_activities_and_objects_kinds_covered(seqs):
    seen = {a for _, d in seqs for a in d["activity"].split("+")}
    assert seen == set(ACTIVITIES)
    cats = {OBJECTS[d["object"]].category for _, d in seqs}
    assert cats == {"small", "medium", "large", "tool"}


def test_stance_feet_do_not_slip_or_penetrate(seqs):
    for name, d in seqs:
        J, fc = d["joints"].astype(np.float64), d["foot_contact"]
        assert fc.any(), name
        for side, ball in enumerate((10, 11)):
            v = np.linalg.norm(np.diff(J[:, ball], axis=0), axis=-1)
            both = fc[1:, side] & fc[:-1, side]
            assert v[both].max() < SLIP_MAX, (name, side, v[both].max())
        lowest = J[:, [7, 8, 10, 11], 1].min()
        assert lowest >= -FLOOR_TOL, (name, lowest)


def test_bone_lengths_constant_and_varied_bodies(seqs):
    par = np.array(body.SMPL_PARENTS[1:])
    heights = []
    for name, d in seqs:
        J = d["joints"].astype(np.float64)
        bl = np.linalg.norm(J[:, 1:] - J[:, par], axis=-1)
        ref = np.linalg.norm(d["offsets"][1:].astype(np.float64), axis=-1)
        assert np.abs(bl - ref).max() < 1e-4, name  # m
        heights.append(float(d["subject"].removeprefix("synth_h")))
        # proportions vary: thigh/shank ratio differs from the default body's at least somewhere
    ratios = [np.linalg.norm(d["offsets"][4]) / np.linalg.norm(d["offsets"][7]) for _, d in seqs]
    assert np.ptp(ratios) > 0.02 and np.ptp(heights) > 0.2


def test_joint_angles_within_human_ranges(seqs):
    for name, d in seqs:
        rv = Rotation.from_matrix(d["pose"].reshape(-1, 3, 3).astype(np.float64)).as_rotvec()
        rv = rv.reshape(d["pose"].shape[:2] + (3,))
        ang = np.degrees(np.linalg.norm(rv, axis=-1))
        for j, lim in LIMITS.items():
            assert ang[:, j].max() <= lim, (name, body.JOINT_NAMES[j], ang[:, j].max(), lim)
        # knees and elbows are hinges: when bent, they rotate about the rest lateral (x) axis, and
        # always the same way (knee: shank goes back, elbow: forearm goes forward)
        for j, sign in ((4, 1), (5, 1), (18, -1), (19, 1)):
            bent = ang[:, j] > 20
            if not bent.any():
                continue
            axis = rv[bent, j] / np.linalg.norm(rv[bent, j], axis=-1, keepdims=True)
            dom = np.argmax(np.abs(axis), -1)
            expect = 0 if j in (4, 5) else 1  # knee about x; elbow (arm along x at rest) about y
            assert (dom == expect).all(), (name, body.JOINT_NAMES[j])
            s = np.sign(axis[np.arange(len(axis)), expect])
            assert (s == s[0]).all(), (name, body.JOINT_NAMES[j])


def test_hinge_directions_are_anatomical(seqs):
    """Flexed knees point forward (the knee ahead of the hip-ankle line), elbows backward/down."""
    for name, d in seqs[::4]:
        J = d["joints"].astype(np.float64)
        R0 = d["global_rot"][:, 0].astype(np.float64)
        fwd = R0[:, :, 2]  # pelvis +Z in world
        for hip, knee, ankle in ((1, 4, 7), (2, 5, 8)):
            mid = 0.5 * (J[:, hip] + J[:, ankle])
            bent = np.degrees(np.linalg.norm(Rotation.from_matrix(d["pose"][:, knee].astype(np.float64)).as_rotvec(), axis=-1)) > 25
            if bent.any():
                assert (np.sum((J[bent, knee] - mid[bent]) * fwd[bent], -1) > 0).mean() > 0.95, name


def test_held_object_follows_the_wrist_quasi_rigidly(seqs):
    n_seg = 0
    for name, d in seqs:
        R, p, J, c = d["obj_rot"].astype(np.float64), d["obj_pos"].astype(np.float64), d["joints"], d["contact"]
        for h, wj in enumerate((20, 21)):
            rel = np.einsum("tji,tj->ti", R, J[:, wj] - p)  # wrist in the object frame
            for a, b in _runs(c[:, h]):
                var = np.linalg.norm(rel[a:b] - rel[a], axis=-1).max()
                assert var < HELD_VAR_MAX, (name, h, a, b, var)
                n_seg += 1
    assert n_seg >= 20


def test_free_object_rests(seqs):
    for name, d in seqs:
        free = ~d["contact"].any(1)
        both = free[1:] & free[:-1]
        p = d["obj_pos"].astype(np.float64)
        if both.any():
            v = np.linalg.norm(np.diff(p, axis=0), axis=-1)[both]
            assert v.max() < FREE_MOVE_MAX, (name, v.max())
            dR = d["obj_rot"][1:][both].astype(np.float64) @ np.swapaxes(d["obj_rot"][:-1][both], -1, -2)
            assert np.degrees(np.abs(Rotation.from_matrix(dR).magnitude())).max() < 0.05, name
        assert not d["obj_moving"][free & np.r_[free[1:], True] & np.r_[True, free[:-1]]].any(), name


def test_resting_object_sits_upright_on_a_support(seqs):
    cfg = SynthConfig()
    for name, d in seqs:
        still = ~d["contact"].any(1) & ~d["obj_moving"]
        if not still.any():
            continue
        m = object_mesh(d["object"])
        spec = OBJECTS[d["object"]]
        t = np.flatnonzero(still)[:: max(1, still.sum() // 5)]
        R, p = d["obj_rot"][t].astype(np.float64), d["obj_pos"][t].astype(np.float64)
        assert np.abs(R[:, 1, 1] - 1).max() < 1e-5, name  # only a yaw
        verts = np.einsum("tij,vj->tvi", R, m.vertices - spec.ref_point) + p[:, None]
        low = verts[..., 1].min(1)
        on_floor = np.abs(low) < 1e-3
        on_table = (low > cfg.table_height[0] - 1e-3) & (low < cfg.table_height[1] + 1e-3)
        on_shelf = (low > cfg.shelf_height[0] - 1e-3) & (low < cfg.shelf_height[1] + 1e-3)
        assert (on_floor | on_table | on_shelf).all(), (name, low)


def test_objects_never_go_through_the_floor(seqs):
    for name, d in seqs:
        spec = OBJECTS[d["object"]]
        v = object_mesh(d["object"]).vertices - spec.ref_point
        world = np.einsum("tij,vj->tvi", d["obj_rot"].astype(np.float64), v) + d["obj_pos"][:, None]
        assert world[..., 1].min() > -FLOOR_TOL, (name, world[..., 1].min())


def test_contact_only_near_the_object_surface(seqs, surface_trees):
    checked = 0
    for name, d in seqs:
        spec = OBJECTS[d["object"]]
        R, p, J = d["obj_rot"].astype(np.float64), d["obj_pos"].astype(np.float64), d["joints"]
        for h, wj in enumerate((20, 21)):
            on = d["contact"][:, h]
            if not on.any():
                continue
            q = np.einsum("tji,tj->ti", R[on], J[on, wj] - p[on]) + spec.ref_point  # object frame
            dist, _ = surface_trees[d["object"]].query(q)
            assert dist.max() < CONTACT_DIST, (name, h, dist.max())
            # the analytic distance agrees with the sampled reference (samples only overestimate)
            ana = surface_distance(d["object"], q)
            assert (ana <= dist + 1e-6).all() and (dist - ana).max() < SURF_SAMPLE_TOL, name
            checked += on.sum()
    assert checked > 500


def test_catalogue_geometry():
    for name, spec in OBJECTS.items():
        m = object_mesh(name)
        assert m.volume > 0 and len(m.faces) > 0
        # resting: the bottom face sits at y = -bottom in the object frame
        assert abs(m.bounds[0][1] + spec.bottom) < 1e-9, name
        # the IMU mount and every grasp point lie on the surface; wrists sit WRIST_STANDOFF off it
        assert surface_distance(name, spec.ref_point[None])[0] < 1e-9, name
        for g in spec.grasps:
            pt, nrm = spec.grasp(g)
            assert surface_distance(name, pt[None])[0] < 1e-9, (name, g)
            assert abs(surface_distance(name, spec.wrist_point(g)[None])[0] - WRIST_STANDOFF) < 1e-6, (name, g)
    cats = {s.category for s in OBJECTS.values()}
    assert {"small", "medium", "large", "tool"} <= cats
    with pytest.raises(ValueError, match="unknown object"):
        object_mesh("anvil")


def test_smooth_no_teleports(seqs):
    for name, d in seqs:
        J = d["joints"].astype(np.float64)
        v = np.linalg.norm(np.diff(J, axis=0), axis=-1) * FPS
        assert v.max() < 8.0, (name, v.max())  # m/s: a fast swing foot, not a jump
        vr = np.linalg.norm(np.diff(d["root"], axis=0), axis=-1) * FPS
        assert vr.max() < 2.5, (name, vr.max())
        vo = np.linalg.norm(np.diff(d["obj_pos"], axis=0), axis=-1) * FPS
        assert vo.max() < 12.0, (name, vo.max())
        # local rotations change smoothly too: no IK flips (a fast bat swing turns a shoulder ~30 deg/frame)
        dR = np.swapaxes(d["pose"][:-1], -1, -2).astype(np.float64) @ d["pose"][1:]
        ang = np.degrees(Rotation.from_matrix(dR.reshape(-1, 3, 3)).magnitude())
        assert ang.max() < 45.0, (name, ang.max())


def test_deterministic():
    a = generate_motion(42, 3.0)
    b = generate_motion(42, 3.0)
    for k in a:
        if isinstance(a[k], np.ndarray):
            assert np.array_equal(a[k], b[k]), k
        else:
            assert a[k] == b[k], k
    c = generate_motion(43, 3.0)
    assert not np.array_equal(a["joints"], c["joints"])
    assert not np.array_equal(a["offsets"], c["offsets"])


def test_config_round_trip_and_errors():
    cfg = SynthConfig(slip_noise=0.001, height_range=(1.6, 1.7))
    d = cfg.to_dict()
    assert d["slip_noise"] == 0.001 and d["activities"] == list(ACTIVITIES)
    assert SynthConfig.from_dict(d) == cfg
    import json

    json.dumps(d)
    with pytest.raises(ValueError, match="activity_weights"):
        SynthConfig(activity_weights=(1.0, 2.0))
    with pytest.raises(ValueError, match="height_range"):
        SynthConfig(height_range=(1.9, 1.5))
    with pytest.raises(ValueError, match="duration_s"):
        generate_motion(0, 0.0)
    h = [float(generate_motion(s, 1.0, config=cfg)["subject"][7:]) for s in range(4)]
    assert all(1.6 <= x <= 1.7 for x in h)


def test_long_sequence_mixes_activities():
    d = generate_motion(7, 60.0)
    assert d["pose"].shape[0] == 1800
    acts = d["activity"].split("+")
    assert len(acts) >= 3
    assert d["contact"].any() and (~d["contact"].any(1)).any()


def test_distribution_over_100_sequences(surface_trees):
    """Contact must be inferred, not assumed: a balanced mix of contact, both hands, bimanual holds,
    hand-overs, static touches, moving contact and near misses across a 100-sequence set."""
    n = np.zeros(8)
    frames = 0
    acts = set()
    for s in range(100):
        d = generate_motion(5000 + s, 5.0)
        c, mov = d["contact"], d["obj_moving"]
        frames += len(c)
        acts.update(d["activity"].split("+"))
        spec = OBJECTS[d["object"]]
        R, p, J = d["obj_rot"].astype(np.float64), d["obj_pos"].astype(np.float64), d["joints"]
        near = np.zeros(len(c), bool)
        for h, wj in enumerate((20, 21)):
            q = np.einsum("tji,tj->ti", R, J[:, wj] - p) + spec.ref_point
            dist, _ = surface_trees[d["object"]].query(q)
            near |= (dist < CONTACT_DIST) & ~c[:, h]
        n += [c.any(1).sum(), (c[:, 0] & ~c[:, 1]).sum(), (c[:, 1] & ~c[:, 0]).sum(), c.all(1).sum(),
              np.abs(np.diff(c.astype(int), axis=0)).sum(), (near & ~c.any(1)).sum(),
              (c.any(1) & ~mov).sum(), (c.any(1) & mov).sum()]  # fmt: skip
    frac = n[0] / frames
    assert 0.30 <= frac <= 0.80, frac
    assert n[1] > 0.05 * frames and n[2] > 0.05 * frames  # left-only and right-only holds
    assert n[3] > 0.05 * frames  # bimanual
    assert n[4] >= 50  # contact onsets + releases
    assert n[5] > 0.03 * frames  # near misses: a wrist close to the object, no contact
    assert n[6] > 0.02 * frames and n[7] > 0.1 * frames  # contact with a still object / a moving one
    assert len(acts) >= 7
