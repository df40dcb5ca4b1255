"""The solver: planned channels -> SMPL-24 local rotations, root, joints, object pose and labels
(legs by two-bone IK onto the planted ankles, arms by two-bone IK onto the wrist targets)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from imuhoi_jax.motion.synth_motion import R_to_aa, aa_to_R, angle_of, chain_rotations, crouch_back, fk, fwd, left, min_rot, minjerk, rot_axis, slerp_R, smooth_noise, trunk_rotations, two_bone_ik, upper_chain  # fmt: skip
from imuhoi_jax.motion.synth.legs import max_reach_d, pelvis_height, solve_legs
from imuhoi_jax.motion.synth.shapes import corners

if TYPE_CHECKING:
    from imuhoi_jax.motion.synth.planner import Planner


def solve(P: Planner, rng) -> dict:
    """Turn the planned channels into local rotations, root, joints, object pose and labels."""
    ch, d, o, fps = P.tl.ch, P.dims, P.dims.offsets, P.fps
    n = P.tl.n
    cfg = P.cfg
    yaw, crouch = ch["yaw"], ch["crouch"]
    noise = lambda amp, lo=0.15, hi=0.6: smooth_noise(rng, n, fps, amp, lo, hi)
    pitch = ch["pitch"] + noise(0.02)
    lean = ch["lean"] + noise(0.02)
    twist = ch["twist"] + noise(0.03)
    R0, spine = trunk_rotations(yaw, pitch, twist, lean, crouch)
    fw, lf = fwd(yaw), left(yaw)
    back = crouch_back(crouch, d)
    rx = ch["root_xz"][:, 0] + noise(cfg.sway) - fw[:, 0] * back
    rz = ch["root_xz"][:, 1] + noise(cfg.sway) - fw[:, 2] * back
    y_des = d.stand_height - crouch * d.max_drop + noise(0.003)
    ry = pelvis_height(d, rx, rz, R0, y_des, ch["foot_pos"])
    root = np.stack([rx, ry, rz], -1)
    pose = np.tile(np.eye(3), (n, 24, 1, 1))
    pose[:, 0] = R0
    for k, j in enumerate((3, 6, 9, 12, 15)):
        pose[:, j] = spine[:, k]
    legs = solve_legs(d, root, R0, ch["foot_pos"], ch["foot_yaw"], ch["foot_pitch"], swing=~ch["foot_contact"])
    for j, R in legs.items():
        pose[:, j] = R
    mv = lambda R, v: np.einsum("...ij,...j->...i", R, v)
    # object: held poses (lam = 1) are in the actual trunk (spine3) frame, pushed ones (lam = 0) in
    # the floor-level heading frame
    sh, G9, p9 = upper_chain(o, root, R0, spine)
    s = ch["s"]
    lam = ch["lam"]
    Rh = rot_axis(1, yaw)
    wob = np.stack([noise(0.03, 0.2, 0.8), noise(0.02, 0.2, 0.8), noise(0.03, 0.2, 0.8)], -1)
    wob = aa_to_R(wob * (lam * s)[:, None])
    origin = np.stack([ch["root_xz"][:, 0], np.zeros(n), ch["root_xz"][:, 1]], -1)
    held = (lam > 0.5)[:, None]
    B_pos = np.where(held, p9 + mv(G9, ch["B_pos"]), origin + mv(Rh, ch["B_pos"]))
    B_R = np.where(held[..., None], G9 @ ch["B_R"], Rh @ ch["B_R"]) @ wob
    obj_c = (1 - s)[:, None] * ch["A_pos"] + s[:, None] * B_pos
    obj_c += ch["off"]
    obj_R = slerp_R(ch["A_R"], B_R, s)
    # a held object never dips through the floor (the hands follow it up)
    box = corners(P.spec)
    low = np.min(np.einsum("tij,kj->tki", obj_R, box)[..., 1], -1) + obj_c[:, 1]
    obj_c[:, 1] += np.maximum(0.0, 0.005 - low) * (s > 0)
    # hands
    contact = ch["hand_contact"]
    slip = _slip(rng, contact, fps, cfg.slip_noise)
    rel = ch["hand_rel"] + slip
    tgt_obj = obj_c[:, None] + np.einsum("tij,thj->thi", obj_R, rel)
    tgt = np.where(ch["hand_use_world"][..., None], ch["hand_world"], tgt_obj)
    w = ch["hand_w"]
    fl, fr = ch["foot_pos"][:, 0], ch["foot_pos"][:, 1]
    stride = np.sum((fr - fl) * fw, -1)
    elbow_min = max_reach_d(d.upper_arm, d.forearm, math.radians(145))
    hand_dir_rest = [o[22] / np.linalg.norm(o[22]), o[23] / np.linalg.norm(o[23])]
    up = np.array([0.0, 1.0, 0.0])
    for side, (shj, elj, wrj) in enumerate(((16, 18, 20), (17, 19, 21))):
        sgn = 1.0 if side == 0 else -1.0
        swing = np.clip(sgn * 0.55 * P.arm_k * stride, -0.6, 0.6)
        free = sh[:, side] + mv(Rh, np.stack([np.full(n, sgn * 0.05), -0.97 * d.arm * np.cos(swing),
                                              0.97 * d.arm * np.sin(swing) + 0.03], -1))  # fmt: skip
        wt = w[:, side][:, None]
        # blend free -> task target around the shoulder (direction slerp, reach lerp): the hand
        # travels on an arc instead of cutting past the shoulder
        a_rel, b_rel = free - sh[:, side], tgt[:, side] - sh[:, side]
        la, lb = np.linalg.norm(a_rel, axis=-1, keepdims=True), np.linalg.norm(b_rel, axis=-1, keepdims=True)
        ua, ub = a_rel / np.maximum(la, 1e-9), b_rel / np.maximum(lb, 1e-9)
        # direction blend bowed forward (well defined even for opposite directions: down -> up)
        ud = (1 - wt) * ua + wt * ub + 2.0 * wt * (1 - wt) * fw
        ud = ud / np.maximum(np.linalg.norm(ud, axis=-1, keepdims=True), 1e-9)
        target = sh[:, side] + ud * ((1 - wt) * la + wt * lb)
        # reaching elbows point out / back / down relative to the trunk (up along the spine), which
        # keeps the elbow plane well defined when a bent-over body reaches to the floor
        lf_t, up_t, fw_t = G9[:, :, 0], G9[:, :, 1], G9[:, :, 2]
        elev = np.clip(np.sum((target - sh[:, side]) * up_t, -1) / (0.5 * d.arm), 0.0, 1.0)[:, None]
        pole_free = -fw + 0.3 * sgn * lf - 0.2 * up
        pole_reach = 0.55 * sgn * lf_t - 0.45 * fw_t - 0.7 * (1 - elev) * up_t
        pole = (1 - wt) * pole_free + wt * pole_reach
        mid, end, nrm = two_bone_ik(sh[:, side], target, d.upper_arm, d.forearm, pole, min_d=elbow_min,
                                    max_d=0.995 * d.arm)  # fmt: skip
        R1, R2 = chain_rotations(o[elj], o[wrj], np.array([0.0, 0.0, -1.0]), mid, sh[:, side], end, nrm)
        pose[:, shj] = np.swapaxes(G9, -1, -2) @ R1
        pose[:, elj] = np.swapaxes(R1, -1, -2) @ R2
        # wrist: point the hand at the grasped surface (aim = -normal, object frame)
        cur = mv(R2, hand_dir_rest[side])
        aim = mv(obj_R, ch["hand_aim"][:, side])
        has_aim = np.linalg.norm(aim, axis=-1) > 0.5
        aim = np.where(has_aim[:, None], aim, cur)
        aa = R_to_aa(min_rot(cur, aim)) * w[:, side][:, None]
        ang = np.linalg.norm(aa, axis=-1, keepdims=True)
        aa = aa * np.minimum(1.0, 1.0 / np.maximum(ang, 1e-9))  # at most ~57 deg of wrist motion
        Rw = aa_to_R(aa)
        pose[:, wrj] = np.swapaxes(R2, -1, -2) @ Rw @ R2
    g, joints = fk(o, pose, root)
    obj_pos = obj_c + mv(obj_R, P.spec.ref_point)
    # object moving: reference point moved > 0.5 mm or turned > 0.1 deg since the last/next frame
    dp = np.linalg.norm(np.diff(obj_pos, axis=0), axis=-1)
    dr = angle_of(np.swapaxes(obj_R[:-1], -1, -2) @ obj_R[1:])
    mov = (dp > 5e-4) | (dr > math.radians(0.1))
    moving = np.zeros(n, bool)
    moving[1:] |= mov
    moving[:-1] |= mov
    return dict(pose=pose, root=root, joints=joints, global_rot=g, obj_pos=obj_pos, obj_rot=obj_R,
                contact=contact.copy(), foot_contact=ch["foot_contact"].copy(), obj_moving=moving,
                wrist_target=tgt)  # fmt: skip


SLIP_MAX = 0.012  # m, bound of the grasp slip within one contact segment


def _slip(rng, contact, fps, amp):
    """Slow grasp slip (object frame), zero at each contact onset and decaying to zero before the next.
    contact: (T, 2) -> (T, 2, 3)."""
    n = contact.shape[0]
    out = np.zeros((n, 2, 3))
    if amp <= 0:
        return out
    for h in range(2):
        sig = np.stack([smooth_noise(rng, n, fps, amp, 0.1, 0.5) for _ in range(3)], -1)
        c = contact[:, h].astype(np.int8)
        starts = np.flatnonzero(np.diff(np.concatenate([[0], c])) == 1)
        ends = np.flatnonzero(np.diff(np.concatenate([c, [0]])) == -1) + 1
        for i, (a, b) in enumerate(zip(starts, ends)):
            v = sig[a:b] - sig[a]
            # smooth saturation: the slip never exceeds SLIP_MAX (the held offset stays quasi-rigid)
            nv = np.linalg.norm(v, axis=-1, keepdims=True)
            out[a:b, h] = v * (SLIP_MAX * np.tanh(nv / SLIP_MAX)) / np.maximum(nv, 1e-12)
            nxt = starts[i + 1] if i + 1 < len(starts) else n
            if nxt > b:
                u = minjerk((np.arange(b, nxt) - b + 1) / max(nxt - b, 1))
                out[b:nxt, h] = (1 - u)[:, None] * out[b - 1, h]
    return out
