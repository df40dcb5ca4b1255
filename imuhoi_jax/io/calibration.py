"""Sensor-to-bone calibration from a still standing pose (T-pose or N-pose) at the start of a recording.

Model. A body sensor i reads R_i(t) = W B_i(t) D_i: B_i the global rotation of its bone
(``body.IMU_JOINTS_ORI``), D_i the fixed mounting (sensor frame in the bone frame), W an unknown
yaw between the import world (the vendor's earth frame turned Y-up, arbitrary heading) and the
body's world. During the still window the bones take the known calibration pose B_i^cal (facing
+Z), so with the window's mean orientations R̄_i:

- heading: W is the yaw of the pelvis sensor, taken from the swing-twist split of R̄_0 D_ref⁻¹
  about +Y (D_ref: the nominal pelvis mounting from ``pelvis_forward`` / ``pelvis_up``, default
  sensor axes = body axes). A still pose cannot tell the body's heading from a twist of the
  pelvis sensor about the vertical: the pelvis sensor may tilt freely on the body (its tilt is
  measured), but its twist about the vertical defines "forward" (docs/sensors.md).
- mounting: D_i = B_i^calᵀ Wᵀ R̄_i for the six body sensors (full 3-DoF, any mounting).
- accelerometer bias: b_i = mean_t R_i(t)ᵀ a_i(t) in the sensor frame (a still sensor's free
  acceleration is zero; this removes gravity-scale and bias errors such as the DOT's 9.64 m/s²).
- object: its frame is its IMU's frame; only the heading W applies. Its start position
  (``obj_pos``, metres in the calibrated world: origin on the floor under the pelvis, +Z the
  subject's facing, +X their left) gives S0's object position.

Applied (``apply_calibration``): R_i' = Wᵀ R_i D_iᵀ (bone orientation, the identity mounting the
model was trained with), a_i' = Wᵀ (a_i - R_i b_i); object R' = Wᵀ R, a' = Wᵀ (a - R b).
``initial_state`` gives S0: the calibration pose facing +Z at the origin, zero velocities.
"""

from __future__ import annotations


import numpy as np

from imuhoi_jax.model import body
from imuhoi_jax.io.data import read_json_source
from imuhoi_jax import rotations_np as rn

SCHEMA = "imuhoi-calibration-1"
POSES = ("tpose", "npose")
SENSORS = tuple(body.IMU_NAMES) + ("object",)
_AXIS = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}


def calibration_pose(name: str) -> np.ndarray:
    """Local joint rotations of the calibration pose, facing +Z. -> (24, 3, 3) float64.

    tpose: the SMPL rest pose (arms out sideways, palms down). npose: arms hanging down,
    palms facing the thighs (shoulders rotated ∓90° about the body's forward axis +Z).
    """
    if name not in POSES:
        raise ValueError(f"pose: expected one of {POSES}, found {name!r}")
    pose = np.tile(np.eye(3), (24, 1, 1))
    if name == "npose":
        pose[body.JOINT_NAMES.index("left_shoulder")] = rn.axis_rotation("Z", -np.pi / 2)
        pose[body.JOINT_NAMES.index("right_shoulder")] = rn.axis_rotation("Z", np.pi / 2)
    return pose


def _global_rotations(pose):
    g = [pose[0]]
    for j in range(1, 24):
        g.append(g[body.SMPL_PARENTS[j]] @ pose[j])
    return np.stack(g)


def bone_rotations(name: str) -> np.ndarray:
    """Global rotations of the six sensor bones in the calibration pose. -> (6, 3, 3)."""
    return _global_rotations(calibration_pose(name))[list(body.IMU_JOINTS_ORI)]


def nominal_mount(forward: str = "+z", up: str = "+y") -> np.ndarray:
    """The sensor-in-bone rotation of a sensor whose axis ``forward`` points along the body's
    forward (+Z) and ``up`` along its up (+Y) axis, e.g. ("-z", "+x") for a sensor on the lower
    back with its face outwards and its x axis up. -> (3, 3)."""
    if forward not in _AXIS or up not in _AXIS:
        raise ValueError(f"pelvis axes: expected two of {sorted(_AXIS)}, found {forward!r}, {up!r}")
    f, u = np.array(_AXIS[forward], float), np.array(_AXIS[up], float)
    if abs(f @ u) > 0:
        raise ValueError(f"pelvis axes: forward {forward} and up {up} must be different axes")
    # rows: the body axes x (left) = up x forward, y = up, z = forward, in sensor coordinates
    return np.stack([np.cross(u, f), u, f])


def _f64(seq, key):
    v = seq[key] if isinstance(seq, dict) else getattr(seq, key)
    return np.asarray(v, np.float64)


def _sensor_arrays(seq):
    """-> ori (T, 7, 3, 3), acc (T, 7, 3) float64 (6 body IMUs + object)."""
    ori = np.concatenate([_f64(seq, "imu_ori"), _f64(seq, "obj_imu_ori")[:, None]], 1)
    acc = np.concatenate([_f64(seq, "imu_acc"), _f64(seq, "obj_imu_acc")[:, None]], 1)
    return ori, acc


def calibrate(seq, pose: str = "tpose", seconds: float = 2.0, start_s: float = 0.0, pelvis_forward: str = "+z",
              pelvis_up: str = "+y", obj_pos=None, height: float = 1.75, max_motion_deg: float = 5.0,
              max_acc_std: float = 1.0) -> dict:  # fmt: skip
    """Calibration from the still window [start_s, start_s + seconds) of ``seq`` (a
    ``data.Sequence`` or a mapping with the four IMU arrays and ``fps``). -> calibration dict
    (``save_calibration`` writes it as JSON). ValueError when the window is too short, holds
    invalid samples, or a sensor moved (rotated more than ``max_motion_deg`` from its mean, or
    an acceleration standard deviation above ``max_acc_std`` m/s²)."""
    calibration_pose(pose)
    fps = float(seq["fps"] if isinstance(seq, dict) else seq.fps)
    ori, acc = _sensor_arrays(seq)
    T = ori.shape[0]
    f0, n = int(round(start_s * fps)), int(round(seconds * fps))
    if n < 2 or f0 < 0 or f0 + n > T:
        raise ValueError(f"calibration window {start_s:g} s + {seconds:g} s = frames [{f0}, {f0 + n}) does not fit "
                         f"the {T} frames ({T / fps:.2f} s) of the input; need at least 2 frames")  # fmt: skip
    R, A = ori[f0 : f0 + n], acc[f0 : f0 + n]
    stillness = {}
    for s, name in enumerate(SENSORS):
        if not (np.isfinite(R[:, s]).all() and np.isfinite(A[:, s]).all()):
            bad = int(np.flatnonzero(~np.isfinite(R[:, s]).all((1, 2)) | ~np.isfinite(A[:, s]).all(1))[0])
            raise ValueError(f"sensor '{name}' has no valid sample at frame {f0 + bad} inside the calibration window")
        Rbar = rn.mean_rotation(R[:, s])
        dev = float(rn.geodesic_deg(Rbar, R[:, s]).max())
        sd = float(A[:, s].std(0).max())
        stillness[name] = {"max_rotation_deg": round(dev, 3), "acc_std": round(sd, 4)}
        if dev > max_motion_deg or sd > max_acc_std:
            raise ValueError(f"sensor '{name}' moved during the calibration window (frames {f0}-{f0 + n - 1}): it "
                             f"turns up to {dev:.1f}° from its mean (limit {max_motion_deg:g}°), acceleration std "
                             f"{sd:.2f} m/s² (limit {max_acc_std:g}); stand still in the {pose} for {seconds:g} s "
                             "at the start, or choose the still part with --start")  # fmt: skip
    Rbar = np.stack([rn.mean_rotation(R[:, s]) for s in range(7)])
    D_ref = nominal_mount(pelvis_forward, pelvis_up)
    try:
        yaw = float(rn.yaw_of(Rbar[0] @ D_ref.T))
    except ValueError:
        raise ValueError("the pelvis sensor's nominal up axis points down: check --pelvis-forward / --pelvis-up") from None
    W = rn.axis_rotation("Y", yaw)
    B = bone_rotations(pose)
    mounts = np.einsum("sji,jk,skl->sil", B, W.T, Rbar[:6])  # B_iᵀ Wᵀ R̄_i
    bias = np.einsum("tsji,tsj->si", R, A) / n  # mean R_iᵀ a_i, sensor frame
    if obj_pos is not None:
        obj_pos = np.asarray(obj_pos, np.float64)
        if obj_pos.shape != (3,) or not np.isfinite(obj_pos).all():
            raise ValueError(f"obj_pos: expected 3 finite numbers (m), found {obj_pos.tolist()}")
    if not (np.isfinite(height) and 0.5 < height < 2.6):
        raise ValueError(f"height: expected a body height in metres (0.5-2.6), found {height}")
    return {
        "schema": SCHEMA, "pose": pose, "fps": fps, "start_s": f0 / fps, "seconds": n / fps, "frames": [f0, f0 + n],
        "heading_deg": float(np.degrees(yaw)), "world_from_import": W.T.tolist(),
        "pelvis_forward": pelvis_forward, "pelvis_up": pelvis_up,
        "mounts": {SENSORS[s]: mounts[s].tolist() for s in range(6)},
        "mount_angle_deg": {SENSORS[s]: float(rn.geodesic_deg(np.eye(3), mounts[s])) for s in range(6)},
        "acc_bias": {SENSORS[s]: bias[s].tolist() for s in range(7)},
        "obj_rot": (W.T @ Rbar[6]).tolist(), "obj_pos": None if obj_pos is None else obj_pos.tolist(),
        "height": float(height), "stillness": stillness,
    }  # fmt: skip


def save_calibration(calib: dict, path) -> None:
    from imuhoi_jax.io.checkpoint import write_json_atomic

    write_json_atomic(path, calib)


def _rot(src, key, v):
    a = np.asarray(v, np.float64)
    if a.shape != (3, 3) or not np.isfinite(a).all() or rn.orthonormality_error(a) > 1e-4 or np.linalg.det(a) < 0:
        raise ValueError(f"{src}: '{key}' is not a 3x3 rotation matrix")
    return a


def load_calibration(path_or_dict) -> dict:
    """Read and validate a calibration (JSON file or dict). -> dict with numpy arrays:
    world_from_import (3, 3), mounts (6, 3, 3), acc_bias (7, 3), obj_rot (3, 3), obj_pos (3,) or
    None, pose, height. ValueError naming the file and key on anything wrong."""
    c, src = read_json_source(path_or_dict, "calibration")
    if not isinstance(c, dict) or c.get("schema") != SCHEMA:
        found = c.get("schema") if isinstance(c, dict) else type(c).__name__
        raise ValueError(f"{src}: 'schema' is {found!r}, expected {SCHEMA!r} (write it with imuhoi calibrate)")
    try:
        out = {"pose": c["pose"], "height": float(c["height"]),
               "world_from_import": _rot(src, "world_from_import", c["world_from_import"]),
               "mounts": np.stack([_rot(src, f"mounts.{s}", c["mounts"][s]) for s in SENSORS[:6]]),
               "obj_rot": _rot(src, "obj_rot", c["obj_rot"])}  # fmt: skip
        bias = np.asarray([c["acc_bias"][s] for s in SENSORS], np.float64)
    except KeyError as e:
        raise ValueError(f"{src}: missing key {e}") from None
    except (TypeError, ValueError) as e:
        raise ValueError(f"{src}: {e}") from None
    if bias.shape != (7, 3) or not np.isfinite(bias).all():
        raise ValueError(f"{src}: 'acc_bias' must hold 3 finite numbers per sensor")
    calibration_pose(out["pose"])
    out["acc_bias"] = bias
    op = c.get("obj_pos")
    out["obj_pos"] = None if op is None else np.asarray(op, np.float64)
    if out["obj_pos"] is not None and (out["obj_pos"].shape != (3,) or not np.isfinite(out["obj_pos"]).all()):
        raise ValueError(f"{src}: 'obj_pos' must be 3 finite numbers or null")
    return out


def apply_calibration(seq, calib, acc_bias: bool = True) -> dict:
    """Calibrated IMU arrays (module docstring). seq: ``data.Sequence`` or mapping with the four
    IMU arrays; calib: ``load_calibration`` result or dict / path. -> {"imu_acc" (T, 6, 3),
    "imu_ori" (T, 6, 3, 3), "obj_imu_acc" (T, 3), "obj_imu_ori" (T, 3, 3)} float32 (NaN stays NaN)."""
    c = calib if isinstance(calib, dict) and isinstance(calib.get("mounts"), np.ndarray) else load_calibration(calib)
    ori, acc = _sensor_arrays(seq)
    Wt = c["world_from_import"]
    mounts = np.concatenate([c["mounts"], np.eye(3)[None]], 0)  # the object keeps its IMU frame
    if acc_bias:
        acc = acc - np.einsum("tsij,sj->tsi", ori, c["acc_bias"])
    o = np.einsum("ij,tsjk,slk->tsil", Wt, ori, mounts)
    a = acc @ Wt.T
    o, a = o.astype(np.float32), a.astype(np.float32)
    return {"imu_acc": a[:, :6], "imu_ori": o[:, :6], "obj_imu_acc": a[:, 6], "obj_imu_ori": o[:, 6]}


def initial_state(calib, obj_pos=None):
    """S0 for a recording that starts in the calibration pose: that pose facing +Z with the pelvis
    at its rest height above the origin, zero velocities, the body of the calibration's height,
    the object at ``obj_pos`` (default: the calibration's) with its calibrated orientation.
    -> ``inputs.InitState``."""
    import jax.numpy as jnp

    from imuhoi_jax.model import inputs

    c = calib if isinstance(calib, dict) and isinstance(calib.get("mounts"), np.ndarray) else load_calibration(calib)
    op = c["obj_pos"] if obj_pos is None else np.asarray(obj_pos, np.float64)
    if op is None:
        raise ValueError("the calibration has no object start position: pass --obj-pos X Y Z (to imuhoi calibrate "
                         "or here): metres, origin on the floor under the pelvis, +Z forward, +X the subject's left")  # fmt: skip
    base = inputs.init_from_calibration(op, height=c["height"], obj_rot=c["obj_rot"])
    pose = calibration_pose(c["pose"]).astype(np.float32)
    _, joints = body.forward_kinematics(base.offsets, pose, base.root)
    return base.replace(pose=jnp.asarray(pose), joints=jnp.asarray(joints, jnp.float32))


# ----------------------------------------------------------------------------------- synthetic checks


def random_mounts(rng, max_deg: float = 45.0, min_deg: float = 10.0) -> np.ndarray:
    """Six random sensor-in-bone rotations for checks: the pelvis a pure tilt (swing about a
    horizontal axis; its twist defines forward), the others about any axis; angles uniform in
    [min_deg, max_deg]. -> (6, 3, 3)."""
    ax = rng.normal(size=(6, 3))
    ax[0, 1] = 0.0
    ax /= np.linalg.norm(ax, axis=1, keepdims=True)
    ang = np.radians(rng.uniform(min_deg, max_deg, 6))
    K = np.zeros((6, 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -ax[:, 2], ax[:, 1], -ax[:, 0]
    K -= np.swapaxes(K, 1, 2)
    a = ang[:, None, None]
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * (K @ K)


def simulate_still_pose(pose: str, mounts, heading: float, seconds: float = 2.5, fps: float = 30.0, seed: int = 0,
                        sway_deg: float = 0.3, acc_sigma: float = 0.05, acc_bias: float = 0.05):  # fmt: skip
    """IMU readings of a subject holding the calibration pose (facing +Z, every joint swaying by
    ``sway_deg``), sensors mounted with ``mounts`` (6, 3, 3), seen from a world turned by
    ``heading`` (rad) about +Y; sensor-frame accelerometer bias (std ``acc_bias``) and white
    noise. -> (dict of the four IMU arrays + fps, bias (7, 3))."""
    rng = np.random.default_rng(seed)
    T = int(round(seconds * fps))
    aa = rng.normal(size=(T, 24, 3)) * np.radians(sway_deg)
    K = np.zeros((T, 24, 3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -aa[..., 2], aa[..., 1], -aa[..., 0]
    K -= np.swapaxes(K, -1, -2)
    sway = np.eye(3) + K + 0.5 * K @ K  # second order: |angle| < 1°
    pose_t = rn.orthonormalize(calibration_pose(pose)[None] @ sway)
    B = np.stack([_global_rotations(p) for p in pose_t])[:, list(body.IMU_JOINTS_ORI)]
    W = rn.axis_rotation("Y", heading)
    ori = W @ B @ np.asarray(mounts, np.float64)
    obj = np.broadcast_to(W @ rn.axis_rotation("Y", 0.4), (T, 3, 3))
    b = rng.normal(size=(7, 3)) * acc_bias
    R7 = np.concatenate([ori, obj[:, None]], 1)
    acc = np.einsum("tsij,tsj->tsi", R7, b[None] + rng.normal(size=(T, 7, 3)) * acc_sigma)
    return {"fps": fps, "imu_ori": ori, "imu_acc": acc[:, :6], "obj_imu_ori": obj.copy(), "obj_imu_acc": acc[:, 6]}, b
