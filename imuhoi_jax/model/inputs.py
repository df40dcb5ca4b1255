"""Input preparation for the IMU-HOI model: raw sensor frames, network features, the initial state.

Three pytrees (``flax.struct.dataclass``):

- ``Frame``: raw sensor samples, as in a schema-1 file (DESIGN section 2): ``imu_acc (..., 6, 3)``
  world free acceleration m/s², ``imu_ori (..., 6, 3, 3)`` sensor-to-world, ``obj_acc (..., 3)``,
  ``obj_ori (..., 3, 3)``. A sequence has a leading T axis, a streaming sample has none.
- ``Inputs``: what ``model.run`` reads, one row per frame: the pelvis-normalised body features
  (54, ``features.body_imu_features``), the world-frame body features (54, for the hand-velocity
  head and the forearm inputs of the contact head and the FK branches), the object features (9),
  the object orientation increment ΔR_O as axis-angle (3, ``geometry.rotation_increment``), the
  (held) raw orientations and object acceleration, and the invalid-frame flags.
- ``InitState``: the frame-0 state S0 of the paper's Eq. (1) {pose_0, p_root(0), R_O(0), p_O(0)}
  plus what the model needs besides: the body's rest ``offsets`` (for FK), world joints, and
  frame-0 velocities. Built by ``init_from_ground_truth`` or ``init_from_calibration``.

Bad samples. A sensor's sample is *invalid* when any of its acc / orientation entries is NaN or
Inf, or its orientation is not a rotation (max |RᵀR - I| > ``ORTHO_TOL``, e.g. an all-zero matrix
from a dropped packet). ``check_inputs`` raises a ValueError naming the first bad frame and the
sensor (``body.IMU_NAMES`` or ``"object"``). ``make_inputs`` (and ``model.step``) always *hold*
the last valid sample of each sensor (before the first valid one: the sensor's rest value derived
from S0, zero acceleration) so that NaN never reaches the network state; the affected frames are
flagged in ``invalid_frame``.
"""

from __future__ import annotations

from typing import Mapping

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from imuhoi_jax.model import body, features
from imuhoi_jax import geometry, rotations_np

SENSOR_NAMES = tuple(body.IMU_NAMES) + ("object",)  # the 7 sensors, index 6 = object IMU
ORTHO_TOL = 0.1  # orientation samples further than this from a rotation are invalid


# ----------------------------------------------------------------------------------- pytrees
@struct.dataclass
class Frame:
    """Raw sensor sample(s). imu_acc (..., 6, 3), imu_ori (..., 6, 3, 3), obj_acc (..., 3),
    obj_ori (..., 3, 3); world frame, m/s², sensor-to-world rotations."""

    imu_acc: jax.Array
    imu_ori: jax.Array
    obj_acc: jax.Array
    obj_ori: jax.Array


@struct.dataclass
class Inputs:
    """Per-frame network inputs of one sequence (T frames; add a leading batch axis with vmap).

    body (T, 54) pelvis-normalised body IMU features (DESIGN 3); body_world (T, 54) world-frame
    body features; obj (T, 9) object IMU features (acc / acc_scale, 6D); obj_drot (T, 3) ΔR_O
    axis-angle aa(R_tᵀ R_{t-1}), 0 at t = 0; imu_ori (T, 6, 3, 3) and obj_ori (T, 3, 3) the held
    raw orientations; obj_acc (T, 3) held raw object acceleration in m/s²; invalid_frame (T,) bool;
    invalid_sensor (T, 7) bool (order ``SENSOR_NAMES``).
    """

    body: jax.Array
    body_world: jax.Array
    obj: jax.Array
    obj_drot: jax.Array
    imu_ori: jax.Array
    obj_ori: jax.Array
    obj_acc: jax.Array
    invalid_frame: jax.Array
    invalid_sensor: jax.Array

    @property
    def n_frames(self) -> int:
        return self.body.shape[-2]


@struct.dataclass
class InitState:
    """The initial state S0 (paper Eq. 1) and the body it belongs to. All float32 arrays:

    pose (24, 3, 3) local joint rotations of frame 0; root (3,) pelvis position, world;
    offsets (24, 3) rest offsets of the body (FK; row 0 = pelvis rest position);
    joints (24, 3) world joint positions of frame 0; joint_vel (24, 3) world joint velocities of
    frame 0, m/s; obj_pos (3,) object reference point, world; obj_rot (3, 3) object orientation
    (object IMU frame to world); obj_vel (3,) object velocity, m/s.
    """

    pose: jax.Array
    root: jax.Array
    offsets: jax.Array
    joints: jax.Array
    joint_vel: jax.Array
    obj_pos: jax.Array
    obj_rot: jax.Array
    obj_vel: jax.Array


def stack_trees(trees):
    """Stack equal-structured pytrees along a new leading axis (a batch for ``vmap(run)``)."""
    return jax.tree.map(lambda *x: jnp.stack(x), *trees)


# ------------------------------------------------------------------------------ array access
def _get(seq, key, default=None):
    """seq[key] for a mapping (np.load result, dict) or getattr for a ``data.Sequence``."""
    if isinstance(seq, Mapping) or hasattr(seq, "files"):
        return seq[key] if key in seq else default
    v = getattr(seq, key, default)
    return default if v is None else v


def _require(seq, key):
    v = _get(seq, key)
    if v is None:
        raise ValueError(f"the sequence has no '{key}' (needed here); keys: {_keys(seq)}")
    return np.asarray(v)


def _keys(seq):
    if isinstance(seq, Mapping) or hasattr(seq, "files"):
        return sorted(getattr(seq, "files", None) or seq.keys())
    return sorted(k for k in vars(seq) if getattr(seq, k, None) is not None)


_SHAPES = {"imu_acc": (6, 3), "imu_ori": (6, 3, 3), "obj_imu_acc": (3,), "obj_imu_ori": (3, 3)}


def frames_from_arrays(seq) -> Frame:
    """Schema-1 arrays (a mapping or a ``data.Sequence``) -> ``Frame`` with a leading T axis.

    Checks presence, shapes and a common T (ValueError naming the key); not the values.
    """
    arrs, T = {}, None
    for key, tail in _SHAPES.items():
        a = _get(seq, key)
        if a is None:
            raise ValueError(f"input is missing '{key}' (expected shape (T, {', '.join(map(str, tail))}))")
        a = np.asarray(a)
        if a.ndim != len(tail) + 1 or a.shape[1:] != tail:
            raise ValueError(f"'{key}': expected shape (T, {', '.join(map(str, tail))}), found {a.shape}")
        if T is None:
            T = a.shape[0]
        elif a.shape[0] != T:
            raise ValueError(f"'{key}': {a.shape[0]} frames, but 'imu_acc' has {T}")
        arrs[key] = a
    if T == 0:
        raise ValueError("input has 0 frames")
    return Frame(
        imu_acc=jnp.asarray(arrs["imu_acc"], jnp.float32),
        imu_ori=jnp.asarray(arrs["imu_ori"], jnp.float32),
        obj_acc=jnp.asarray(arrs["obj_imu_acc"], jnp.float32),
        obj_ori=jnp.asarray(arrs["obj_imu_ori"], jnp.float32),
    )


# ------------------------------------------------------------------------------ validity
def _rot_ok(R):
    finite = jnp.all(jnp.isfinite(R), axis=(-1, -2))
    Rs = jnp.where(finite[..., None, None], R, jnp.eye(3, dtype=R.dtype))
    return finite & (geometry.orthonormality_error(Rs) <= ORTHO_TOL)


def sensor_valid(frame: Frame):
    """Per-sensor validity. -> (..., 7) bool, order ``SENSOR_NAMES`` (6 body IMUs, object)."""
    body_ok = jnp.all(jnp.isfinite(frame.imu_acc), -1) & _rot_ok(frame.imu_ori)
    obj_ok = jnp.all(jnp.isfinite(frame.obj_acc), -1) & _rot_ok(frame.obj_ori)
    return jnp.concatenate([body_ok, obj_ok[..., None]], -1)


# one program instead of ~40 eager ops, each compiled on its own (1.2 s of a 5 s `imuhoi infer`)
_sensor_valid_jit = jax.jit(sensor_valid)


def check_inputs(seq, start_frame: int = 0) -> None:
    """Raise ValueError at the first invalid sample, naming the frame index and the sensor.

    seq: schema-1 arrays (mapping / ``data.Sequence``) or a ``Frame`` with a leading T axis.
    start_frame is added to the reported index (for frames checked one at a time).
    """
    frames = seq if isinstance(seq, Frame) else frames_from_arrays(seq)
    f = jax.tree.map(np.asarray, frames)
    T = f.imu_acc.shape[0]
    bad_acc = np.concatenate([~np.isfinite(f.imu_acc).all(-1), ~np.isfinite(f.obj_acc).all(-1)[:, None]], 1)
    valid = np.asarray(_sensor_valid_jit(frames)).reshape(T, 7)
    if valid.all():
        return
    t, s = map(int, np.argwhere(~valid)[0])
    ori = f.obj_ori[t] if s == 6 else f.imu_ori[t, s]
    if bad_acc[t, s]:
        what = "non-finite acceleration (NaN/Inf)" + (" (a missing sample?)" if np.isnan(ori).all() else "")
    elif not np.isfinite(ori).all():
        what = "non-finite orientation (NaN/Inf)"
    else:
        err = float(np.abs(ori.T @ ori - np.eye(3)).max())
        what = f"an orientation that is not a rotation (max |R^T R - I| = {err:.3g} > {ORTHO_TOL})"
    kind = "object IMU" if s == 6 else f"body IMU {s}"
    raise ValueError(
        f"invalid input at frame {t + start_frame}: sensor '{SENSOR_NAMES[s]}' ({kind}) has {what}; "
        "pass on_invalid='hold' (CLI: --on-invalid hold) to hold the last valid sample instead"
    )


def fallback_frame(init: InitState) -> Frame:
    """The sample a sensor holds before its first valid one: zero acceleration, the orientation
    of its bone (body IMUs, from S0's pose by FK) or the object orientation of S0."""
    grot, _ = body.forward_kinematics(init.offsets, init.pose, init.root)
    return Frame(
        imu_acc=jnp.zeros(grot.shape[:-3] + (6, 3), jnp.float32),
        imu_ori=grot[..., body.IMU_JOINTS_ORI, :, :],
        obj_acc=jnp.zeros(init.obj_pos.shape, jnp.float32),
        obj_ori=jnp.asarray(init.obj_rot, jnp.float32),
    )


def _split_sensors(frame: Frame):
    """Frame -> (acc (..., 7, 3), ori (..., 7, 3, 3))."""
    acc = jnp.concatenate([frame.imu_acc, frame.obj_acc[..., None, :]], -2)
    ori = jnp.concatenate([frame.imu_ori, frame.obj_ori[..., None, :, :]], -3)
    return acc, ori


def _join_sensors(acc, ori) -> Frame:
    return Frame(imu_acc=acc[..., :6, :], imu_ori=ori[..., :6, :, :], obj_acc=acc[..., 6, :], obj_ori=ori[..., 6, :, :])


def hold_step(frame: Frame, last_valid: Frame):
    """One frame of the hold: invalid sensors take ``last_valid``. -> (held Frame, valid (7,))."""
    valid = sensor_valid(frame)
    acc, ori = _split_sensors(frame)
    lacc, lori = _split_sensors(last_valid)
    acc = jnp.where(valid[..., None], acc, lacc)
    ori = jnp.where(valid[..., None, None], ori, lori)
    return _join_sensors(acc, ori), valid


def hold_sequence(frames: Frame, fallback: Frame):
    """Forward-fill invalid samples per sensor over time (the offline twin of ``hold_step``).

    frames: (T, ...) Frame; fallback: an unbatched Frame. -> (held Frame, valid (T, 7)).
    """
    valid = sensor_valid(frames)  # (T, 7)
    T = valid.shape[0]
    idx = jax.lax.cummax(jnp.where(valid, jnp.arange(T)[:, None], -1), axis=0)  # last valid frame
    acc, ori = _split_sensors(frames)
    facc, fori = _split_sensors(fallback)
    sens = jnp.arange(7)[None, :]
    safe = jnp.maximum(idx, 0)
    have = (idx >= 0)
    acc = jnp.where(have[..., None], acc[safe, sens], facc[None])
    ori = jnp.where(have[..., None, None], ori[safe, sens], fori[None])
    return _join_sensors(acc, ori), valid


# ------------------------------------------------------------------------------ features
def frame_features(frame: Frame, prev_obj_ori, acc_scale: float):
    """Network features of (held) sample(s); broadcasts over leading axes.

    prev_obj_ori: (..., 3, 3) the previous frame's object orientation (the same one at t = 0).
    -> dict body (..., 54), body_world (..., 54), obj (..., 9), obj_drot (..., 3).
    """
    return {
        "body": features.body_imu_features(frame.imu_acc, frame.imu_ori, acc_scale),
        "body_world": features.body_imu_features_world(frame.imu_acc, frame.imu_ori, acc_scale),
        "obj": features.object_imu_features(frame.obj_acc, frame.obj_ori, acc_scale),
        "obj_drot": geometry.matrix_to_axis_angle(geometry.relative_rotation(frame.obj_ori, prev_obj_ori)),
    }


def inputs_from_held(held: Frame, valid, prev_obj_ori, acc_scale: float) -> Inputs:
    f = frame_features(held, prev_obj_ori, acc_scale)
    return Inputs(
        body=f["body"], body_world=f["body_world"], obj=f["obj"], obj_drot=f["obj_drot"],
        imu_ori=held.imu_ori, obj_ori=held.obj_ori, obj_acc=held.obj_acc,
        invalid_frame=~jnp.all(valid, -1), invalid_sensor=~valid,
    )  # fmt: skip


def make_inputs(frames: Frame, init: InitState, acc_scale: float) -> Inputs:
    """Raw frames (T, ...) -> Inputs, holding invalid samples (pure jnp; jit/vmap-able)."""
    held, valid = hold_sequence(frames, fallback_frame(init))
    prev = jnp.concatenate([held.obj_ori[:1], held.obj_ori[:-1]], 0)
    return inputs_from_held(held, valid, prev, acc_scale)


def prepare_inputs(seq, cfg, init: InitState, on_invalid: str = "error") -> Inputs:
    """Schema-1 arrays (mapping / ``data.Sequence``) -> ``Inputs`` for ``model.run``.

    Checks shapes and that the file's ``fps`` (if given) equals ``cfg.fps``; with
    ``on_invalid="error"`` raises at the first invalid sample (``check_inputs``), with ``"hold"``
    holds the last valid sample and flags the frame.
    """
    if on_invalid not in ("error", "hold"):
        raise ValueError(f"on_invalid: expected 'error' or 'hold', found {on_invalid!r}")
    fps = _get(seq, "fps")
    if fps is not None and abs(float(np.asarray(fps)) - cfg.fps) > 1e-3:
        raise ValueError(f"'fps': the model runs at {cfg.fps} fps, the input is at {float(np.asarray(fps))} fps "
                         "(resample it first; the dataset converters do)")  # fmt: skip
    frames = frames_from_arrays(seq)
    if on_invalid == "error":
        check_inputs(frames)
    return _make_inputs_jit(frames, init, float(cfg.acc_scale))


_make_inputs_jit = jax.jit(make_inputs, static_argnums=2)  # one compilation instead of ~100 eager ops


# ------------------------------------------------------------------------------ initial state
def _f32(x):
    return jnp.asarray(np.asarray(x, np.float32))


def object_imu_mount(obj_rot, obj_imu_ori) -> np.ndarray:
    """The object IMU's mount (sensor frame in the object frame) from a sequence's ground truth:
    the rotation nearest (SVD) to the mean of obj_rot[t]ᵀ obj_imu_ori[t] over the frames where
    both are rotations (finite, within ``ORTHO_TOL``); identity when none is.
    obj_rot, obj_imu_ori: (T, 3, 3) -> (3, 3) numpy float64."""
    R = np.asarray(obj_rot, np.float64)
    S = np.asarray(obj_imu_ori, np.float64)
    ok = np.ones(R.shape[0], bool)
    for X in (R, S):
        fin = np.isfinite(X).all((-1, -2))
        ok &= fin & (rotations_np.orthonormality_error(np.where(fin[:, None, None], X, 0.0)) <= ORTHO_TOL)
    if not ok.any():
        return np.eye(3)
    return rotations_np.mean_rotation(np.swapaxes(R[ok], -1, -2) @ S[ok])


def init_from_ground_truth(seq, frame: int = 0, velocities: str = "zero", height: float = 1.75) -> InitState:
    """S0 from the ground truth of frame ``frame`` (training windows, evaluation).

    seq: mapping / ``data.Sequence`` with ``pose``, ``root``, ``obj_pos``, ``obj_imu_ori`` and
    optionally ``offsets`` (else ``body.default_offsets(height)``), ``joints`` (else FK of
    pose/root), ``obj_rot``, ``fps``.
    ``obj_rot`` of S0 is in the model's object frame, the object IMU's: with ``obj_rot`` it is
    obj_rot[frame] @ M, M (3, 3) = ``object_imu_mount(obj_rot, obj_imu_ori)`` (the mount, its
    miscalibration included, from the whole sequence); without it, obj_imu_ori[frame].
    velocities: ``"zero"`` (default; what a calibration gives, so training and live use see the
    same kind of S0) or ``"backward"``: (x[frame] - x[frame - 1]) * fps from the ground truth
    (zero at frame 0, where no earlier frame exists; causal).
    """
    if velocities not in ("zero", "backward"):
        raise ValueError(f"velocities: expected 'zero' or 'backward', found {velocities!r}")
    pose = _require(seq, "pose")
    T = pose.shape[0]
    if not -T <= frame < T:
        raise ValueError(f"frame {frame} out of range for a sequence of {T} frames")
    frame = frame % T
    offsets = _get(seq, "offsets")
    offsets = body.default_offsets(height) if offsets is None else np.asarray(offsets, np.float32)
    if offsets.shape != (24, 3):
        raise ValueError(f"'offsets': expected shape (24, 3), found {offsets.shape}")
    root = _require(seq, "root")
    joints = _get(seq, "joints")
    if joints is None:
        _, jts = body.forward_kinematics(offsets, pose[frame], root[frame])
        joints_t = np.asarray(jts)
        joints_prev = np.asarray(body.forward_kinematics(offsets, pose[frame - 1], root[frame - 1])[1]) if frame else joints_t
    else:
        joints = np.asarray(joints)
        joints_t, joints_prev = joints[frame], joints[max(frame - 1, 0)]
    obj_pos = _require(seq, "obj_pos")
    obj_rot = _get(seq, "obj_rot")
    obj_ori = _require(seq, "obj_imu_ori")
    if obj_rot is None:
        obj_rot_t = obj_ori[frame]
    else:
        obj_rot_t = np.asarray(obj_rot)[frame] @ object_imu_mount(obj_rot, obj_ori)
    fps = float(np.asarray(_get(seq, "fps", 30.0)))
    if velocities == "backward" and frame > 0:
        joint_vel = (joints_t - joints_prev) * fps
        obj_vel = (obj_pos[frame] - obj_pos[frame - 1]) * fps
    else:
        joint_vel, obj_vel = np.zeros((24, 3)), np.zeros(3)
    return InitState(
        pose=_f32(pose[frame]), root=_f32(root[frame]), offsets=_f32(offsets), joints=_f32(joints_t),
        joint_vel=_f32(joint_vel), obj_pos=_f32(obj_pos[frame]), obj_rot=_f32(obj_rot_t), obj_vel=_f32(obj_vel),
    )  # fmt: skip


def heading_rotation(R):
    """The yaw-only part (rotation about world +Y) of R (3, 3): the body's facing direction
    (its +Z axis) projected onto the floor. -> (3, 3) numpy."""
    R = np.asarray(R, np.float64)
    fwd = R[:, 2].copy()
    fwd[1] = 0.0
    n = np.linalg.norm(fwd)
    if n < 1e-6:  # facing straight up/down: use the sideways axis instead
        side = R[:, 0].copy()
        side[1] = 0.0
        yaw = np.arctan2(-side[2], side[0])
    else:
        yaw = np.arctan2(fwd[0], fwd[2])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], np.float32)


def init_from_calibration(obj_pos, height: float = 1.75, offsets=None, obj_rot=None, root_xz=(0.0, 0.0),
                          heading=None) -> InitState:  # fmt: skip
    """S0 for live use without ground truth: the calibration rest state.

    The subject stands in the rest pose (all local rotations identity except the pelvis, which
    takes ``heading``: a (3, 3) rotation, e.g. ``heading_rotation(imu_ori[0, 0])``, default facing
    +Z) at ``root_xz`` on the floor, with zero velocities. obj_pos (3,) is the object position the
    user measured (or its resting place); obj_rot (3, 3) defaults to identity (pass the object
    IMU's frame-0 orientation). offsets (24, 3) default to ``body.default_offsets(height)``; the
    root height is the body's pelvis rest height ``offsets[0, 1]``.
    """
    offsets = body.default_offsets(height) if offsets is None else np.asarray(offsets, np.float32)
    if offsets.shape != (24, 3):
        raise ValueError(f"offsets: expected shape (24, 3), found {offsets.shape}")
    obj_pos = np.asarray(obj_pos, np.float32)
    if obj_pos.shape != (3,) or not np.isfinite(obj_pos).all():
        raise ValueError(f"obj_pos: expected 3 finite numbers, found {obj_pos!r}")
    obj_rot = np.eye(3, dtype=np.float32) if obj_rot is None else np.asarray(obj_rot, np.float32)
    if obj_rot.shape != (3, 3):
        raise ValueError(f"obj_rot: expected shape (3, 3), found {obj_rot.shape}")
    pose = np.tile(np.eye(3, dtype=np.float32), (24, 1, 1))
    if heading is not None:
        pose[0] = np.asarray(heading, np.float32)
    root = np.array([root_xz[0], offsets[0, 1], root_xz[1]], np.float32)
    _, joints = body.forward_kinematics(offsets, pose, root)
    return InitState(
        pose=_f32(pose), root=_f32(root), offsets=_f32(offsets), joints=jnp.asarray(joints, jnp.float32),
        joint_vel=jnp.zeros((24, 3), jnp.float32), obj_pos=_f32(obj_pos), obj_rot=_f32(obj_rot),
        obj_vel=jnp.zeros(3, jnp.float32),
    )  # fmt: skip
