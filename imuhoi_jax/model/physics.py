"""Physics cues from the raw IMU frames: which hand holds, where it holds, how far the feet go.

No learning: every cue is a causal, recursive function of the (held) sensor samples, computed
by one update ``phys_update(state, frame) -> (state, cues)`` that ``model.run`` scans over a
sequence and ``model.step`` calls once a frame, so both give the same numbers (DESIGN 13).

**Rigid hold (per hand s).** During a rigid hold the object IMU O and the forearm IMU W_s (at
the wrist joint when no body model places it) are points of one rigid body turning with the
object's rotation R_O(t), so their relative position is R_O(t) r_s with r_s constant in the
object (IMU) frame, and its second derivative is what the two accelerometers disagree by:

    a_O(t) - a_W,s(t) = R̈_O(t) r_s  ( = α × r + ω × (ω × r) in world terms).

R̈_O is taken as the same smoothed second difference the accelerations are synthesised with
(DESIGN 3, n = ``N_DIFF``): G(t) = (R_O(t + n) + R_O(t - n) - 2 R_O(t)) fps² / n², so on
synthesised data the relation is exact; causally it is evaluated ``N_DIFF`` frames late (G of
frame t - n needs R_O(t)); both sides are ``FIT_AVG``-frame means (the relation is linear, so it
stays exact, and the white orientation noise of G mostly cancels). Per hand an exponentially
forgotten least-squares fit (time constant ``FIT_TAU_S``) of r_s over d = a_O - a_W,s against G
gives

- ``residual`` ρ_s = E_s / (S_W,s + S_O + ε): the fit's residual energy over the two sensors'
  acceleration energies (ε = ``ACC_EPS`` per frame). ≈ 0 when the object moves rigidly with
  that forearm, → 1 when it rests while the hand moves or moves with the other hand.
- ``excitation`` log(1 + S / ε) of each forearm and of the object: with nothing moving the
  residual says nothing (everything fits a still object).
- ``rel_gyro``: the relative angular velocity |ω_O - ω_W,s|² over |ω_O|² + |ω_W,s|² + ε_ω,
  forgotten alike (blurred by the wrist's own rotation; a second, independent cue).
- ``hold``: a hand-set hold score σ(k (ρ_0 - ρ)) · (excited), and the **latched lever arm**: the
  same fit accumulated while ``hold`` is high (time constant ``LATCH_TAU_S``) and forgotten when
  the residual says the hand lets go. Its normal matrix ``lever_info`` M_s and right-hand side
  give r̂_s = (M_s + μ I)⁻¹ b_s (μ = ``LEVER_PRIOR``); with a prior offset r_p (the FK branch's
  learned one) the posterior is (M_s + μ I)⁻¹ (b_s + μ r_p) = r̂_s + μ (M_s + μ I)⁻¹ r_p
  (``lever_posterior``): the learned offset where the hold was not observable, the measured one
  where it was.

**Inertial stride (per foot).** Zero-velocity integration of the lower-leg IMUs' acceleration
(at the ankle point when no body model places it): the foot counts as at rest when |a| <
``ZUPT_ACC`` for ``ZUPT_FRAMES`` frames, or |a| < ``ZUPT_ACC_SOFT`` while the integrated speed
is under ``ZUPT_SPEED`` (real ankles roll, and their smoothed acceleration may never fall below
``ZUPT_ACC``; a clean minimum-jerk step loses its first and last soft frames, 4 %,
tests/test_physics.py). Between rests the velocity integrates a; at a rest it is reset to 0 and
what was left of it (the swing's drift) is taken out as a displacement of half of it times the
swing's duration, booked at the rest frame (the causal twin of removing a linear drift over the
swing; all of it on a foot's first swing, whose start S0 may not know). Over each step the root
travels as far as the mean of the two feet, so ``root_vel`` is that mean's horizontal part (y =
0: the vertical stays with the learned branches); ``stride_ready`` is 1 once both feet have
rested since frame 0, ``walking`` while both feet rested and moved within the last
``GAIT_WINDOW`` frames (standing, swaying or squatting, the pelvis moves over still feet and the
feet's mean says nothing about it). No gait is learned: its path ratio does not depend on who
walks.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from imuhoi_jax import geometry

N_DIFF = 4  # the second difference of imu.synthesize_acceleration (DESIGN 3)
FIT_AVG = 8  # frames: the rigid relation is fitted on K-frame means of both sides
FIT_TAU_S = 0.5  # forgetting time of the per-frame rigid fit and of the energies
LATCH_TAU_S = 4.0  # forgetting time of the latched lever arm while the hold lasts
ACC_EPS = 0.25  # (m/s²)² per frame: the energy floor of the residual's normaliser
GYRO_EPS = 0.1  # (rad/s)² per frame: the floor of the relative angular velocity's normaliser
LEVER_PRIOR = 5.0  # μ, s⁻⁴ frames: the prior weight of the lever arm (M ~ Σ |R̈|² per frame)
HOLD_RESIDUAL = 0.35  # ρ_0: residuals below this count as a hold
HOLD_SHARPNESS = 12.0
EXCITED = 1.0  # log(1 + S / ε) above this counts as moving
ZUPT_ACC = 1.0  # m/s²: a foot at rest reads less than this
ZUPT_FRAMES = 2  # ... for this many frames
ZUPT_ACC_SOFT = 2.5  # m/s²: ... or less than this while its integrated speed is under ZUPT_SPEED
ZUPT_SPEED = 0.5  # m/s
GAIT_WINDOW = 36  # frames: a gait is a rest and a swing of each foot within this many frames
MAX_SWING_S = 1.5  # a swing longer than this is no step: its velocity decays
LOWER_LEG_IMUS = (1, 2)
ANKLE_JOINTS = (7, 8)  # where the lower-leg IMUs' acceleration is read (the joints they are synthesised at)
FOREARM_IMUS = (4, 5)


@struct.dataclass
class PhysState:
    """The cues' recursive state (unbatched; vmap for a batch). Histories newest first.

    obj_ori_hist (2n+K-1, 3, 3) R_O(t-1 ..); obj_acc_hist (n+K-1, 3), arm_acc_hist (n+K-1, 2, 3)
    a(t-1 ..) (K = ``FIT_AVG``); prev_arm_ori (2, 3, 3); fit_M (3, 3), fit_b (2, 3), fit_dd (2,) the forgotten rigid fit;
    energy_arm (2,), energy_obj (); gyro_rel (2,), gyro_sum (2,); latch_M (2, 3, 3), latch_b (2, 3);
    foot_vel (2, 3) m/s; still_count (2,) frames; swing (2,) frames since the last rest; rested
    (2,) 1.0 once the foot rested; since_rest, since_swing (2,) frames since the foot last rested /
    moved; t () int32.
    """

    obj_ori_hist: jax.Array
    obj_acc_hist: jax.Array
    arm_acc_hist: jax.Array
    prev_arm_ori: jax.Array
    fit_M: jax.Array
    fit_b: jax.Array
    fit_dd: jax.Array
    energy_arm: jax.Array
    energy_obj: jax.Array
    gyro_rel: jax.Array
    gyro_sum: jax.Array
    latch_M: jax.Array
    latch_b: jax.Array
    foot_vel: jax.Array
    still_count: jax.Array
    swing: jax.Array
    rested: jax.Array
    since_rest: jax.Array
    since_swing: jax.Array
    t: jax.Array


# the per-frame cues (``phys_update``'s second output; ``model.Outputs`` names them ``phys_<key>``)
CUE_KEYS = ("residual", "excitation", "obj_excitation", "rel_gyro", "hold", "lever_arm", "lever_info",
            "foot_vel", "foot_still", "root_vel", "stride_ready", "walking")  # fmt: skip


def init_state(foot_vel=None) -> PhysState:
    """The state before frame 0. foot_vel (2, 3): the ankles' initial velocities (S0's
    ``joint_vel`` of the ankles); zero when None, as after a calibration."""
    z = lambda *s: jnp.zeros(s, jnp.float32)  # noqa: E731
    eye = jnp.eye(3, dtype=jnp.float32)
    return PhysState(
        obj_ori_hist=jnp.tile(eye, (2 * N_DIFF + FIT_AVG - 1, 1, 1)), obj_acc_hist=z(N_DIFF + FIT_AVG - 1, 3),
        arm_acc_hist=z(N_DIFF + FIT_AVG - 1, 2, 3),
        prev_arm_ori=jnp.tile(eye, (2, 1, 1)), fit_M=z(3, 3), fit_b=z(2, 3), fit_dd=z(2), energy_arm=z(2),
        energy_obj=z(), gyro_rel=z(2), gyro_sum=z(2), latch_M=z(2, 3, 3), latch_b=z(2, 3),
        foot_vel=z(2, 3) if foot_vel is None else jnp.asarray(foot_vel, jnp.float32),
        still_count=z(2), swing=z(2), rested=z(2), since_rest=jnp.full((2,), 1e3, jnp.float32),
        since_swing=jnp.full((2,), 1e3, jnp.float32), t=jnp.zeros((), jnp.int32),
    )  # fmt: skip


def _forget(tau_s: float, fps: float) -> float:
    return math.exp(-1.0 / (tau_s * fps))


def _push(hist, x):
    """Newest-first history: x becomes hist[0], the oldest entry drops."""
    return jnp.concatenate([x[None], hist[:-1]], 0)


def lever_posterior(info, lever_arm, prior):
    """The lever arm with a prior offset: (M + μ I)⁻¹ (b + μ r_p) = r̂ + μ (M + μ I)⁻¹ r_p.
    info (..., 3, 3) M; lever_arm (..., 3) r̂ = (M + μ I)⁻¹ b; prior (..., 3) r_p. -> (..., 3)."""
    A = info + LEVER_PRIOR * jnp.eye(3, dtype=info.dtype)
    return lever_arm + LEVER_PRIOR * jnp.linalg.solve(A, prior[..., None])[..., 0]


def phys_update(fps: float, state: PhysState, imu_acc, imu_ori, obj_acc, obj_ori):
    """One frame of every cue. imu_acc (6, 3) world free acceleration m/s², imu_ori (6, 3, 3),
    obj_acc (3,), obj_ori (3, 3): held raw samples (``inputs.Inputs`` / ``hold_step``).

    -> (state, cues): residual (2,) ρ per hand (L, R); excitation (2,) of each forearm;
    obj_excitation (); rel_gyro (2,); hold (2,) in (0, 1); lever_arm (2, 3) r̂ object frame, m;
    lever_info (2, 3, 3) M; foot_vel (2, 3) world m/s (after the drift booking); foot_still (2,)
    1.0 at rest; root_vel (3,) world m/s, y = 0; stride_ready () 1.0 once both feet rested;
    walking () 1.0 while both feet rested and moved within the last ``GAIT_WINDOW`` frames.
    """
    f32 = jnp.float32
    n = N_DIFF
    lam, lam_l = _forget(FIT_TAU_S, fps), _forget(LATCH_TAU_S, fps)
    first = state.t == 0
    arm_acc = imu_acc[jnp.array(FOREARM_IMUS)]  # (2, 3)
    arm_ori = imu_ori[jnp.array(FOREARM_IMUS)]
    # before any history: the first sample stands for the past (no motion is read into t < 0)
    oh = jnp.where(first, jnp.broadcast_to(obj_ori, state.obj_ori_hist.shape), state.obj_ori_hist)
    ah = jnp.where(first, jnp.broadcast_to(arm_acc, state.arm_acc_hist.shape), state.arm_acc_hist)
    oah = jnp.where(first, jnp.broadcast_to(obj_acc, state.obj_acc_hist.shape), state.obj_acc_hist)
    prev_arm = jnp.where(first, arm_ori, state.prev_arm_ori)
    # ---- the rigid fit of frame t - n: G = R̈_O, d_s = a_O - a_W,s, both as K-frame means
    K = FIT_AVG
    R = jnp.concatenate([obj_ori[None], oh], 0)  # R_O(t), R_O(t-1), ...
    ready = (state.t >= 2 * n + K - 1).astype(f32)  # no second difference before that
    G = (jnp.mean(R[:K], 0) + jnp.mean(R[2 * n : 2 * n + K], 0) - 2.0 * jnp.mean(R[n : n + K], 0)) * (
        ready * fps**2 / n**2)  # fmt: skip
    a_o = jnp.mean(oah[n - 1 : n - 1 + K], 0) * ready
    a_w = jnp.mean(ah[n - 1 : n - 1 + K], 0) * ready
    d = a_o[None, :] - a_w  # (2, 3)
    Gt_d = jnp.einsum("ji,sj->si", G, d)  # Gᵀ d, object frame
    fit_M = lam * state.fit_M + G.T @ G
    fit_b = lam * state.fit_b + Gt_d
    fit_dd = lam * state.fit_dd + jnp.sum(d**2, -1)
    energy_arm = lam * state.energy_arm + jnp.sum(a_w**2, -1)
    energy_obj = lam * state.energy_obj + jnp.sum(a_o**2)
    A = fit_M + LEVER_PRIOR * jnp.eye(3, dtype=f32)
    r = jnp.linalg.solve(A, fit_b.T).T  # (2, 3)
    E = fit_dd - 2.0 * jnp.sum(r * fit_b, -1) + jnp.einsum("si,ij,sj->s", r, fit_M, r)
    floor = ACC_EPS / (1.0 - lam)
    residual = jnp.clip(E, 0.0) / (energy_arm + energy_obj + floor)
    excitation = jnp.log1p(energy_arm / floor)
    obj_excitation = jnp.log1p(energy_obj / floor)
    # ---- relative angular velocity (world, rad/s)
    w_o = geometry.matrix_to_axis_angle(obj_ori @ jnp.swapaxes(oh[0], -1, -2)) * fps
    w_a = geometry.matrix_to_axis_angle(arm_ori @ jnp.swapaxes(prev_arm, -1, -2)) * fps
    gyro_rel = lam * state.gyro_rel + jnp.sum((w_o[None] - w_a) ** 2, -1)
    gyro_sum = lam * state.gyro_sum + jnp.sum(w_o**2) + jnp.sum(w_a**2, -1)
    rel_gyro = gyro_rel / (gyro_sum + GYRO_EPS / (1.0 - lam))
    # ---- hold score and the latched lever arm
    moving = jax.nn.sigmoid(4.0 * (jnp.maximum(excitation, obj_excitation) - EXCITED))
    fits = jax.nn.sigmoid(HOLD_SHARPNESS * (HOLD_RESIDUAL - residual))
    hold = fits * moving
    let_go = (1.0 - fits) * moving  # the residual says this hand does not carry the object
    keep = lam_l * (1.0 - let_go)
    latch_M = keep[:, None, None] * state.latch_M + hold[:, None, None] * (G.T @ G)[None]
    latch_b = keep[:, None] * state.latch_b + hold[:, None] * Gt_d
    A_l = latch_M + LEVER_PRIOR * jnp.eye(3, dtype=f32)
    lever = jnp.linalg.solve(A_l, latch_b[..., None])[..., 0]
    # ---- zero-velocity integration of the lower legs (ankle point)
    foot_acc = imu_acc[jnp.array(LOWER_LEG_IMUS)]  # (2, 3)
    v_pred = state.foot_vel + foot_acc / fps
    long_swing = state.swing > MAX_SWING_S * fps
    v_pred = jnp.where(long_swing[:, None], 0.9 * v_pred, v_pred)
    a_mag = geometry.safe_norm(foot_acc)
    # quiet: a clear rest, or a soft one where the integration says the foot has stopped (real
    # ankles roll and their smoothed acceleration may never fall below ZUPT_ACC; mid-swing it passes
    # zero too, but the foot is fast there)
    quiet = (a_mag < ZUPT_ACC) | ((a_mag < ZUPT_ACC_SOFT) & (geometry.safe_norm(v_pred) < ZUPT_SPEED))
    still_count = jnp.where(quiet, state.still_count + 1.0, 0.0)
    at_rest = still_count >= ZUPT_FRAMES
    onset = still_count == ZUPT_FRAMES
    # the velocity left at a rest is the swing's drift, booked as such (velocity x frames): half of
    # it (a drift growing linearly over the swing), all of it on a foot's first swing (S0's velocity
    # may be wrong, e.g. zero in a window cut from a walk: then the error is a constant offset)
    share = jnp.where(state.rested > 0, 0.5, 1.0)
    booked = jnp.where(onset[:, None], -(share * state.swing)[:, None] * v_pred, 0.0)
    foot_vel = jnp.where(at_rest[:, None], 0.0, v_pred)
    swing = jnp.where(at_rest, 0.0, state.swing + 1.0)
    out_vel = foot_vel + booked
    root_vel = jnp.mean(out_vel, 0) * jnp.array([1.0, 0.0, 1.0], f32)
    rested = jnp.maximum(state.rested, at_rest.astype(f32))
    since_rest = jnp.where(at_rest, 0.0, state.since_rest + 1.0)
    swinging = geometry.safe_norm(foot_vel) > ZUPT_SPEED  # a swing moves: not just a frame between rests
    since_swing = jnp.where(swinging, 0.0, state.since_swing + 1.0)
    walking = jnp.all((since_rest < GAIT_WINDOW) & (since_swing < GAIT_WINDOW)).astype(f32)
    new = PhysState(
        obj_ori_hist=_push(oh, obj_ori), obj_acc_hist=_push(oah, obj_acc), arm_acc_hist=_push(ah, arm_acc),
        prev_arm_ori=arm_ori, fit_M=fit_M, fit_b=fit_b, fit_dd=fit_dd, energy_arm=energy_arm,
        energy_obj=energy_obj, gyro_rel=gyro_rel, gyro_sum=gyro_sum, latch_M=latch_M, latch_b=latch_b,
        foot_vel=foot_vel, still_count=still_count, swing=swing, rested=rested,
        since_rest=since_rest, since_swing=since_swing, t=state.t + 1,
    )  # fmt: skip
    cues = {"residual": residual, "excitation": excitation, "obj_excitation": obj_excitation,
            "rel_gyro": rel_gyro, "hold": hold, "lever_arm": lever, "lever_info": latch_M,
            "foot_vel": out_vel, "foot_still": at_rest.astype(f32), "root_vel": root_vel,
            "stride_ready": jnp.min(rested), "walking": walking}  # fmt: skip
    return new, jax.tree.map(jax.lax.stop_gradient, cues)


def phys_sequence(fps: float, imu_acc, imu_ori, obj_acc, obj_ori, state: PhysState | None = None):
    """``phys_update`` over a sequence: one ``lax.scan``. imu_acc (T, 6, 3), imu_ori (T, 6, 3, 3),
    obj_acc (T, 3), obj_ori (T, 3, 3). -> (state, cues with a leading T axis)."""
    state = init_state() if state is None else state

    def body_fn(s, xs):
        return phys_update(fps, s, *xs)

    return jax.lax.scan(body_fn, state, (imu_acc, imu_ori, obj_acc, obj_ori))


def contact_features(cues):
    """The cues as network inputs per hand, (..., 10): for L then R [ρ clipped to 2, forearm
    excitation, object excitation, relative angular velocity, |r̂| clipped to 0.5 m]."""
    per_hand = []
    for s in range(2):
        per_hand.append(jnp.stack([
            jnp.minimum(cues["residual"][..., s], 2.0), cues["excitation"][..., s], cues["obj_excitation"],
            cues["rel_gyro"][..., s], jnp.minimum(geometry.safe_norm(cues["lever_arm"][..., s, :]), 0.5),
        ], -1))  # fmt: skip
    return jnp.concatenate(per_hand, -1)


N_CONTACT_FEATURES = 10
