"""The numpy side of the fusion analysis (``imuhoi_jax.evaluation.analysis``, which re-exports all of it):
sensitivity window blocks -> the (T, T) map and its lag profile, and the physics cues of
``physics.png`` with their JSON summary (DESIGN 13).
"""

from __future__ import annotations

import numpy as np

from imuhoi_jax.model import stage1


def seq_field(seq, key):
    """seq[key] (a mapping) or seq.key (a ``data.Sequence``) as a numpy array; None when absent."""
    v = seq.get(key) if isinstance(seq, dict) else getattr(seq, key, None)
    return None if v is None else np.asarray(v)


def assemble(blocks, T: int):
    """Window blocks (n_w, W, W) -> S (T, T): 0 for t' > t (causal, exact), NaN for t' < t in
    different windows (not computed)."""
    blocks = np.asarray(blocks)
    n_w, W, _ = blocks.shape
    S = np.tril(np.full((n_w * W, n_w * W), np.nan, np.float32))
    for k in range(n_w):
        S[k * W : (k + 1) * W, k * W : (k + 1) * W] = blocks[k]
    return S[:T, :T]


def lag_profile(blocks, T: int, max_lag: int | None = None):
    """Mean over t of S[t, t - lag] for lag = 0 .. max_lag (pairs inside one window, real frames).
    -> (max_lag + 1,) numpy (NaN where no pair exists)."""
    blocks = np.asarray(blocks, np.float64)
    n_w, W, _ = blocks.shape
    max_lag = W - 1 if max_lag is None else min(int(max_lag), W - 1)
    out = np.full(max_lag + 1, np.nan)
    t_of = np.arange(n_w)[:, None] * W + np.arange(W)[None, :]  # (n_w, W) global frame of a row
    for lag in range(max_lag + 1):
        i = np.arange(lag, W)
        vals = blocks[:, i, i - lag]  # (n_w, W - lag)
        ok = t_of[:, i] < T
        if ok.any():
            out[lag] = vals[ok].mean()
    return out


PHYS_CUES = ("residual", "excitation", "obj_excitation", "rel_gyro", "hold", "lever_arm", "root_vel", "stride_ready")


def physics_arrays(aux, seq, fps: float) -> dict:
    """The arrays of ``physics.png`` (DESIGN 13: the physics cues beside the gate) from
    ``prepare(..., return_aux=True)``'s aux and the sequence. -> {} when the model has no physics
    cues, else (numpy; L, R order per hand):

    phys_<cue> for cue in ``PHYS_CUES`` (as ``model.Outputs``; phys_lever_arm (T, 2, 3) object
    frame, m); phys_lever_arm_len (T, 2) |phys_lever_arm|; contact_prob (T, 2) Stage I;
    offset_len (T, 2) Stage III's FK offset length l; root_vel, root_vel_learned (T, 3) Stage II
    (the model's root velocity after and before the inertial fusion). With ground truth:
    offset_len_gt (T, 2) |R_O^T (p_IMU - p_wrist,s)|, the true lever arm from wrist joint s
    (``stage1.HAND_JOINTS``) to the object IMU in the object IMU's frame (R_O = obj_imu_ori,
    p_IMU = obj_pos - obj_rot obj_ref_offset), every frame (the figure shows the contact
    frames); root_vel_gt (T, 3) central difference of the ground-truth root (m/s)."""
    s1 = aux["stage1"]
    phys = s1.get("phys") if isinstance(s1, dict) else None
    if not phys:
        return {}
    out = {f"phys_{k}": np.asarray(phys[k], np.float32) for k in PHYS_CUES if k in phys}
    if "phys_lever_arm" in out:
        out["phys_lever_arm_len"] = np.linalg.norm(out["phys_lever_arm"], axis=-1)
    out["contact_prob"] = np.asarray(s1["contact_prob"], np.float32)
    for k in ("offset_len", "root_vel", "root_vel_learned"):
        if k in aux:
            out[k] = np.asarray(aux[k], np.float32)
    joints, gt_pos, ori = seq_field(seq, "joints"), seq_field(seq, "obj_pos"), seq_field(seq, "obj_imu_ori")
    if joints is not None and gt_pos is not None and ori is not None:
        p_imu = np.asarray(gt_pos, np.float64)
        rot, ref = seq_field(seq, "obj_rot"), seq_field(seq, "obj_ref_offset")
        if rot is not None and ref is not None:
            p_imu = p_imu - np.einsum("tij,j->ti", rot, ref)
        d = p_imu[:, None, :] - np.asarray(joints, np.float64)[:, list(stage1.HAND_JOINTS), :]  # (T, 2, 3) world
        r = np.einsum("tji,tsj->tsi", np.asarray(ori, np.float64), d)  # R_O^T d
        out["offset_len_gt"] = np.linalg.norm(r, axis=-1).astype(np.float32)
    root = seq_field(seq, "root")
    if root is not None and len(root) > 1:
        out["root_vel_gt"] = (np.gradient(np.asarray(root, np.float64), axis=0) * fps).astype(np.float32)
    return out


def horizontal_speed(v):
    """Horizontal speed |(v_x, v_z)| (Y up). (T, 3) -> (T,)."""
    v = np.asarray(v, np.float64)
    return np.hypot(v[:, 0], v[:, 2])


def _mean(a, m=None):
    a = np.asarray(a, np.float64)
    if m is not None:
        a = a[np.asarray(m, bool)]
    return float(a.mean()) if a.size else None


def physics_summary(pa: dict, contact=None) -> dict:
    """The JSON part of ``physics.png`` (``analysis.json["physics"]``): per hand the mean
    rigid-fit residual and hold score (on and off that hand's ground-truth contact frames when
    contact (T, 2) is given, else over all frames), the lever-arm lengths (m) on contact frames,
    and the mean horizontal root speeds (m/s)."""
    c = None if contact is None else np.asarray(contact, bool)
    out = {}
    for key in ("residual", "hold"):
        v = pa.get(f"phys_{key}")
        if v is None:
            continue
        out[key] = {}
        for s, hand in enumerate(("left", "right")):
            if c is None:
                out[key][hand] = {"all": _mean(v[:, s])}
            else:
                out[key][hand] = {"gt_contact": _mean(v[:, s], c[:, s]), "no_contact": _mean(v[:, s], ~c[:, s])}
    if "phys_lever_arm_len" in pa:
        lev = {}
        for s, hand in enumerate(("left", "right")):
            m = np.ones(len(pa["phys_lever_arm_len"]), bool) if c is None else c[:, s]
            e = {"frames": int(m.sum()), "latched_mean": _mean(pa["phys_lever_arm_len"][:, s], m)}
            if "offset_len" in pa:
                e["fk_offset_mean"] = _mean(pa["offset_len"][:, s], m)
            if c is not None and "offset_len_gt" in pa:
                e["gt_mean"] = _mean(pa["offset_len_gt"][:, s], m)
                e["latched_mean_abs_err"] = _mean(np.abs(pa["phys_lever_arm_len"][:, s] - pa["offset_len_gt"][:, s]), m)
            lev[hand] = e
        out["lever_arm_len_m"] = {"on": "all frames" if c is None else "ground-truth contact frames of the hand",
                                  **lev}  # fmt: skip
    speeds = {name: _mean(horizontal_speed(pa[k])) for name, k in (("fused", "root_vel"), ("learned", "root_vel_learned"),
                                                           ("inertial", "phys_root_vel"), ("gt", "root_vel_gt"))
              if k in pa}  # fmt: skip
    if speeds:
        out["root_speed_mean_m_s"] = speeds
    if "phys_stride_ready" in pa:
        out["stride_ready_share"] = _mean(pa["phys_stride_ready"] > 0.5)
    return out


def json_list(a):
    a = np.asarray(a, np.float64)
    return [None if not np.isfinite(v) else float(v) for v in a.reshape(-1)] if a.ndim <= 1 else [json_list(r) for r in a]
