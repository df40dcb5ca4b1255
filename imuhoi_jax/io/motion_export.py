"""Motion exports of a prediction (``imuhoi infer`` output): BVH for Blender / Unity / MotionBuilder,
and a Rerun recording (.rrd) to scrub through in the Rerun viewer.

BVH (``write_bvh``): the SMPL-24 tree with the joint names ``body.JOINT_NAMES``, Y up, metres,
the rest pose = SMPL's zero pose (T-pose, facing +Z), the root offset zero, so that the root's
position channels are the predicted pelvis position in world and every joint's rotation channels
(order Z, Y, X: R_local = R_Z R_Y R_X, degrees) its predicted local rotation. Bone offsets are
recovered from the prediction itself (``offsets_from_motion``: joints = FK(offsets, pose, root)
holds for every frame, so the offset of joint j is the mean over frames of G_parentᵀ (p_j - p_parent))
unless given. Leaf joints (feet, head, hands) end in an End Site 10 cm along the bone.
In Blender: File > Import > Motion Capture (.bvh), scale 1, forward -Z / up Y as in the
importer's defaults for Y-up files (docs/sensors.md).

Rerun (``write_rrd``, needs the optional ``rerun-sdk``: ``pip install 'imuhoi-jax[rerun]'``): on a
"frame" sequence timeline and a "time" duration timeline, ``world/pred/skeleton`` (bones as line
strips, joints as points), ``world/pred/object`` (the object's bounding box at the fused position,
oriented by the object IMU when the input sequence is given), ``world/pred/object_branches/*``
(the FK-left, FK-right and IMU hypotheses), and time series ``plots/contact/{left,right}``,
``plots/gate/{fk_left,fk_right,imu}``, ``plots/object_<axis>/{fused,fk_left,fk_right,imu}``; with
a ground-truth sequence the same under ``world/gt`` and ``plots/*/gt``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from imuhoi_jax.model import body
from imuhoi_jax import rotations_np as rn

BVH_ORDER = "ZYX"


def _global_rotations(pose):
    """(T, 24, 3, 3) local -> global (float64)."""
    g = [pose[:, 0]]
    for j in range(1, 24):
        g.append(g[body.SMPL_PARENTS[j]] @ pose[:, j])
    return np.stack(g, 1)


def offsets_from_motion(pose, joints):
    """Bone offsets that reproduce ``joints`` by FK of ``pose``. pose (T, 24, 3, 3) local;
    joints (T, 24, 3) world. -> (offsets (24, 3), max FK residual in m); row 0 = joints[0, 0]."""
    pose, joints = np.asarray(pose, np.float64), np.asarray(joints, np.float64)
    G = _global_rotations(pose)
    par = list(body.SMPL_PARENTS[1:])
    d = joints[:, 1:] - joints[:, par]  # (T, 23, 3)
    local = np.einsum("tjik,tji->tjk", G[:, par], d)  # G_parᵀ d
    off = np.concatenate([joints[:1, 0], local.mean(0)], 0)
    resid = float(np.abs(local - off[None, 1:]).max()) if len(local) else 0.0
    return off, resid


def _motion_arrays(pred, offsets=None):
    for k in ("pose", "root"):
        if k not in pred:
            raise ValueError(f"the prediction has no '{k}' (keys: {sorted(pred)}); export needs pose and root")
    pose = np.asarray(pred["pose"], np.float64)
    root = np.asarray(pred["root"], np.float64)
    T = pose.shape[0] if pose.ndim == 4 else -1
    if pose.shape != (T, 24, 3, 3) or root.shape != (T, 3) or T < 1:
        raise ValueError(f"'pose' {pose.shape} / 'root' {root.shape}: expected (T, 24, 3, 3) and (T, 3), T >= 1")
    if not (np.isfinite(pose).all() and np.isfinite(root).all()):
        raise ValueError("'pose' / 'root' hold non-finite values")
    if offsets is None:
        if "offsets" in pred:
            offsets = np.asarray(pred["offsets"], np.float64)
        elif "joints" in pred:
            offsets, resid = offsets_from_motion(pose, pred["joints"])
            if resid > 1e-3:
                raise ValueError(f"'joints' is not FK of 'pose' with fixed bones (residual {resid:.3g} m); "
                                 "pass the body's offsets (--input SEQ.npz with 'offsets')")  # fmt: skip
        else:
            offsets = body.default_offsets()
    offsets = np.asarray(offsets, np.float64)
    if offsets.shape != (24, 3):
        raise ValueError(f"offsets: expected shape (24, 3), found {offsets.shape}")
    return pose, root, offsets


def write_bvh(pred, path, fps: float | None = None, offsets=None) -> None:
    """Write ``pred`` (a mapping with ``pose`` (T, 24, 3, 3) local, ``root`` (T, 3), and
    ``joints`` (T, 24, 3) or ``offsets`` (24, 3)) as BVH (module docstring), atomically; the text
    itself is ``bvh_file.smpl_clip`` + ``bvh_file.write_bvh``, the inverse of the project's BVH importer."""
    import os

    from imuhoi_jax.io import bvh_file

    pose, root, off = _motion_arrays(pred, offsets)
    fps = float(pred.get("fps", 30.0) if fps is None else fps)
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps: expected a positive number, found {fps}")
    clip = bvh_file.smpl_clip(off, pose, root, fps, order=BVH_ORDER)
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        bvh_file.write_bvh(tmp, clip)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


# ----------------------------------------------------------------------------------- Rerun

BONES = [(body.SMPL_PARENTS[j], j) for j in range(1, 24)]
_COLORS = {"pred": (170, 90, 220), "gt": (60, 110, 220), "obj_pred": (240, 150, 40), "obj_gt": (90, 180, 90)}


def rerun_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("rerun") is not None


def _box_local(object_name):
    """Object-frame bounding box of the catalogue mesh, relative to the IMU reference point.
    -> (centre (3,), half sizes (3,))."""
    from imuhoi_jax.io.export import object_vertices_faces

    v, _ = object_vertices_faces(object_name or "")
    lo, hi = v.min(0), v.max(0)
    return (lo + hi) / 2, (hi - lo) / 2


def _arr(d, k):
    if d is None:
        return None
    v = d.get(k) if isinstance(d, dict) else getattr(d, k, None)
    return None if v is None else np.asarray(v, np.float64)


def write_rrd(pred, path, seq=None, fps: float | None = None) -> None:
    """Write a Rerun recording of ``pred`` (mapping, ``imuhoi infer`` keys), with the ground truth
    and object orientation of ``seq`` (``data.Sequence`` / mapping, optional) beside it."""
    if not rerun_available():
        raise RuntimeError("the .rrd export needs rerun-sdk, which is not installed: pip install 'imuhoi-jax[rerun]' "
                           "(or pip install rerun-sdk)")  # fmt: skip
    import rerun as rr

    J = _arr(pred, "joints")
    if J is None or J.ndim != 3 or J.shape[1:] != (24, 3):
        raise ValueError("the prediction needs 'joints' (T, 24, 3)")
    T = J.shape[0]
    fps = float(pred.get("fps", 30.0) if fps is None else fps)
    for k in ("obj_pos", "obj_pos_fk_left", "obj_pos_fk_right", "obj_pos_imu", "contact_prob", "gate_weights"):
        v = _arr(pred, k)
        if v is not None and v.shape[0] != T:
            raise ValueError(f"prediction key '{k}' has {v.shape[0]} frames, 'joints' {T}")
    if seq is not None and _arr(seq, "imu_acc") is not None and _arr(seq, "imu_acc").shape[0] != T:
        raise ValueError(f"the sequence has {_arr(seq, 'imu_acc').shape[0]} frames, the prediction {T}")
    name = str(getattr(seq, "object", "") if seq is not None and not isinstance(seq, dict) else (seq or {}).get("object", ""))
    centre, half = _box_local(name)
    obj_rot = _arr(seq, "obj_rot")
    if obj_rot is None:
        obj_rot = _arr(seq, "obj_imu_ori")  # the object frame is its IMU's frame
    if obj_rot is not None and not np.isfinite(obj_rot).all():
        obj_rot = None
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    rec = rr.RecordingStream("imuhoi", recording_id=path.stem)
    rec.save(str(tmp))
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Y_UP, static=True)
    frames = np.arange(T)
    times = rr.TimeColumn("frame", sequence=frames), rr.TimeColumn("time", duration=frames / fps)

    def scalars(entity, values):
        if values is not None:
            rec.send_columns(entity, indexes=times, columns=rr.Scalars.columns(scalars=np.asarray(values, np.float64)))

    gt_J = _arr(seq, "joints")
    views = [("pred", J, _arr(pred, "obj_pos"))]
    if gt_J is not None:
        views.append(("gt", gt_J, _arr(seq, "obj_pos")))
    for t in range(T):
        rec.set_time("frame", sequence=t)
        rec.set_time("time", duration=t / fps)
        for tag, joints, opos in views:
            jt = joints[t]
            rec.log(f"world/{tag}/skeleton", rr.LineStrips3D([jt[[a, b]] for a, b in BONES], colors=_COLORS[tag],
                                                            radii=0.01))  # fmt: skip
            rec.log(f"world/{tag}/joints", rr.Points3D(jt, colors=_COLORS[tag], radii=0.015))
            if opos is not None:
                R = obj_rot[t] if obj_rot is not None else np.eye(3)
                rec.log(f"world/{tag}/object", rr.Boxes3D(centers=[opos[t] + R @ centre], half_sizes=[half],
                                                          quaternions=[_xyzw(R)], colors=_COLORS[f"obj_{tag}"]))  # fmt: skip
        for k, lab in (("obj_pos_fk_left", "fk_left"), ("obj_pos_fk_right", "fk_right"), ("obj_pos_imu", "imu")):
            v = _arr(pred, k)
            if v is not None:
                rec.log(f"world/pred/object_branches/{lab}", rr.Points3D(v[t : t + 1], radii=0.02))
    cp = _arr(pred, "contact_prob")
    if cp is not None:
        scalars("plots/contact/left", cp[:, 0])
        scalars("plots/contact/right", cp[:, 1])
    gc = _arr(seq, "contact")
    if gc is not None:
        scalars("plots/contact/left_gt", gc[:, 0])
        scalars("plots/contact/right_gt", gc[:, 1])
    gw = _arr(pred, "gate_weights")
    if gw is not None:
        for i, lab in enumerate(("fk_left", "fk_right", "imu")):
            scalars(f"plots/gate/{lab}", gw[:, i])
    for i, ax in enumerate("xyz"):
        for k, lab in (("obj_pos", "fused"), ("obj_pos_fk_left", "fk_left"), ("obj_pos_fk_right", "fk_right"),
                       ("obj_pos_imu", "imu")):  # fmt: skip
            v = _arr(pred, k)
            scalars(f"plots/object_{ax}/{lab}", None if v is None else v[:, i])
        g = _arr(seq, "obj_pos")
        scalars(f"plots/object_{ax}/gt", None if g is None else g[:, i])
    rec.flush()
    rec.disconnect()
    tmp.replace(path)


def _xyzw(R):
    q = rn.matrix_to_quat(R)
    return [q[1], q[2], q[3], q[0]]
