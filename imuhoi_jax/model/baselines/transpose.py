"""TransPose* backbone (Yi et al. 2021): three cascaded RNN pose stages and a two-branch translation.

Pose (each stage an ``nn.rnn``: Linear -> ReLU -> LSTM (``tp_layers``) -> Linear, causal):
- S1 leaf joints: IMU features (54) -> positions of the leaf joints ``LEAF_JOINTS`` (ankles, neck,
  wrists) relative to the pelvis, in the pelvis-IMU frame (15);
- S2 all joints: IMU (54) + S1 (15) -> positions of joints 1-23, same frame (69);
- S3 pose: IMU (54) + S2 (69) -> 10 x 6D root-relative rotations of ``stage2.POSE_JOINTS``
  (TransPose regresses 15 joints; here the sensor joints take the IMU orientations and the leaf
  joints copy their parent, as in Stage II).
Translation:
- B1 foot contact: IMU (54) + S1 (15) -> 2 logits (left, right foot), supervised with
  ``foot_contact``. Causal (TransPose's offline B1 is bidirectional; its online mode is not).
- B2 root velocity: IMU (54) + S2 (69) -> root velocity in the pelvis-IMU frame (3, m/s).
- fusion (TransPose): v = lerp(R_0 v_B2, v_stance, w), w = (clip(max p, 0.5, 0.9) - 0.5) / 0.4,
  v_stance = minus the FK velocity of the more likely contacting foot; integrated from S0 in m/s
  (no floor constraint: TransPose has none).
Published sizes: S1 256, S2 64, S3 128, B1 64, B2 256 (2 LSTM layers, 72-d rotation-matrix
inputs); here ``tp_*`` (default 128 / 64 / 128 / 64 / 128) and the 54-d 6D inputs.
"""

from __future__ import annotations

import jax.numpy as jnp

from imuhoi_jax.model import nn
from imuhoi_jax.model.baselines import common as C

HAS_TRANSLATION = True  # learns its root translation

LEAF_JOINTS = (7, 8, 12, 20, 21)
ALL_JOINTS = tuple(range(1, 24))


def init_params(key, bcfg):
    h = C.HostInit(key)
    L, nl, na = bcfg.tp_layers, 3 * len(LEAF_JOINTS), 3 * len(ALL_JOINTS)
    pose = h.rnn(54 + na, 6 * C.N_POSE, bcfg.tp_pose_hidden, L)
    pose["linear2"] = C.shift_to_rest(pose["linear2"], C.N_POSE)
    return {
        "leaf": h.rnn(54, nl, bcfg.tp_leaf_hidden, L),
        "all": h.rnn(54 + nl, na, bcfg.tp_all_hidden, L),
        "pose": pose,
        "foot_contact": h.rnn(54 + nl, 2, bcfg.tp_foot_hidden, L),
        "root_vel": h.rnn(54 + na, 3, bcfg.tp_vel_hidden, L),
    }


def _rnn(p, xs):
    y, _ = nn.rnn_scan(p, xs, nn.rnn_initial_state(p))
    return y


def apply(p, bcfg, x, init, offline: bool = False) -> dict:
    """x: ``inputs.Inputs`` (T frames); init: ``InitState``. -> the backbone dict (common)."""
    T = x.body.shape[0]
    imu = x.body
    leaf = _rnn(p["leaf"], imu)
    allj = _rnn(p["all"], jnp.concatenate([imu, leaf], -1))
    r6d = _rnn(p["pose"], jnp.concatenate([imu, allj], -1)).reshape(T, C.N_POSE, 6)
    foot_logits = _rnn(p["foot_contact"], jnp.concatenate([imu, leaf], -1))
    v_local = _rnn(p["root_vel"], jnp.concatenate([imu, allj], -1))
    out = C.body_from_reduced(r6d, x, init.offsets)
    v, _, _ = C.transpose_root_velocity(foot_logits, v_local, out["joints_rel"], x, bcfg.fps)
    out.update(
        leaf_joints=leaf.reshape(T, len(LEAF_JOINTS), 3), all_joints=allj.reshape(T, len(ALL_JOINTS), 3),
        foot_contact_logits=foot_logits, root_vel_local=v_local, root_vel=v,
        root=C.integrate_root(bcfg, init, v, out["joints_rel"], floor=False),
    )  # fmt: skip
    return out
