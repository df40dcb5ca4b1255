"""Stage II: part-based human pose and root translation (paper Sec. "Stage II"; DESIGN section 5).

Frames. The body features are pelvis-normalised (DESIGN 3): accelerations and sensor
orientations in the pelvis-IMU frame R_0 (the 6D of IMU 0 itself is R_0 in world). The poser
works in that frame: its pose outputs are *root-relative* global rotations R_0ᵀ G_j and its
velocity outputs are world joint velocities expressed in the pelvis-IMU frame, R_0ᵀ v_j (m/s).
World quantities are recovered with R_0: G_j = R_0 (R_0ᵀ G_j); the pelvis takes G_0 = R_0.

Pose backbone (DynaIP-style):
- global rnn: 54 -> context (6).
- SubPosers (``PARTS``), each a velocity rnn_with_init (in = the part's IMU features (9 each) +
  context; out = velocities of ``vel_joints``; init = their frame-0 velocities, pelvis frame) and
  a pose rnn_with_init (in = IMU features + context + the part's predicted velocities; out = 6D
  of ``pose_joints``; init = their frame-0 root-relative 6D).
- reduced pose -> full body: the sensor joints [0, 4, 5, 15, 18, 19] take the (root-relative)
  IMU orientation R_0ᵀ R_i, the joints [7, 8, 10, 11, 20, 21, 22, 23] copy their parent's global
  rotation; inverse kinematics gives local rotations, differentiable FK gives root-relative joint
  positions J_rel (world orientation, pelvis at 0) with the body's rest ``offsets``.

Translation (TransPose-style, causal):
- foot-contact rnn: in = foot velocities from the legs SubPoser (6) + lower-leg IMUs (18) +
  context (6) -> 2 logits (left, right foot).
- trunk-velocity rnn: in = finite-difference velocities R_0ᵀ (J_rel(t) - J_rel(t-1)) fps of the
  trunk joints [0, 3, 6, 9, 12, 15] (18; row 0 is identically zero since the pelvis is the
  origin of J_rel, kept for the documented layout) + pelvis and head IMUs (18) + context (6)
  -> root velocity in the pelvis frame (3), rotated to world with R_0.
- stance-foot velocity: the more likely contacting foot f stays put, so the root moves by minus
  its FK displacement: v_stance = -(J_rel,f(t) - J_rel,f(t-1)) fps + R_0 b (b: a learned bias,
  pelvis frame, ``params["stage2"]["stance_bias"]``, zero at init). With ``cfg.stance_foot_vel``
  the foot need not stand still: b also holds the legs SubPoser's velocity of foot f (pelvis
  frame), since J_f = root + J_rel,f makes v_root = v_f - dJ_rel,f / dt an identity. Real feet
  roll and slide: with the true joints and the TransPose rule the path comes out 0.94x the true
  one on CMU 06's walks (experiments/diagnose_root.py, ``stance_oracle``). Off by default.
- fusion weight w = (clip(max σ(foot logits), 0.5, 0.9) - 0.5) / 0.4; v_root = lerp(trunk
  (world), stance, w) = (1 - w) v_trunk + w v_stance, m/s.
- inertial stride (``cfg.phys_root``, ``inertial_blend``): the horizontal v_root's mean over a
  gait cycle moves towards the ``physics`` zero-velocity stride's by a learned λ, in a gait only.
- integration r(t) = r(t-1) + v_root(t) Δt, Δt = 1 / fps, r(-1) = S0 root; floor constraint
  (``cfg.floor_constraint``): r_y(t) = max(r_y(t), floor_y - min_f J_rel,f,y(t)) over the foot
  joints [7, 8, 10, 11], applied before the next step integrates (so drift below the floor does
  not accumulate). All finite differences are 0 at t = 0.
World joints = J_rel + root; the wrists (joints 20, 21) feed Stage III.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax.model import body, nn
from imuhoi_jax import geometry
from imuhoi_jax.model.nn import rnn_apply, rnn_group, shift_prev

# (name, IMU indices, velocity joints, pose joints) -- DESIGN section 5
PARTS = (
    ("legs", (0, 1, 2, 3), (0, 10, 11, 15), (1, 2)),
    ("torso", (0, 3), (0, 15), (3, 6, 9, 12)),
    ("arms", (0, 4, 5), (20, 21), (13, 14, 16, 17)),
)
VEL_JOINTS = tuple(j for _, _, v, _ in PARTS for j in v)  # (0, 10, 11, 15, 0, 15, 20, 21)
POSE_JOINTS = tuple(j for _, _, _, q in PARTS for j in q)  # (1, 2, 3, 6, 9, 12, 13, 14, 16, 17)
SENSOR_JOINTS = body.IMU_JOINTS_ORI  # (0, 4, 5, 15, 18, 19)
COPY_JOINTS = (7, 8, 10, 11, 20, 21, 22, 23)  # take the parent's global rotation
TRUNK_JOINTS = (0, 3, 6, 9, 12, 15)
FOOT_JOINTS = body.FOOT_JOINTS  # (10, 11): stance-foot velocity
FLOOR_JOINTS = (7, 8, 10, 11)  # ankles and feet: the lowest must stay above the floor
FOOT_VEL_ROWS = (1, 2)  # rows of the legs SubPoser velocity output that are the feet
LOWER_LEG_IMUS = (1, 2)
TRUNK_IMUS = (0, 3)


def _imu_feats(x54, imus):
    return jnp.concatenate([x54[..., 9 * i : 9 * (i + 1)] for i in imus], -1)


# ------------------------------------------------------------------------------ parameters
def init_params(key, cfg):
    keys = iter(jax.random.split(key, 3 + 2 * len(PARTS)))
    c = cfg.context_dim
    p = {"global": nn.rnn_init(next(keys), 54, c, cfg.global_hidden, cfg.global_layers)}
    for name, imus, vj, pj in PARTS:
        n_imu, n_v, n_p = 9 * len(imus), 3 * len(vj), 6 * len(pj)
        p[f"{name}_vel"] = nn.rnn_init(next(keys), n_imu + c, n_v, cfg.poser_hidden, cfg.poser_layers, n_init=n_v)
        p[f"{name}_pose"] = nn.rnn_init(next(keys), n_imu + c + n_v, n_p, cfg.poser_hidden, cfg.poser_layers, n_init=n_p)
    p["foot_contact"] = nn.rnn_init(next(keys), 6 + 18 + c, 2, cfg.foot_hidden, cfg.foot_layers)
    p["trunk_vel"] = nn.rnn_init(next(keys), 18 + 18 + c, 3, cfg.trunk_hidden, cfg.trunk_layers)
    p.update(fixed_params(cfg))
    return p


def fixed_params(cfg):
    """The non-random leaves: the stance-foot velocity bias (pelvis frame, zero at init); with
    ``cfg.phys_root`` the inertial weight λ (``inertial_blend``; zero at init: the learned root)."""
    p = {"stance_bias": jnp.zeros((3,), jnp.float32)}
    if cfg.phys_root:
        p["inertial_weight"] = jnp.zeros((), jnp.float32)
    return p


def init_vectors(init):
    """Per-part init vectors from S0 (unbatched ``InitState``): velocities in the frame-0 pelvis
    frame, root-relative 6D of the pose joints."""
    grot, _ = body.forward_kinematics(init.offsets, init.pose, init.root)
    R0 = grot[0]
    vel_local = init.joint_vel @ R0  # rows R0ᵀ v
    rel = jnp.swapaxes(R0, -1, -2)[None] @ grot
    out = {}
    for name, _, vj, pj in PARTS:
        out[f"{name}_vel"] = vel_local[np.array(vj)].reshape(-1)
        out[f"{name}_pose"] = geometry.matrix_to_r6d(rel[np.array(pj)]).reshape(-1)
    return out


def initial_states(p, init):
    v = init_vectors(init)
    st = {k: nn.rnn_initial_state(p[k], v[k]) for k in v}
    for k in ("global", "foot_contact", "trunk_vel"):
        st[k] = nn.rnn_initial_state(p[k])
    return st


# ------------------------------------------------------------------------------ pose
def assemble_pose(reduced_rel, sensor_rel):
    """Reduced pose -> 24 root-relative global rotations.

    reduced_rel (..., 10, 3, 3) for ``POSE_JOINTS``; sensor_rel (..., 6, 3, 3) = R_0ᵀ R_i for
    ``SENSOR_JOINTS`` (row 0 = identity). -> (..., 24, 3, 3).
    """
    rots = [None] * body.N_JOINTS
    for i, j in enumerate(SENSOR_JOINTS):
        rots[j] = sensor_rel[..., i, :, :]
    for i, j in enumerate(POSE_JOINTS):
        rots[j] = reduced_rel[..., i, :, :]
    for j in COPY_JOINTS:  # parents come first in this order
        rots[j] = rots[body.SMPL_PARENTS[j]]
    return jnp.stack(rots, -3)


def pose_apply(p, cfg, x, offsets, states, step: bool):
    """Pose backbone on a sequence (x fields (T, ...)) or a frame. offsets (24, 3).

    -> (out, states): context (..., 6); joint_vel (..., 8, 3) velocities of ``VEL_JOINTS`` in
    the pelvis frame; reduced_pose_6d (..., 10, 6) root-relative; global_rot (..., 24, 3, 3)
    world; pose (..., 24, 3, 3) local; joints_rel (..., 24, 3) FK positions with the pelvis at 0.
    """
    fuse, unroll, hoist = (cfg.fuse_heads if step else cfg.fuse_heads_offline), cfg.unroll, cfg.hoist_lstm_input
    new = {}
    ctx, new["global"] = rnn_apply(p["global"], x.body, states["global"], step, unroll, hoist)
    imu = {name: jnp.concatenate([_imu_feats(x.body, imus), ctx], -1) for name, imus, _, _ in PARTS}
    names = [name for name, _, _, _ in PARTS]
    res = rnn_group([p[f"{n}_vel"] for n in names], [imu[n] for n in names],
                    [states[f"{n}_vel"] for n in names], step, unroll, fuse, hoist)  # fmt: skip
    vels = [r[0] for r in res]
    for n, r in zip(names, res):
        new[f"{n}_vel"] = r[1]
    res = rnn_group([p[f"{n}_pose"] for n in names], [jnp.concatenate([imu[n], v], -1) for n, v in zip(names, vels)],
                    [states[f"{n}_pose"] for n in names], step, unroll, fuse, hoist)  # fmt: skip
    r6d = jnp.concatenate([r[0] for r in res], -1)
    for n, r in zip(names, res):
        new[f"{n}_pose"] = r[1]
    r6d = r6d.reshape(*r6d.shape[:-1], len(POSE_JOINTS), 6)
    joint_vel = jnp.concatenate(vels, -1)
    joint_vel = joint_vel.reshape(*joint_vel.shape[:-1], len(VEL_JOINTS), 3)
    R0 = x.imu_ori[..., 0, :, :]
    sensor_rel = jnp.swapaxes(R0, -1, -2)[..., None, :, :] @ x.imu_ori
    rel = assemble_pose(geometry.r6d_to_matrix(r6d), sensor_rel)
    global_rot = R0[..., None, :, :] @ rel
    pose = body.inverse_kinematics(global_rot)
    _, joints_rel = body.forward_kinematics(offsets, pose, jnp.zeros(pose.shape[:-3] + (3,), jnp.float32))
    out = {"context": ctx, "joint_vel": joint_vel, "reduced_pose_6d": r6d, "global_rot": global_rot, "pose": pose,
           "joints_rel": joints_rel}  # fmt: skip
    return out, new


# ------------------------------------------------------------------------------ translation
def foot_weight(foot_prob):
    """TransPose fusion weight w = (clip(max p, 0.5, 0.9) - 0.5) / 0.4. (..., 2) -> (...)."""
    return (jnp.clip(jnp.max(foot_prob, -1), 0.5, 0.9) - 0.5) / 0.4


def translation_apply(p, cfg, x, pose_out, prev_joints_rel, states, step: bool):
    """Foot-contact and trunk-velocity branches and their fusion into the root velocity.

    prev_joints_rel: J_rel of the previous frame (equal to the current one at t = 0).
    -> (out, states): foot_contact_logits / foot_contact_prob (..., 2), foot_weight (...,),
    trunk_joint_vel (..., 6, 3) (pelvis frame), root_vel_local (..., 3) (trunk branch, pelvis
    frame), root_vel_trunk / root_vel_stance / root_vel (..., 3) world, m/s.
    """
    unroll, hoist = cfg.unroll, cfg.hoist_lstm_input
    ctx, jr = pose_out["context"], pose_out["joints_rel"]
    R0 = x.imu_ori[..., 0, :, :]
    d = (jr - prev_joints_rel) * cfg.fps  # (..., 24, 3) world orientation
    trunk_vel = jnp.einsum("...ji,...nj->...ni", R0, d[..., TRUNK_JOINTS, :])  # R0ᵀ d
    feet = pose_out["joint_vel"][..., FOOT_VEL_ROWS, :].reshape(*ctx.shape[:-1], 6)
    f_in = jnp.concatenate([feet, _imu_feats(x.body, LOWER_LEG_IMUS), ctx], -1)
    t_in = jnp.concatenate([trunk_vel.reshape(*ctx.shape[:-1], 18), _imu_feats(x.body, TRUNK_IMUS), ctx], -1)
    foot_logits, st_f = rnn_apply(p["foot_contact"], f_in, states["foot_contact"], step, unroll, hoist)
    v_local, st_t = rnn_apply(p["trunk_vel"], t_in, states["trunk_vel"], step, unroll, hoist)
    foot_prob = jax.nn.sigmoid(foot_logits)
    w = foot_weight(foot_prob)
    v_trunk = jnp.einsum("...ij,...j->...i", R0, v_local)
    left = foot_prob[..., 0] >= foot_prob[..., 1]
    foot_d = jnp.where(left[..., None], d[..., FOOT_JOINTS[0], :], d[..., FOOT_JOINTS[1], :])
    b = p["stance_bias"]
    if cfg.stance_foot_vel:  # J_f = root + J_rel,f, so v_root = v_f - dJ_rel,f / dt exactly
        b = b + jnp.where(left[..., None], pose_out["joint_vel"][..., FOOT_VEL_ROWS[0], :],
                          pose_out["joint_vel"][..., FOOT_VEL_ROWS[1], :])
    v_stance = -foot_d + jnp.einsum("...ij,...j->...i", R0, b)
    v = v_trunk + w[..., None] * (v_stance - v_trunk)
    out = {"foot_contact_logits": foot_logits, "foot_contact_prob": foot_prob, "foot_weight": w,
           "trunk_joint_vel": trunk_vel, "root_vel_local": v_local, "root_vel_trunk": v_trunk,
           "root_vel_stance": v_stance, "root_vel": v}  # fmt: skip
    return out, {"foot_contact": st_f, "trunk_vel": st_t}


INERTIAL_WINDOW = 30  # frames (about a gait cycle): the inertial fusion corrects the root's mean over these


def inertial_blend(lam, root_vel, phys_root_vel, ready, buf):
    """One frame of the inertial stride fusion, a complementary filter: the learned root velocity
    keeps its within-step shape and its mean over the last ``INERTIAL_WINDOW`` frames moves towards
    the inertial stride's (``physics`` ``root_vel``) by the learned weight λ (0 at init: the learned
    root): v = v_learned + λ mean_W(ready (v_inertial - v_learned)), horizontal (x, z) only.
    lam (); root_vel, phys_root_vel (3,); ready () ``physics`` ``walking``; buf (W, 3) the
    gated differences of the previous W frames, newest first. -> (v (3,), buf)."""
    diff = ready * (phys_root_vel - root_vel) * jnp.array([1.0, 0.0, 1.0], root_vel.dtype)
    buf = jnp.concatenate([diff[None], buf[:-1]], 0)
    return root_vel + lam * jnp.mean(buf, 0), buf


def inertial_sequence(lam, root_vel, phys_root_vel, ready):
    """``inertial_blend`` over a sequence (one ``lax.scan`` from an empty window). root_vel,
    phys_root_vel (T, 3); ready (T,). -> (T, 3)."""
    buf = jnp.zeros((INERTIAL_WINDOW, 3), root_vel.dtype)
    _, v = jax.lax.scan(lambda b, xs: inertial_blend(lam, *xs, b)[::-1], buf, (root_vel, phys_root_vel, ready))
    return v


def root_update(cfg, root_prev, root_vel, joints_rel):
    """One integration step with the floor constraint. root_prev, root_vel (..., 3);
    joints_rel (..., 24, 3). -> root (..., 3)."""
    r = root_prev + root_vel / cfg.fps
    if cfg.floor_constraint:
        lowest = jnp.min(joints_rel[..., FLOOR_JOINTS, 1], -1)
        r = r.at[..., 1].set(jnp.maximum(r[..., 1], cfg.floor_y - lowest))
    return r


def integrate_root(cfg, root0, root_vel, joints_rel):
    """The whole trajectory. root0 (3,) = S0 root; root_vel (T, 3); joints_rel (T, 24, 3). -> (T, 3)."""

    def body_fn(r, xs):
        r = root_update(cfg, r, *xs)
        return r, r

    _, root = jax.lax.scan(body_fn, root0, (root_vel, joints_rel))
    return root


# ------------------------------------------------------------------------------ training targets
def velocity_targets(joints, pelvis_ori, fps: float):
    """Ground truth for ``joint_vel``: backward-difference world velocities of ``VEL_JOINTS``
    (zero at t = 0) in the pelvis frame. joints (T, 24, 3) world; pelvis_ori (T, 3, 3) (the pelvis
    IMU orientation or the ground-truth pelvis rotation). -> (T, 8, 3) m/s."""
    v = (joints - shift_prev(joints)) * fps
    return jnp.einsum("...ji,...nj->...ni", pelvis_ori, v[..., VEL_JOINTS, :])


def reduced_pose_targets(global_rot):
    """Ground truth for ``reduced_pose_6d``: root-relative 6D of ``POSE_JOINTS``.
    global_rot (..., 24, 3, 3) -> (..., 10, 6)."""
    rel = jnp.swapaxes(global_rot[..., :1, :, :], -1, -2) @ global_rot[..., POSE_JOINTS, :, :]
    return geometry.matrix_to_r6d(rel)


def root_velocity_targets(root, pelvis_ori, fps: float):
    """Ground truth for ``root_vel`` (world) and ``root_vel_local`` (pelvis frame):
    (root(t) - root(t-1)) fps, zero at t = 0. root (T, 3), pelvis_ori (T, 3, 3) -> ((T, 3), (T, 3))."""
    v = (root - shift_prev(root)) * fps
    return v, jnp.einsum("...ji,...j->...i", pelvis_ori, v)
