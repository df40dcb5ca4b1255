"""Loss primitives and the stages' loss terms (DESIGN section 6, the paper's Sec. 3.5).

All are pure, jit-able and mask-aware: ``mask`` is (T,) or (B, T) bool/float over frames and is
broadcast over the trailing feature axes; a masked mean divides by the number of valid *elements*.
``stage1_terms``, ``stage2_terms``, ``stage3_terms``: the unweighted terms of each stage's outputs
against a sampler batch (B, W, ...), shared by every model family (``imuhoi_jax.model.family``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax.model import stage2 as S2
from imuhoi_jax.model.body import forward_kinematics


def masked_mean(x, mask=None):
    """Mean of x over the valid frames. x: (..., T, *feat); mask: (..., T) -> scalar."""
    if mask is None:
        return jnp.mean(x)
    m = jnp.asarray(mask, x.dtype).reshape(mask.shape + (1,) * (x.ndim - mask.ndim))
    m = jnp.broadcast_to(m, x.shape)
    return jnp.sum(x * m) / jnp.maximum(jnp.sum(m), 1.0)


def mse(pred, target, mask=None):
    return masked_mean((pred - target) ** 2, mask)


def l2_dist(pred, target, mask=None):
    """Mean Euclidean distance over the last axis. (..., T, 3) -> scalar."""
    d = jnp.sqrt(jnp.sum((pred - target) ** 2, -1) + 1e-12)
    return masked_mean(d, mask)


def huber(pred, target, mask=None, delta: float = 1.0):
    """Huber loss elementwise (quadratic below ``delta``, linear above), masked mean (paper Sec. 3.2)."""
    err = jnp.abs(pred - target)
    quad = jnp.minimum(err, delta)
    return masked_mean(0.5 * quad**2 + delta * (err - quad), mask)


def bce_with_logits(logits, labels, mask=None):
    labels = jnp.asarray(labels, logits.dtype)
    loss = jnp.maximum(logits, 0) - logits * labels + jnp.log1p(jnp.exp(-jnp.abs(logits)))
    return masked_mean(loss, mask)


def focal_loss(logits, labels, mask=None, alpha: float = 0.25, gamma: float = 2.0):
    """Sigmoid focal loss (Lin et al. 2017), elementwise, masked mean. alpha < 0 disables weighting."""
    labels = jnp.asarray(labels, logits.dtype)
    p = jax.nn.sigmoid(logits)
    ce = jnp.maximum(logits, 0) - logits * labels + jnp.log1p(jnp.exp(-jnp.abs(logits)))
    p_t = p * labels + (1 - p) * (1 - labels)
    loss = ce * (1 - p_t) ** gamma
    if alpha >= 0:
        loss = (alpha * labels + (1 - alpha) * (1 - labels)) * loss
    return masked_mean(loss, mask)


def integral_consistency(vel, pos, fps: float, k: int = 5, mask=None):
    """Short-horizon integral consistency (paper Sec. 3.2): the predicted velocity summed over k
    frames should equal the observed displacement, ``sum_{i=t+1}^{t+k} v_i dt ~ p_{t+k} - p_t``.

    vel, pos: (..., T, 3) time on axis -2; mask: (..., T) (a window counts when both ends are valid).
    """
    dt = 1.0 / fps
    csum = jnp.cumsum(vel * dt, axis=-2)
    disp_pred = csum[..., k:, :] - csum[..., :-k, :]
    disp_true = pos[..., k:, :] - pos[..., :-k, :]
    m = None if mask is None else jnp.logical_and(mask[..., k:], mask[..., :-k])
    return l2_dist(disp_pred, disp_true, m)


def temporal_smoothness(x, mask=None):
    """Mean squared first difference over time. x: (..., T, d)."""
    d = x[..., 1:, :] - x[..., :-1, :]
    m = None if mask is None else jnp.logical_and(mask[..., 1:], mask[..., :-1])
    return masked_mean(d**2, m)


def fit_temperature(logits, labels, lo: float = 0.05, hi: float = 20.0, iters: int = 60) -> float:
    """Temperature scaling (Guo et al. 2017) for sigmoid logits: the T > 0 minimising the mean
    negative log-likelihood of ``sigmoid(logits / T)`` on held-out (validation) data.

    A golden-section search over log T (the NLL is unimodal in log T for fixed logits).
    logits, labels: (N,) -> float.
    """
    z = np.asarray(logits, np.float64).ravel()
    y = np.asarray(labels, np.float64).ravel()
    if z.size == 0:
        raise ValueError("fit_temperature needs at least one validation sample")

    def nll(log_t):
        s = z / np.exp(log_t)
        return float(np.mean(np.maximum(s, 0) - s * y + np.log1p(np.exp(-np.abs(s)))))

    a, b = np.log(lo), np.log(hi)
    g = (np.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    for _ in range(iters):
        if nll(c) < nll(d):
            b, d = d, c
            c = b - g * (b - a)
        else:
            a, c = c, d
            d = a + g * (b - a)
    return float(np.exp((a + b) / 2))


# ------------------------------------------------------------------------------ stage terms
def backward_vel(p, fps):
    """(B, T, ..., 3) -> backward-difference velocity, zero at t = 0."""
    return jnp.concatenate([jnp.zeros_like(p[:, :1]), jnp.diff(p, axis=1)], 1) * fps


def stage1_terms(s1, mcfg, tcfg, batch, mask, vmask) -> dict:
    """Stage I loss terms (unweighted) of Stage I's outputs (batched)."""
    fps = mcfg.fps
    terms = {}
    terms["obj_vel"] = huber(s1["obj_vel"], backward_vel(batch["obj_pos"], fps), vmask)
    terms["hand_vel"] = huber(s1["hand_vel"], backward_vel(batch["joints"][:, :, 20:22], fps), vmask)
    contact = batch["contact"].astype(jnp.float32)
    if tcfg.use_focal:
        terms["contact"] = focal_loss(s1["contact_logits"], contact, mask, tcfg.focal_alpha, tcfg.focal_gamma)
    else:
        terms["contact"] = bce_with_logits(s1["contact_logits"], contact, mask)
    if mcfg.contact_moving_logit:
        terms["moving"] = bce_with_logits(s1["moving_logit"], batch["obj_moving"].astype(jnp.float32), mask)
    if tcfg.use_integral:
        terms["integral"] = integral_consistency(s1["obj_vel"], batch["obj_pos"], fps, tcfg.integral_k, mask)
    if mcfg.use_stationarity_gate:
        g = jnp.clip(s1["stationarity"], 1e-4, 1 - 1e-4)
        y = batch["obj_moving"].astype(jnp.float32)
        terms["stationarity"] = masked_mean(-(y * jnp.log(g) + (1 - y) * jnp.log(1 - g)), mask)
    return terms


def stage2_terms(s2, root, batch, mask, vmask, fps) -> dict:
    """Stage II loss terms (unweighted) of a body trajectory (batched): the Stage II outputs, or
    a baseline backbone's (a term is computed when its output is present: joint_vel,
    root_vel_local, root_vel, foot_contact_logits; reduced_pose_6d, joints_rel and root always)."""
    terms = {}
    pelvis = batch["imu_ori"][:, :, 0]  # the frame the poser works in (clean signal)
    if "joint_vel" in s2:
        vt = jax.vmap(lambda j, r: S2.velocity_targets(j, r, fps))(batch["joints"], pelvis)
        terms["joint_vel"] = mse(s2["joint_vel"], vt, vmask)
    gt_global = jax.vmap(lambda o, p, r: forward_kinematics(o, p, r)[0])(batch["offsets"], batch["pose"], batch["root"])
    terms["reduced_pose"] = mse(s2["reduced_pose_6d"], S2.reduced_pose_targets(gt_global), mask)
    rv_world, rv_local = jax.vmap(lambda r, R: S2.root_velocity_targets(r, R, fps))(batch["root"], pelvis)
    if "root_vel_local" in s2:
        terms["root_vel_local"] = mse(s2["root_vel_local"], rv_local, vmask)
    if "root_vel" in s2:
        terms["root_vel_world"] = mse(s2["root_vel"], rv_world, vmask)
    terms["root_trans"] = l2_dist(root, batch["root"], mask)
    wrists = s2["joints_rel"][:, :, 20:22] + root[:, :, None]
    terms["wrist"] = l2_dist(wrists, batch["joints"][:, :, 20:22], mask[..., None])
    if "foot_contact_logits" in s2:
        terms["foot_contact"] = bce_with_logits(s2["foot_contact_logits"], batch["foot_contact"].astype(jnp.float32), mask)
    return terms


def stage3_terms(s3, joints_rel, root, batch, mask, vmask, fps) -> dict:
    """Stage III loss terms (unweighted) of Stage III's outputs on a body (joints_rel, root; batched)."""
    gt = batch["obj_pos"]
    contact = batch["contact"]
    terms = {}
    terms["obj_trans"] = l2_dist(s3["obj_pos"], gt, mask)
    terms["obj_trans_imu"] = l2_dist(s3["obj_pos_imu"], gt, mask)
    wrists = joints_rel[:, :, 20:22] + root[:, :, None]
    R_O = batch["obj_imu_ori"]
    d_gt = jnp.einsum("btji,btsj->btsi", R_O, gt[:, :, None] - batch["joints"][:, :, 20:22])  # paper Eq. (4)
    len_gt = jnp.sqrt(jnp.sum(d_gt**2, -1) + 1e-12)
    cmask = jnp.logical_and(contact, mask[..., None])  # (B, T, 2)
    terms["offset_dir"] = masked_mean(1.0 - jnp.sum(s3["offset_dir"] * d_gt / len_gt[..., None], -1), cmask)
    terms["offset_len"] = masked_mean(jnp.abs(s3["offset_len"] - len_gt), cmask)
    fk = jnp.stack([s3["obj_pos_fk_left"], s3["obj_pos_fk_right"]], 2)
    hoi_pred = jnp.einsum("btji,btsj->btsi", R_O, fk - wrists)
    terms["hoi_offset"] = masked_mean(jnp.sqrt(jnp.sum((hoi_pred - d_gt) ** 2, -1) + 1e-12), cmask)
    v_pred = backward_vel(s3["obj_pos"], fps)
    terms["vel_consistency"] = l2_dist(v_pred, backward_vel(gt, fps), vmask)
    a_pred = backward_vel(v_pred, fps)
    amask = vmask.at[:, 1].set(False)
    terms["acc_consistency"] = l2_dist(a_pred, backward_vel(backward_vel(gt, fps), fps), amask)
    terms["gate_smooth"] = temporal_smoothness(s3["gate_weights"], mask)
    terms["fk_smooth"] = temporal_smoothness(fk.reshape(*fk.shape[:2], 6), mask)
    target = gate_branch_target(contact)
    terms["gate_branch"] = masked_mean(-jnp.sum(target * jnp.log(s3["gate_weights"] + 1e-8), -1), mask)
    return terms


def gate_branch_target(contact):
    """What the gate should weigh, from the ground-truth contact: a holding hand's FK branch (both
    halves in a two-hand hold: the object is rigid in either hand), the IMU branch when no hand
    holds (the object rests or flies: nothing but its IMU follows it). An error-based target
    (softmax of the branches' errors) was tried first and taught the gate to follow a nearby hand
    it was not holding (docs/model.md). contact (..., 2) bool -> (..., 3) over (L, R, IMU)."""
    c = contact.astype(jnp.float32)
    none = 1.0 - jnp.max(c, -1, keepdims=True)
    t = jnp.concatenate([c, none], -1)
    return t / jnp.sum(t, -1, keepdims=True)
