"""Tiny OMOMO / BEHAVE / IMHD² datasets written in the real on-disk formats, with known motion.

Each writer returns the ground truth it wrote (source frame, source rate) so that tests can
compute the converted values independently: numpy / scipy maths here, nothing from
``imuhoi_jax.io.convert``.

- OMOMO: joblib-dumped dicts {index: sequence} in ``train_diffusion_manip_seq_joints24.p`` /
  ``test_diffusion_manip_seq_joints24.p``, Z-up, 30 fps, meshes in ``captured_objects/``.
- BEHAVE: ``sequences/<name>/{info.json, smpl_fit_all.npz, object_fit_all.npz}`` (or without
  the ``sequences`` level), 't0003.000'-style frame_times, the object stream deliberately
  offset (starts later, ends earlier, one frame missing in one recording), ``objects/`` meshes,
  ``split.json``; camera frame (y down).
- IMHD²: ``ground_truth/<date>/<seq>/<motion>/gt_<part>_<start>_<end>.pkl`` (plain pickles),
  multi-part with part ids 9 / 10 (so name order != start order), end = -1, a gap, 60 fps,
  real object IMU in ``imu_preprocessed/`` (with gravity in the acceleration), templates in
  ``object_templates/``; date 20230910 is Z-up, date 20230911 X-up.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from imuhoi_jax.model.body import SMPL_PARENTS, default_offsets

# --------------------------------------------------------------------------------------------
# numpy references


def rot_x(a):
    a = np.asarray(a, float)
    return Rotation.from_euler("x", a.reshape(-1, 1)).as_matrix().reshape(a.shape + (3, 3))


def rot_y(a):
    a = np.asarray(a, float)
    return Rotation.from_euler("y", a.reshape(-1, 1)).as_matrix().reshape(a.shape + (3, 3))


def rot_z(a):
    a = np.asarray(a, float)
    return Rotation.from_euler("z", a.reshape(-1, 1)).as_matrix().reshape(a.shape + (3, 3))


def aa_of(R):
    return Rotation.from_matrix(np.asarray(R).reshape(-1, 3, 3)).as_rotvec().reshape(np.shape(R)[:-2] + (3,))


def mat_of(aa):
    return Rotation.from_rotvec(np.asarray(aa).reshape(-1, 3)).as_matrix().reshape(np.shape(aa)[:-1] + (3, 3))


def fk_np(offsets, local, root):
    """Reference FK over the SMPL tree. local: (T, 24, 3, 3), root: (T, 3) -> (global, joints)."""
    T = local.shape[0]
    g = np.zeros((T, 24, 3, 3))
    p = np.zeros((T, 24, 3))
    g[:, 0], p[:, 0] = local[:, 0], root
    for j in range(1, 24):
        q = SMPL_PARENTS[j]
        g[:, j] = g[:, q] @ local[:, j]
        p[:, j] = p[:, q] + g[:, q] @ offsets[j]
    return g, p


def box_mesh(half, center=(0.0, 0.0, 0.0)):
    """(vertices (8, 3), faces (12, 3)) of an axis-aligned box."""
    import trimesh

    m = trimesh.creation.box(extents=2 * np.asarray(half, float))
    return np.asarray(m.vertices) + np.asarray(center), np.asarray(m.faces)


def write_mesh(path, vertices, faces):
    import trimesh

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(vertices, faces, process=False).export(str(path))


def lowpass121(x):
    """[1, 2, 1] / 4 along time, edges replicated."""
    pad = np.concatenate([x[:1], x, x[-1:]], 0)
    return 0.25 * pad[:-2] + 0.5 * pad[1:-1] + 0.25 * pad[2:]


# --------------------------------------------------------------------------------------------
# OMOMO

OMOMO_FPS = 30.0
OMOMO_T2J = np.array([0.02, -0.01, -0.9])  # root = trans - trans2joint: pelvis 0.9 m above trans
CARRY = (20, 45)  # frames [20, 45): the box rides with the right wrist in sub1_largebox_000


def _omomo_body(T, seed, speed, yaw_rate):
    rng = np.random.default_rng(seed)
    t = np.arange(T) / OMOMO_FPS
    yaw = yaw_rate * t
    R0 = rot_z(yaw) @ rot_x(np.pi / 2)  # stands the Y-up SMPL body up in the Z-up world
    trans = np.stack([speed * t, 0.3 * speed * t, np.full(T, 0.03)], 1)
    amp, freq, ph = rng.uniform(0.05, 0.25, (21, 3)), rng.uniform(0.3, 1.2, (21, 3)), rng.uniform(0, 6, (21, 3))
    body = amp * np.sin(2 * np.pi * freq * t[:, None, None] + ph)  # (T, 21, 3)
    return aa_of(R0), body.reshape(T, 63), trans


def _omomo_fk(seq):
    T = seq["trans"].shape[0]
    local = np.tile(np.eye(3), (T, 24, 1, 1))
    local[:, 0] = mat_of(seq["root_orient"])
    local[:, 1:22] = mat_of(seq["pose_body"].reshape(T, 21, 3))
    return fk_np(seq["rest_offsets"], local, seq["trans"] - seq["trans2joint"])


def _omomo_seq(name, T, seed, gender, speed=0.5, yaw_rate=0.3, still=False):
    ro, pb, trans = _omomo_body(T, seed, speed, yaw_rate)
    if still:
        pb = np.zeros_like(pb)
    offsets = default_offsets(1.7).astype(np.float64)
    return {"seq_name": name, "gender": gender, "betas": np.random.default_rng(seed).normal(0, 1, (1, 16)),
            "trans": trans, "root_orient": ro, "pose_body": pb, "rest_offsets": offsets,
            "trans2joint": OMOMO_T2J.copy()}


def _set_object(seq, com, rot, scale, mesh_center):
    """obj_trans such that the mesh centre (mesh coordinates) lands on com."""
    T = len(com)
    seq["obj_com_pos"] = com
    seq["obj_rot"] = rot
    seq["obj_scale"] = np.full(T, scale)
    seq["obj_trans"] = (com - scale * np.einsum("tij,j->ti", rot, mesh_center))[:, :, None]


def write_omomo(root) -> dict:
    """Write the OMOMO fixture under ``root`` -> {seq_name: sequence dict as written}."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    mesh_c = np.array([0.01, 0.02, -0.015])
    seqs = {}

    # carry: the box rests, rides with the right wrist for CARRY frames, rests again
    s = _omomo_seq("sub1_largebox_000", 60, 1, "male")
    _, joints = _omomo_fk(s)
    a, b = CARRY
    yaw = np.arange(60) / OMOMO_FPS * 0.3
    held = np.clip(np.arange(60), a, b - 1)
    com = joints[held, 21] + np.array([0.0, -0.06, 0.02])
    _set_object(s, com, rot_z(yaw[held]), 1.0, mesh_c)
    seqs[s["seq_name"]] = s

    # circle: the box circles 1.5 m away from a standing body; no contact
    s = _omomo_seq("sub3_smallbox_001", 60, 3, np.array("female"), speed=0.0, yaw_rate=0.0, still=True)
    t = np.arange(60) / OMOMO_FPS
    w, r, c = 2.0, 0.3, np.array([0.2, 1.6, 1.0])
    com = c + r * np.stack([np.cos(w * t), np.sin(w * t), np.zeros(60)], 1)
    _set_object(s, com, rot_z(w * t), 1.1, mesh_c)
    seqs[s["seq_name"]] = s

    for name, seed in (("sub2_monitor_000", 2), ("sub4_largebox_002", 4), ("sub5_smallbox_003", 5),
                       ("sub17_smallbox_000", 17)):
        s = _omomo_seq(name, 40, seed, "female" if seed % 2 else "male")
        com = np.tile([1.0, 1.0, 0.4], (40, 1))
        _set_object(s, com, np.tile(rot_z(0.3), (40, 1, 1)), 1.0, mesh_c)
        seqs[name] = s

    # two-part vacuum, test subject
    s = _omomo_seq("sub16_vacuum_000", 45, 16, "male")
    com = np.tile([0.8, -0.5, 0.7], (45, 1)) + np.linspace(0, 0.2, 45)[:, None] * [1, 0, 0]
    _set_object(s, com, np.tile(np.eye(3), (45, 1, 1)), 1.0, mesh_c)
    s["obj_bottom_trans"] = (com - [0, 0, 0.6])[:, :, None]
    s["obj_bottom_rot"] = np.tile(rot_z(0.1), (45, 1, 1))
    s["obj_bottom_scale"] = np.ones(45)
    seqs[s["seq_name"]] = s

    import joblib

    train = {i: s for i, s in enumerate(v for k, v in seqs.items() if not k.startswith(("sub16", "sub17")))}
    test = {i: s for i, s in enumerate(v for k, v in seqs.items() if k.startswith(("sub16", "sub17")))}
    joblib.dump(train, root / "train_diffusion_manip_seq_joints24.p")
    joblib.dump(test, root / "test_diffusion_manip_seq_joints24.p")

    objs = root / "captured_objects"
    for name, half in (("largebox", (0.05, 0.05, 0.05)), ("smallbox", (0.04, 0.04, 0.04))):
        v, f = box_mesh(half, mesh_c)
        write_mesh(objs / f"{name}_cleaned_simplified.obj", v, f)
    v, f = box_mesh((0.02, 0.02, 0.5), mesh_c)
    write_mesh(objs / "vacuum_cleaned_simplified_top.obj", v, f)
    v, f = box_mesh((0.15, 0.1, 0.05))
    write_mesh(objs / "vacuum_cleaned_simplified_bottom.obj", v, f)
    return seqs


def omomo_reference(seq):
    """Expected Y-up values of an OMOMO sequence: {root, joints, global_rot, obj_pos, obj_rot}."""
    C = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float)  # (x, y, z) -> (x, z, -y)
    g, p = _omomo_fk(seq)
    return {"joints": p @ C.T, "root": (seq["trans"] - seq["trans2joint"]) @ C.T,
            "global_rot": C @ g, "obj_pos": seq["obj_com_pos"] @ C.T, "obj_rot": C @ seq["obj_rot"], "C": C}


# --------------------------------------------------------------------------------------------
# BEHAVE

BEHAVE_FPS = 30.0
BEHAVE_T0 = 3.0  # first frame time, s
BEHAVE_OBJ_LAG = (5, 3)  # the object stream starts 5 frames later and ends 3 earlier
BEHAVE_MISSING = {"Date01_Sub01_boxsmall_hand_part2": 40}  # object frame missing at human index 40
BEHAVE_RECORDINGS = {  # name: (frames, gender, object, split.json entry or None)
    "Date01_Sub01_boxsmall_hand": (70, "male", "boxsmall", "train"),
    "Date01_Sub01_boxsmall_hand_part2": (100, "male", "boxsmall", None),
    "Date02_Sub02_chairwood_sit": (400, "female", "chairwood", "test"),
    "Date03_Sub03_toolbox": (60, "female", "toolbox", "train"),
    "Date03_Sub04_boxsmall_lift": (60, "male", "boxsmall", "train"),
}
BOXSMALL_PLY_CENTER = np.array([0.02, -0.01, 0.03])


def frame_time_str(t):
    return f"t{t:08.3f}"


def behave_object_track(times):
    """Object position / rotation (camera frame) as a function of time (s)."""
    t = np.asarray(times, float) - BEHAVE_T0
    pos = np.stack([0.3 + 0.2 * t, 0.5 - 0.05 * np.sin(t), 2.0 + 0.1 * t], 1)
    rot = rot_y(-0.7 * t) @ rot_x(0.2)
    return pos, rot


def write_behave(root, sequences_level: bool = True, names=None) -> dict:
    """Write the BEHAVE fixture (30 fps params) -> {name: dict of what was written}."""
    root = Path(root)
    base = root / "sequences" if sequences_level else root
    names = names or list(BEHAVE_RECORDINGS)
    out = {}
    for i, name in enumerate(names):
        T, gender, cat, _ = BEHAVE_RECORDINGS[name]
        rng = np.random.default_rng(10 + i)
        th = BEHAVE_T0 + np.arange(T) / BEHAVE_FPS
        t = th - BEHAVE_T0
        R0 = rot_x(np.pi) @ rot_y(0.4 * t)  # upright in the y-down camera frame, turning
        poses = np.zeros((T, 52, 3))
        poses[:, 0] = aa_of(R0)
        poses[:, 1:22] = 0.2 * np.sin(2 * np.pi * rng.uniform(0.3, 1.0, (21, 3)) * t[:, None, None])
        poses[:, 22:] = rng.normal(0, 0.1, (30, 3))
        trans = np.stack([0.1 * t, np.full(T, 0.2), 2.5 + 0.05 * t], 1)
        betas = np.tile(rng.normal(0, 1, 10), (T, 1)) + rng.normal(0, 0.01, (T, 10))
        a, b = BEHAVE_OBJ_LAG
        oi = np.arange(a, T - b)
        if name in BEHAVE_MISSING:
            oi = oi[oi != BEHAVE_MISSING[name]]
        to = th[oi]
        opos, orot = behave_object_track(to)
        d = base / name
        d.mkdir(parents=True, exist_ok=True)
        np.savez(d / "smpl_fit_all.npz", poses=poses.reshape(T, 156), betas=betas, trans=trans,
                 frame_times=np.array([frame_time_str(x) for x in th]))
        np.savez(d / "object_fit_all.npz", angles=aa_of(orot), trans=opos,
                 frame_times=np.array([frame_time_str(x) for x in to]))
        with open(d / "info.json", "w") as f:
            json.dump({"gender": gender, "cat": cat, "config": "Date0x", "beta": betas[0].tolist()}, f)
        out[name] = {"poses": poses, "betas": betas, "trans": trans, "times": th, "obj_times": to,
                     "gender": gender, "cat": cat}
    objs = root / "objects"
    v, f = box_mesh((0.1, 0.08, 0.12), BOXSMALL_PLY_CENTER)
    write_mesh(objs / "boxsmall" / "boxsmall_f1000.ply", v, f)
    v2, f2 = box_mesh((0.1, 0.08, 0.12), BOXSMALL_PLY_CENTER + 0.05)  # full scan: other centre
    write_mesh(objs / "boxsmall" / "boxsmall.obj", np.concatenate([v2, v2[:3] + 0.3]), f2)
    v, f = box_mesh((0.25, 0.45, 0.25))
    write_mesh(objs / "chairwood" / "chairwood.obj", v, f)
    split = {"train": [n for n, r in BEHAVE_RECORDINGS.items() if r[3] == "train"],
             "test": [n for n, r in BEHAVE_RECORDINGS.items() if r[3] == "test"]}
    with open(root / "split.json", "w") as fh:
        json.dump(split, fh)
    return out


_REF_FORWARD = None


def reference_forward(model, betas, pose, trans, pad: int = 64):
    """body_model_forward on up to ``pad`` frames through one shared jit (path stripped and
    inputs padded, so every test file reuses one compilation). -> (vertices, joints) float64."""
    global _REF_FORWARD
    import jax

    from imuhoi_jax.model import body_model

    if _REF_FORWARD is None:
        _REF_FORWARD = jax.jit(lambda m, b, p, t: body_model.body_model_forward(m, b, p, t))
    n = len(pose)
    assert n <= pad
    b = np.zeros(model.n_betas, np.float32)
    b[: len(betas)] = betas
    P = np.zeros((pad,) + np.shape(pose)[1:], np.float32)
    T = np.zeros((pad, 3), np.float32)
    P[:n], T[:n] = pose, trans
    v, j = _REF_FORWARD(model.replace(path=""), b, P, T)
    return np.asarray(v, np.float64)[:n], np.asarray(j, np.float64)[:n]


def write_body_models(d, kinds=(("SMPLH_MALE.pkl", "pkl", 1), ("SMPLH_FEMALE.npz", "npz", 2))) -> dict:
    """Random SMPL-H model files (tests/body_model_fixtures.py) -> {file name: path}."""
    from body_model_fixtures import write_random_model

    d = Path(d)
    out = {}
    for fname, fmt, seed in kinds:
        p = d / fname
        p.parent.mkdir(parents=True, exist_ok=True)
        write_random_model(p, kind="smplh", fmt=fmt, seed=seed)
        out[fname] = p
    return out


# --------------------------------------------------------------------------------------------
# IMHD²

IMHD_FPS = 60.0
IMHD_MOUNT = rot_x(0.3) @ rot_z(-0.5)  # object IMU sensor frame in the object frame
IMHD_RECORDINGS = {
    # (date, seq, motion): [(part, start, end, frames)], up axis
    ("20230910", "20230910_af_bat", "swing1"): ([(9, 0, 99, 100), (10, 100, -1, 81)], "z"),
    ("20230911", "20230911_bz_pan", "stir"): ([(0, 0, -1, 120)], "x"),
    ("20230911", "20230911_bz_pan", "flip"): ([(0, 0, 59, 60), (1, 80, -1, 70)], "x"),
}
_UP_FROM = {"z": rot_x(np.pi / 2), "x": rot_z(-np.pi / 2)}  # SMPL +Y -> world up
_C_TO_Y = {"z": np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float),
           "x": np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float)}


def imhd_up_rotation(up):
    return _C_TO_Y[up]


def write_imhd(root) -> dict:
    """Write the IMHD² fixture -> {(date, seq, motion): concatenated source arrays}."""
    root = Path(root)
    out = {}
    for k, ((date, seq, motion), (parts, up)) in enumerate(IMHD_RECORDINGS.items()):
        rng = np.random.default_rng(30 + k)
        betas = rng.normal(0, 1, 16)
        upR = _UP_FROM[up]
        upv = upR @ np.array([0.0, 1.0, 0.0])
        recs = []
        for part, start, end, T in parts:
            f = start + np.arange(T)  # source frame numbers
            t = f / IMHD_FPS
            R0 = upR @ rot_y(0.5 * t)
            pose = np.zeros((T, 66))
            pose[:, :3] = aa_of(R0)
            pose[:, 3:] = 0.15 * np.sin(2 * np.pi * 0.7 * t[:, None] + np.arange(63) * 0.1)
            trans = np.outer(t, upR @ [0.2, 0.0, 0.1]) + 0.8 * upv  # walks horizontally
            w = 1.5
            opos = np.array([1.0, 0.5, 0.3]) + 0.8 * upv + 0.25 * (
                np.outer(np.cos(w * t), upR @ [1, 0, 0]) + np.outer(np.sin(w * t), upR @ [0, 0, 1]))
            orot = upR @ rot_y(w * t)
            gt = {"smplPose": pose, "smplHandPose": rng.normal(0, 0.1, (T, 90)),
                  "smplShape": np.tile(betas, (T, 1)) + rng.normal(0, 0.01, (T, 16)),
                  "smplTrans": trans, "objectRot": aa_of(orot), "objectTrans": opos}
            d = root / "ground_truth" / date / seq / motion
            d.mkdir(parents=True, exist_ok=True)
            with open(d / f"gt_{part}_{start}_{end}.pkl", "wb") as fh:
                pickle.dump(gt, fh)
            # analytic second derivative of opos, as an accelerometer with gravity (+g up)
            acc = 0.25 * -w**2 * (np.outer(np.cos(w * t), upR @ [1, 0, 0]) + np.outer(np.sin(w * t), upR @ [0, 0, 1]))
            imu = {"objectImuOri": aa_of(orot @ IMHD_MOUNT), "objectImuAcc": acc + 9.81 * upv}
            if motion == "swing1":
                di = root / "imu_preprocessed" / date / seq / motion
                di.mkdir(parents=True, exist_ok=True)
                with open(di / f"imu_{part}_{start}_{end}.pkl", "wb") as fh:
                    pickle.dump(imu, fh)
            recs.append({**gt, **imu, "frames": f, "start": start})
        out[(date, seq, motion)] = {"parts": recs, "up": up, "betas": betas}
    for obj, half in (("baseball", (0.03, 0.45, 0.03)), ("pan", (0.15, 0.03, 0.2))):
        v, f = box_mesh(half, (0.05, 0.1, -0.02))
        write_mesh(root / "object_templates" / obj / f"{obj}_simplified_transformed.obj", v, f)
    return out
