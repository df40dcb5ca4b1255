"""IMU synthesis and the IMU noise model (DESIGN section 3).

Synthesis: free acceleration (world frame, gravity removed) from position tracks by the smoothed
second difference of TransPose, orientation = bone (or object) global rotation times a mounting
rotation. Noise: a physically read error model of an orientation-estimating IMU, in numpy
(``apply_noise``, seeded, for synthetic test data) and in JAX (``augment_imu_jax``, traceable, for
training augmentation). Both use the same `NoiseConfig`.

Noise model, per sensor i and frame t (all terms off at zero):
  E_ti   = R_y(θ_ti) · exp([ω_ti]×)           orientation-estimate error: heading random walk θ
                                               about world Y and white tilt/yaw noise ω;
  R̃_ti  = E_ti · R_ti · D_i                   D_i: fixed sensor-to-bone misalignment;
  ã_ti   = E_ti (a_ti - g) + g + b_ti + n_ti   the sensor's specific force rotated by the wrong
                                               orientation (gravity leaks in through tilt error),
                                               b: bias (initial offset + random walk), n: white.
Then dropouts (a sample repeats the previous one) and NaN samples (robustness tests only).
Misalignment does not change the acceleration: the sensor's own orientation is estimated right,
only the assumed sensor-to-bone mounting is wrong.
"""

from __future__ import annotations

import dataclasses
import numbers

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax.model import body
from imuhoi_jax import geometry

GRAVITY = np.array([0.0, -9.81, 0.0])  # DESIGN section 1, m/s²


# ----------------------------------------------------------------------------------- synthesis


def synthesize_acceleration(p, fps: float, n: int = 4):
    """Free acceleration from positions by the smoothed second difference (DESIGN section 3).

    p: (T, ..., 3) positions (m), time first. -> (T, ..., 3) m/s²:
      a[t] = (p[t-n] + p[t+n] - 2 p[t]) · fps² / n²   for n <= t < T-n,
      a[t] = (p[t-1] + p[t+1] - 2 p[t]) · fps²        for 1 <= t < n and T-n <= t < T-1,
      a[0] = a[T-1] = 0.
    With T < 2n + 1 every inner frame uses the n = 1 difference; T < 3 gives all zeros.
    numpy in -> numpy float32 out (computed in float64); a JAX array (or tracer) in -> JAX out.
    """
    n = int(n)
    if n < 1:
        raise ValueError(f"synthesize_acceleration: n is {n}, expected an integer >= 1")
    if not fps > 0:
        raise ValueError(f"synthesize_acceleration: fps is {fps}, expected > 0")
    is_jax = isinstance(p, jax.Array)
    xp = jnp if is_jax else np
    p = jnp.asarray(p, jnp.float32) if is_jax else np.asarray(p, np.float64)
    if p.ndim < 1:
        raise ValueError("synthesize_acceleration: p needs a leading time axis, got a scalar")
    T = p.shape[0]
    f2 = float(fps) ** 2
    a = xp.zeros_like(p)
    if T >= 3:
        a1 = (p[:-2] + p[2:] - 2.0 * p[1:-1]) * f2
        a = xp.concatenate([a[:1], a1, a[:1]], 0)
    if n > 1 and T >= 2 * n + 1:
        an = (p[: T - 2 * n] + p[2 * n :] - 2.0 * p[n : T - n]) * (f2 / n**2)
        a = xp.concatenate([a[:n], an, a[T - n :]], 0)
    return a if is_jax else a.astype(np.float32)


def sensor_orientation(bone_rot, mount_rot=None):
    """Sensor-to-world orientation = bone_rot @ mount_rot (mount: sensor frame in the bone frame).

    bone_rot: (..., 3, 3); mount_rot: (..., 3, 3) broadcastable, or None (= identity). -> (..., 3, 3).
    """
    if mount_rot is None:
        return bone_rot
    return bone_rot @ mount_rot


def _as_rot(name, R, shape):
    R = np.asarray(R, np.float64)
    if R.shape != shape:
        raise ValueError(f"synthesize_imus: {name} has shape {R.shape}, expected {shape}")
    err = np.max(np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)))
    if not np.isfinite(err) or err >= 1e-3 or np.any(np.linalg.det(R) <= 0):
        raise ValueError(f"synthesize_imus: {name} is not a rotation (max |RᵀR - I| = {err:.3g})")
    return R


def synthesize_imus(global_rot, joints, obj_pos, obj_rot, fps: float, vertices=None,
                    body_mount=None, obj_mount=None, obj_ref_offset=None, n: int = 4) -> dict:
    """Body and object IMU readings from ground-truth motion (world frame, DESIGN sections 1, 3).

    global_rot: (T, 24, 3, 3) global joint rotations; joints: (T, 24, 3) world joints (m);
    obj_pos: (T, 3) object reference point; obj_rot: (T, 3, 3) object-to-world.
    vertices: optional (T, V, 3) SMPL mesh; when given the body IMU positions are the vertices
      ``body.IMU_VERTICES``, otherwise the joints ``body.IMU_JOINTS_POS``.
    body_mount: optional (6, 3, 3) sensor-in-bone rotations; obj_mount: optional (3, 3).
    obj_ref_offset: optional (3,) object-frame offset from the IMU to obj_pos (the IMU sits at
      obj_pos - obj_rot @ obj_ref_offset); None = the IMU is at obj_pos.
    -> {"imu_acc" (T, 6, 3), "imu_ori" (T, 6, 3, 3), "obj_imu_acc" (T, 3), "obj_imu_ori" (T, 3, 3)},
    float32 numpy, free acceleration in m/s².
    """
    global_rot = np.asarray(global_rot, np.float64)
    joints = np.asarray(joints, np.float64)
    obj_pos = np.asarray(obj_pos, np.float64)
    obj_rot = np.asarray(obj_rot, np.float64)
    T = global_rot.shape[0] if global_rot.ndim else 0
    for name, a, shape in (("global_rot", global_rot, (T, 24, 3, 3)), ("joints", joints, (T, 24, 3)),
                           ("obj_pos", obj_pos, (T, 3)), ("obj_rot", obj_rot, (T, 3, 3))):
        if a.shape != shape:
            raise ValueError(f"synthesize_imus: {name} has shape {a.shape}, expected {shape}")
    if vertices is not None:
        vertices = np.asarray(vertices, np.float64)
        need = max(body.IMU_VERTICES) + 1
        if vertices.ndim != 3 or vertices.shape[0] != T or vertices.shape[2] != 3 or vertices.shape[1] < need:
            raise ValueError(f"synthesize_imus: vertices has shape {vertices.shape}, expected (T={T}, V>={need}, 3)")
        pos = vertices[:, list(body.IMU_VERTICES)]
    else:
        pos = joints[:, list(body.IMU_JOINTS_POS)]
    bm = None if body_mount is None else _as_rot("body_mount", body_mount, (6, 3, 3))
    om = None if obj_mount is None else _as_rot("obj_mount", obj_mount, (3, 3))
    imu_pos = obj_pos
    if obj_ref_offset is not None:
        off = np.asarray(obj_ref_offset, np.float64)
        if off.shape != (3,):
            raise ValueError(f"synthesize_imus: obj_ref_offset has shape {off.shape}, expected (3,)")
        imu_pos = obj_pos - obj_rot @ off
    return {
        "imu_acc": synthesize_acceleration(pos, fps, n),
        "imu_ori": sensor_orientation(global_rot[:, list(body.IMU_JOINTS_ORI)], bm).astype(np.float32),
        "obj_imu_acc": synthesize_acceleration(imu_pos, fps, n),
        "obj_imu_ori": sensor_orientation(obj_rot, om).astype(np.float32),
    }


# ----------------------------------------------------------------------------------- noise


@dataclasses.dataclass(frozen=True)
class NoiseConfig:
    """IMU error model (see the module docstring); every term is off at 0.

    acc_sigma: white acceleration noise, std per axis per frame, m/s².
    acc_bias_sigma: initial acceleration bias, std per axis per sensor, m/s².
    acc_bias_rw: bias random walk, m/s² per √s: std(b(t) - b(0)) = acc_bias_rw · √t.
    ori_sigma_deg: white orientation noise, std of each rotation-vector component per frame, deg.
    heading_drift_deg: heading random walk about world Y, deg per √s: std(θ(t)) = heading_drift_deg · √t
      (θ(0) = 0: the sensors are calibrated at the first frame).
    misalign_deg: sensor-to-bone misalignment, a fixed rotation of exactly this angle about a
      random axis per sensor per sequence, deg.
    dropout_prob: probability per sensor and frame (t >= 1) that the sample repeats the previous one.
    nan_prob: probability per sensor and frame that the sample (acc and orientation) is NaN;
      robustness tests only (``load_sequence(..., allow_nan=True)`` reads such files).
    """

    acc_sigma: float = 0.0
    acc_bias_sigma: float = 0.0
    acc_bias_rw: float = 0.0
    ori_sigma_deg: float = 0.0
    heading_drift_deg: float = 0.0
    misalign_deg: float = 0.0
    dropout_prob: float = 0.0
    nan_prob: float = 0.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not np.isfinite(v) or v < 0:
                raise ValueError(f"NoiseConfig: {f.name} is {v!r}, expected a finite number >= 0")
            object.__setattr__(self, f.name, float(v))  # ints / numpy scalars -> float (hash, JSON)
        for f in ("dropout_prob", "nan_prob"):
            if getattr(self, f) > 1:
                raise ValueError(f"NoiseConfig: {f} is {getattr(self, f)}, expected a probability <= 1")

    @classmethod
    def clean(cls) -> "NoiseConfig":
        return cls()

    @classmethod
    def training(cls) -> "NoiseConfig":
        """The official training augmentation: white acceleration noise, 0.1 m/s²."""
        return cls(acc_sigma=0.1)

    @classmethod
    def default(cls) -> "NoiseConfig":
        """Test-time noise of the synthetic "real" splits (val, test, long): sensor noise, bias,
        tilt noise, slow heading drift and a few degrees of miscalibration; no dropouts."""
        return cls(acc_sigma=0.1, acc_bias_sigma=0.03, acc_bias_rw=0.005, ori_sigma_deg=0.3,
                   heading_drift_deg=0.1, misalign_deg=2.0)

    @classmethod
    def robustness(cls) -> "NoiseConfig":
        """``default`` plus 1 % dropped and 0.5 % NaN samples."""
        return dataclasses.replace(cls.default(), dropout_prob=0.01, nan_prob=0.005)

    @classmethod
    def preset(cls, name: str) -> "NoiseConfig":
        """"clean" | "training" | "default" | "robustness"."""
        presets = {"clean": cls.clean, "training": cls.training, "default": cls.default,
                   "robustness": cls.robustness}
        if name not in presets:
            raise ValueError(f"NoiseConfig.preset: unknown preset {name!r}, expected one of {sorted(presets)}")
        return presets[name]()

    @property
    def is_clean(self) -> bool:
        return all(getattr(self, f.name) == 0 for f in dataclasses.fields(self))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "NoiseConfig":
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"NoiseConfig.from_dict: unknown fields {sorted(unknown)}")
        return cls(**d)


def _rodrigues_np(aa):
    """aa: (..., 3) float64 -> (..., 3, 3)."""
    t = np.linalg.norm(aa, axis=-1)[..., None, None]
    k = np.zeros(aa.shape[:-1] + (3, 3))
    x, y, z = aa[..., 0], aa[..., 1], aa[..., 2]
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -z, y, -x
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = z, -y, x
    small = t < 1e-8
    ts = np.where(small, 1.0, t)
    a = np.where(small, 1.0 - t**2 / 6.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - t**2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
    return np.eye(3) + a * k + b * (k @ k)


def _rot_y_np(theta):
    """theta: (...,) rad -> (..., 3, 3) rotation about +Y."""
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros(np.shape(theta) + (3, 3))
    R[..., 0, 0], R[..., 0, 2], R[..., 1, 1], R[..., 2, 0], R[..., 2, 2] = c, s, 1.0, -s, c
    return R


def _random_axes_np(rng, shape):
    v = rng.standard_normal(shape + (3,))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def apply_noise(imus: dict, noise: NoiseConfig, seed: int, fps: float = 30.0) -> dict:
    """Corrupt clean IMU readings with ``noise`` (module docstring), deterministic from ``seed``.

    imus: {"imu_acc" (T, N, 3), "imu_ori" (T, N, 3, 3), "obj_imu_acc" (T, 3), "obj_imu_ori" (T, 3, 3)}
    (other keys are passed through). -> a new dict with the four arrays corrupted, float32.
    Each noise term draws from its own stream spawned from ``np.random.SeedSequence(seed)``, so
    switching one term on or off leaves the others' draws unchanged.
    """
    if not isinstance(noise, NoiseConfig):
        raise TypeError(f"apply_noise: noise is {type(noise).__name__}, expected NoiseConfig")
    for k in ("imu_acc", "imu_ori", "obj_imu_acc", "obj_imu_ori"):
        if k not in imus:
            raise ValueError(f"apply_noise: missing key '{k}'")
    acc = np.concatenate([np.asarray(imus["imu_acc"], np.float64),
                          np.asarray(imus["obj_imu_acc"], np.float64)[:, None]], 1)  # (T, S, 3)
    ori = np.concatenate([np.asarray(imus["imu_ori"], np.float64),
                          np.asarray(imus["obj_imu_ori"], np.float64)[:, None]], 1)  # (T, S, 3, 3)
    T, S = acc.shape[:2]
    if ori.shape != (T, S, 3, 3):
        raise ValueError(f"apply_noise: orientations have shape {ori.shape}, expected {(T, S, 3, 3)}")
    out = dict(imus)
    if noise.is_clean:
        return out
    (g_white, g_bias, g_ori, g_head, g_mis, g_drop, g_nan) = [
        np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(7)]
    dt = 1.0 / float(fps)
    deg = np.pi / 180.0

    E = np.broadcast_to(np.eye(3), (T, S, 3, 3))
    if noise.heading_drift_deg > 0:
        steps = g_head.standard_normal((T - 1, S)) * noise.heading_drift_deg * deg * np.sqrt(dt)
        theta = np.concatenate([np.zeros((1, S)), np.cumsum(steps, 0)], 0)
        E = _rot_y_np(theta)
    if noise.ori_sigma_deg > 0:
        E = E @ _rodrigues_np(g_ori.standard_normal((T, S, 3)) * noise.ori_sigma_deg * deg)
    if noise.heading_drift_deg > 0 or noise.ori_sigma_deg > 0:
        ori = E @ ori
        acc = np.einsum("tsij,tsj->tsi", E, acc - GRAVITY) + GRAVITY
    if noise.misalign_deg > 0:
        D = _rodrigues_np(_random_axes_np(g_mis, (S,)) * noise.misalign_deg * deg)  # (S, 3, 3)
        ori = ori @ D
    if noise.acc_bias_sigma > 0 or noise.acc_bias_rw > 0:
        b0 = g_bias.standard_normal((1, S, 3)) * noise.acc_bias_sigma
        steps = g_bias.standard_normal((T - 1, S, 3)) * noise.acc_bias_rw * np.sqrt(dt)
        acc = acc + b0 + np.concatenate([np.zeros((1, S, 3)), np.cumsum(steps, 0)], 0)
    if noise.acc_sigma > 0:
        acc = acc + g_white.standard_normal((T, S, 3)) * noise.acc_sigma
    if noise.dropout_prob > 0:
        drop = g_drop.random((T, S)) < noise.dropout_prob
        drop[0] = False
        src = np.maximum.accumulate(np.where(drop, 0, np.arange(T)[:, None]), 0)  # last kept frame
        acc = np.take_along_axis(acc, src[:, :, None], 0)
        ori = np.take_along_axis(ori, src[:, :, None, None], 0)
    if noise.nan_prob > 0:
        bad = g_nan.random((T, S)) < noise.nan_prob
        acc = np.where(bad[..., None], np.nan, acc)
        ori = np.where(bad[..., None, None], np.nan, ori)
    acc, ori = acc.astype(np.float32), ori.astype(np.float32)
    out.update(imu_acc=acc[:, :-1], obj_imu_acc=acc[:, -1], imu_ori=ori[:, :-1], obj_imu_ori=ori[:, -1])
    return out


def _rot_y_jax(theta):
    c, s = jnp.cos(theta), jnp.sin(theta)
    o, i = jnp.zeros_like(theta), jnp.ones_like(theta)
    return jnp.stack([jnp.stack([c, o, s], -1), jnp.stack([o, i, o], -1), jnp.stack([-s, o, c], -1)], -2)


def augment_imu_jax(key, imu_acc, imu_ori, obj_acc, obj_ori, noise: NoiseConfig, fps: float = 30.0):
    """Traceable training augmentation with the same error model as ``apply_noise`` (no dropout, no NaN).

    imu_acc: (..., T, N, 3); imu_ori: (..., T, N, 3, 3); obj_acc: (..., T, 3); obj_ori: (..., T, 3, 3);
    leading axes (a batch) are independent draws. ``noise`` and ``fps`` are static (hashable); a
    term at 0 adds no work except its share of the single normal draw (one draw keeps XLA compile
    time low and makes each term's samples independent of which other terms are on).
    -> (imu_acc, imu_ori, obj_acc, obj_ori), float32, same shapes.
    """
    acc = jnp.concatenate([imu_acc, obj_acc[..., None, :]], -2).astype(jnp.float32)  # (..., T, S, 3)
    ori = jnp.concatenate([imu_ori, obj_ori[..., None, :, :]], -3).astype(jnp.float32)
    lead, T, S = acc.shape[:-3], acc.shape[-3], acc.shape[-2]
    # channels per frame: white (3), bias walk (3), orientation (3), heading (1); the extra row T
    # holds the per-sequence draws: initial bias (3), misalignment axis (3)
    z = jax.random.normal(key, lead + (T + 1, S, 10))
    zf, zs = z[..., :T, :, :], z[..., T, :, :]
    dt = 1.0 / float(fps)
    deg = np.pi / 180.0
    g = jnp.asarray(GRAVITY, jnp.float32)

    E = None
    if noise.heading_drift_deg > 0:
        steps = zf[..., 9] * (noise.heading_drift_deg * deg * np.sqrt(dt))
        E = _rot_y_jax(jnp.cumsum(steps.at[..., 0, :].set(0.0), -2))
    if noise.ori_sigma_deg > 0:
        W = geometry.axis_angle_to_matrix(zf[..., 6:9] * (noise.ori_sigma_deg * deg))
        E = W if E is None else E @ W
    if E is not None:
        ori = E @ ori
        acc = jnp.einsum("...ij,...j->...i", E, acc - g) + g
    if noise.misalign_deg > 0:
        D = geometry.axis_angle_to_matrix(geometry.safe_normalize(zs[..., 3:6]) * (noise.misalign_deg * deg))
        ori = ori @ D[..., None, :, :, :]  # (..., 1, S, 3, 3): fixed per sequence and sensor
    if noise.acc_bias_sigma > 0:
        acc = acc + zs[..., None, :, 0:3] * noise.acc_bias_sigma
    if noise.acc_bias_rw > 0:
        steps = zf[..., 3:6] * (noise.acc_bias_rw * np.sqrt(dt))
        acc = acc + jnp.cumsum(steps.at[..., 0, :, :].set(0.0), -3)
    if noise.acc_sigma > 0:
        acc = acc + zf[..., 0:3] * noise.acc_sigma
    return acc[..., :-1, :], ori[..., :-1, :, :], acc[..., -1, :], ori[..., -1, :, :]
