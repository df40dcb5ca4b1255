"""GlobalPose* backbone (Yi, Pan, Xu 2025, "Improving Global Motion Estimation in Sparse IMU-based
Motion Capture with Physics"), as far as its structure is documented, with its physics
optimisation approximated.

Pose estimator (as published: three cascaded LSTMs for leaf joint positions, all joint positions
and the body pose, each of which also takes and refines the root-frame gravity direction; the IMU
orientations are corrected with the refined gravity):
- S1: IMU features (54) + measured root-frame gravity g_M = R_0ᵀ (0, -1, 0) (3) -> leaf joint
  positions (15, pelvis frame, as TransPose) + gravity g_1 (3, normalised);
- S2: IMU (54) + S1 (15) + g_1 (3) -> joints 1-23 (69) + g_2;
- S3: IMU (54) + S2 (69) + g_2 (3) -> 10 x 6D root-relative rotations + g_3.
  Gravity correction: the body is carried to world by R_0 Q, Q the smallest rotation taking g_3
  to g_M (so the corrected pelvis frame sees gravity along g_3). Approximation: GlobalPose
  corrects the IMU inputs of every stage; we correct only the output body's global orientation.
  All gravity outputs are supervised with the ground-truth root-frame gravity (1 - cos).
Translation: a multi-contact network (IMU + S1 + g_1 -> contact logits of the two feet,
supervised with ``foot_contact``) and a root-velocity network (IMU + S2 + g_2 -> pelvis-frame
velocity). GlobalPose's physics optimisation (multi-contact, full 3D, dynamics) is approximated by
(i) a contact-weighted zero-velocity constraint, v_stance = Σ_f p_f (-v_f^FK) / Σ_f p_f, fused
with the network velocity by TransPose's weight w = (clip(max p, 0.5, 0.9) - 0.5) / 0.4, and
(ii) per frame, after integrating, the floor constraint (no ankle / foot joint below the floor,
as Stage II) and a contact-height constraint pulling the root height by w towards the height that
puts the lowest foot joint at ``contact_height`` above the floor (a learned scalar, init 2 cm).
No dynamics (forces, torques), no proxy surfaces; flat floor at ``model.floor_y``.
Published network sizes are larger than TransPose's; here ``gp_*`` (default 160 / 96 / 160 / 64 /
160, 2 LSTM layers), larger than our TransPose*.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax import geometry
from imuhoi_jax.model import nn, stage2
from imuhoi_jax.model.baselines import common as C

HAS_TRANSLATION = True  # learns its root translation
from imuhoi_jax.model.baselines.transpose import ALL_JOINTS, LEAF_JOINTS

DOWN = (0.0, -1.0, 0.0)


def init_params(key, bcfg):
    h = C.HostInit(key)
    L, nl, na = bcfg.gp_layers, 3 * len(LEAF_JOINTS), 3 * len(ALL_JOINTS)
    pose = h.rnn(54 + na + 3, 6 * C.N_POSE + 3, bcfg.gp_pose_hidden, L)
    pose["linear2"] = C.shift_to_rest(pose["linear2"], C.N_POSE)
    return {
        "leaf": h.rnn(54 + 3, nl + 3, bcfg.gp_leaf_hidden, L),
        "all": h.rnn(54 + nl + 3, na + 3, bcfg.gp_all_hidden, L),
        "pose": pose,
        "contact": h.rnn(54 + nl + 3, 2, bcfg.gp_contact_hidden, L),
        "root_vel": h.rnn(54 + na + 3, 3, bcfg.gp_vel_hidden, L),
        "contact_height": jnp.asarray(0.02, jnp.float32),
    }


def _rnn(p, xs):
    y, _ = nn.rnn_scan(p, xs, nn.rnn_initial_state(p))
    return y


def align_rotation(a, b):
    """The smallest rotation taking unit vector a to unit vector b. (..., 3) -> (..., 3, 3)."""
    c = jnp.cross(a, b)
    s = geometry.safe_norm(c)
    ang = jnp.arctan2(s, jnp.sum(a * b, -1))
    return geometry.axis_angle_to_matrix(geometry.safe_normalize(c) * ang[..., None])


def integrate_root(bcfg, init, v, joints_rel, w, contact_height):
    """r(t) = r(t-1) + v Δt; then r_y >= floor - lowest (non-penetration) and r_y += w (floor +
    h_c - lowest - r_y) (contact). v (T, 3), joints_rel (T, 24, 3), w (T,). -> (T, 3)."""
    floor = bcfg.model.floor_y
    lowest = jnp.min(joints_rel[:, np.asarray(stage2.FLOOR_JOINTS), 1], -1)

    def step(r, xs):
        vt, lo, wt = xs
        r = r + vt / bcfg.fps
        y = jnp.maximum(r[1], floor - lo)
        y = y + wt * (floor + contact_height - lo - y)
        r = r.at[1].set(y)
        return r, r

    _, root = jax.lax.scan(step, init.root, (v, lowest, w))
    return root


def apply(p, bcfg, x, init, offline: bool = False) -> dict:
    """x: ``inputs.Inputs`` (T frames); init: ``InitState``. -> the backbone dict (common), plus
    gravity (T, 3, 3): [g_1, g_2, g_3] root-frame gravity estimates."""
    T = x.body.shape[0]
    imu = x.body
    nl, na = 3 * len(LEAF_JOINTS), 3 * len(ALL_JOINTS)
    g_m = C.to_pelvis(x, jnp.broadcast_to(jnp.asarray(DOWN, jnp.float32), (T, 3)))
    o1 = _rnn(p["leaf"], jnp.concatenate([imu, g_m], -1))
    leaf, g1 = o1[:, :nl], geometry.safe_normalize(o1[:, nl:])
    o2 = _rnn(p["all"], jnp.concatenate([imu, leaf, g1], -1))
    allj, g2 = o2[:, :na], geometry.safe_normalize(o2[:, na:])
    o3 = _rnn(p["pose"], jnp.concatenate([imu, allj, g2], -1))
    r6d, g3 = o3[:, : 6 * C.N_POSE].reshape(T, C.N_POSE, 6), geometry.safe_normalize(o3[:, 6 * C.N_POSE :])
    frame = C.pelvis_rot(x) @ align_rotation(g3, g_m)
    out = C.body_from_reduced(r6d, x, init.offsets, root_frame=frame)
    jr = out["joints_rel"]
    logits = _rnn(p["contact"], jnp.concatenate([imu, leaf, g1], -1))
    v_local = _rnn(p["root_vel"], jnp.concatenate([imu, allj, g2], -1))
    prob = jax.nn.sigmoid(logits)
    w = stage2.foot_weight(prob)
    d = C.fd_velocity(jr[:, np.asarray((10, 11)), :], bcfg.fps)  # (T, 2, 3)
    v_st = -jnp.sum(prob[..., None] * d, 1) / (jnp.sum(prob, -1, keepdims=True) + 1e-6)
    v_net = C.to_world(x, v_local)
    v = v_net + w[:, None] * (v_st - v_net)
    out.update(
        leaf_joints=leaf.reshape(T, len(LEAF_JOINTS), 3), all_joints=allj.reshape(T, len(ALL_JOINTS), 3),
        gravity=jnp.stack([g1, g2, g3], 1), foot_contact_logits=logits, root_vel_local=v_local, root_vel=v,
        root=integrate_root(bcfg, init, v, jr, w, p["contact_height"]),
    )  # fmt: skip
    return out
