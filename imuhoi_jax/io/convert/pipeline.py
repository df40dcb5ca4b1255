"""One recording -> one schema-1 sequence (``convert_motion``): resample, rotate to Y-up, build the
skeleton, move the floor to y = 0, synthesise the IMUs (or keep a real object IMU), label."""

from __future__ import annotations

import dataclasses

import numpy as np

from imuhoi_jax.model import body
from imuhoi_jax.io import data
from imuhoi_jax.motion import imu
from imuhoi_jax.io.convert.axes import detect_up_axis, floor_height, forward_kinematics_np, matrix_to_rotvec, orthonormalize, rest_pelvis_height, rotvec_to_matrix, up_axis_rotation  # fmt: skip
from imuhoi_jax.io.convert.body_imus import ModelCache, model_help, model_motion
from imuhoi_jax.io.convert.contact import contact_labels, foot_contact_labels, surface_distance
from imuhoi_jax.io.convert.records import ConvertOptions, Motion, ObjectPart
from imuhoi_jax.io.convert.resample import Resampler


def _remove_gravity(acc, mode: str, name: str, notes: list):
    g = 9.81
    med = float(np.median(acc[:, 1])) if len(acc) else 0.0
    if mode == "keep":
        return acc
    if mode == "remove":
        shift = g if med >= 0 else -g
    elif abs(med) > g / 2:
        shift = g if med > 0 else -g
    else:
        return acc
    notes.append(f"{name}: object IMU acceleration held gravity (median vertical "
                 f"{med:+.2f} m/s²); removed")
    out = acc.copy()
    out[:, 1] -= shift
    return out


def convert_motion(m: Motion, opts: ConvertOptions, models: ModelCache | None = None,
                   default_floor: str = "auto"):
    """Convert one `Motion` into a validated `data.Sequence`. -> (Sequence, info dict)."""
    notes: list = []
    T0 = m.n_frames
    if T0 < 2:
        raise ValueError(f"{m.name}: only {T0} frame(s)")
    rs = Resampler(T0, m.fps, opts.fps)
    fps = opts.fps
    obj_pos = rs.positions(m.obj_pos, "obj_pos")
    obj_rot = rs.rotations(m.obj_rot, "obj_rot")
    parts = [ObjectPart(np.asarray(p.vertices, np.float64), rs.rotations(p.rot), rs.positions(p.trans),
                        None if p.scale is None else rs.positions(p.scale)) for p in m.parts]
    smpl = None
    if m.smpl is not None:
        s = m.smpl
        pose_aa = np.asarray(s.pose, np.float64)
        if rs.step is None:  # interpolate the rotations, then back to axis-angle
            Rm = rs.rotations(rotvec_to_matrix(pose_aa))
            pose_aa = matrix_to_rotvec(Rm)
        else:
            pose_aa = pose_aa[rs.i0]
        smpl = dataclasses.replace(s, pose=pose_aa, trans=rs.positions(s.trans, "trans"))

    # up axis
    up = opts.up_axis or m.up or "auto"
    if up == "auto":
        if m.pose is not None:
            R0 = np.asarray(m.pose, np.float64)[:, 0]
        else:
            R0 = rotvec_to_matrix(np.asarray(m.smpl.pose, np.float64)[:, 0])
        up = detect_up_axis(R0)
        notes.append(f"{m.name}: up axis detected as {up}")
    C = up_axis_rotation(up)

    # skeleton
    imu_pos, min_h, model_file = None, None, None
    if m.pose is not None:
        if m.offsets is None or m.root is None:
            raise ValueError(f"{m.name}: a skeleton needs offsets, pose and root")
        pose = rs.rotations(m.pose, "pose")
        pose[:, 0] = C @ pose[:, 0]
        root = rs.positions(m.root, "root") @ C.T
        offsets = np.array(m.offsets, np.float64)
        offsets[0] = (0.0, rest_pelvis_height(offsets), 0.0)
        if smpl is not None and models is not None:  # mesh for the IMU vertices only
            mm = model_motion(models, smpl, C, m.dataset, m.name)
            notes += mm["notes"]
            model_file = mm["model_file"]
            shift = root - mm["root"]  # the dataset's skeleton rules; the mesh follows its pelvis
            if mm["imu_pos"] is not None:
                imu_pos = mm["imu_pos"] + shift[:, None]
                min_h = mm["min_height"] + shift[:, 1]
    elif smpl is not None:
        if models is None:
            raise ValueError(model_help(m.dataset or "this dataset", smpl.kinds[0], smpl.gender))
        mm = model_motion(models, smpl, C, m.dataset, m.name)
        notes += mm["notes"]
        model_file = mm["model_file"]
        pose, root, offsets = mm["pose"], mm["root"], mm["offsets"]
        imu_pos = mm["imu_pos"]
        if imu_pos is not None:
            min_h = mm["min_height"]
    else:
        raise ValueError(f"{m.name}: no human motion (neither a skeleton nor SMPL parameters)")
    global_rot, joints = forward_kinematics_np(offsets, pose, root)
    if m.pose is None and smpl is not None:
        dev = float(np.max(np.abs(joints - mm["joints"])))
        if dev > 2e-3:
            raise ValueError(f"{m.name}: FK of the model's rest offsets departs {dev * 100:.2f} cm from "
                             "the model's joints (a non-tree model?)")

    obj_pos = obj_pos @ C.T
    obj_rot = orthonormalize(C @ obj_rot)
    parts = [ObjectPart(p.vertices, C @ p.rot, p.trans @ C.T, p.scale) for p in parts]

    # floor
    floor = opts.floor or default_floor
    dy = 0.0
    if floor == "auto":
        if min_h is not None:
            dy = floor_height(min_h, True)
        else:
            dy = floor_height(joints[:, [7, 8, 10, 11], 1].min(-1), False)
        up_shift = np.array([0.0, dy, 0.0])
        root, joints, obj_pos = root - up_shift, joints - up_shift, obj_pos - up_shift
        if imu_pos is not None:
            imu_pos = imu_pos - up_shift
        parts = [ObjectPart(p.vertices, p.rot, p.trans - up_shift, p.scale) for p in parts]

    # IMUs
    imus = imu.synthesize_imus(global_rot, joints, obj_pos, obj_rot, fps)
    if imu_pos is not None:
        imus["imu_acc"] = imu.synthesize_acceleration(imu_pos, fps)
    obj_imu_src = "synthesized"
    if m.obj_imu_acc is not None and not opts.synth_object_imu:
        acc = rs.signal(m.obj_imu_acc, "obj_imu_acc") @ C.T
        imus["obj_imu_acc"] = _remove_gravity(acc, opts.obj_imu_gravity, m.name, notes).astype(np.float32)
        imus["obj_imu_ori"] = orthonormalize(C @ rs.rotations(m.obj_imu_ori, "obj_imu_ori")).astype(np.float32)
        obj_imu_src = "real"

    # labels
    cfg = opts.labels
    wrists = joints[:, list(body.HAND_JOINTS)]
    if parts:
        dist, thr = surface_distance(wrists, parts), cfg.contact_dist
    else:
        dist = np.linalg.norm(wrists - obj_pos[:, None], axis=-1)
        thr = cfg.contact_dist + cfg.no_mesh_radius
        notes.append(f"{m.name}: no object mesh; contact distance taken to the object's reference "
                     f"point with threshold {thr:.2f} m")
    contact, moving = contact_labels(wrists, obj_pos, obj_rot, dist, fps, cfg, thr)
    foot = foot_contact_labels(joints, fps, cfg)

    arrays = dict(imus)
    arrays.update(fps=float(fps), pose=pose, root=root, joints=joints, offsets=offsets, obj_pos=obj_pos,
                  obj_rot=obj_rot, contact=contact, foot_contact=foot, obj_moving=moving,
                  name=m.name, dataset=m.dataset, object=m.object, subject=m.subject, activity=m.activity)
    seq = data.sequence_from_arrays(arrays, source=f"{m.dataset} {m.name}")
    info = {"source_frames": T0, "source_fps": float(m.fps), "n_frames": seq.n_frames, "up_axis": up,
            "floor_shift_m": round(dy, 6), "object_imu": obj_imu_src,
            "body_imu_positions": "mesh vertices" if imu_pos is not None else "joints",
            "object_mesh": bool(parts), "body_model": model_file,
            "contact_frames": [int(c) for c in contact.sum(0)], **m.info}
    if notes:
        info["notes"] = notes
    return seq, info
