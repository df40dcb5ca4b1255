"""A PyTorch twin of the IMU-HOI model: the same architecture, loading the same parameter pytree.

    from experiments.torch_twin import TorchIMUHOI
    twin = TorchIMUHOI.from_params(params, cfg)         # params: our pytree (model.init_params / load_weights)
    out = twin.run(x, init)                             # x: inputs.Inputs, init: InitState (numpy/jax), unbatched
    out = twin.run_batch(xb, ib)                        # the same with a leading batch axis, torch tensors
    carry = twin.init_carry(init); carry, o = twin.step(carry, frame)   # per frame, raw sensor samples

It is the reference a user would otherwise write (the official code's structure): ``torch.nn.LSTM``
over whole sequences for Stages I and II, Stage III as the official per-frame Python loop (the FK
branches and the gate step one frame at a time and the fusion feeds the previous fused position
back), ``torch.inference_mode`` for inference. The same numbers as ``model.run`` / ``model.step``
to float tolerance (tests/test_fast_paths.py); used by ``imuhoi bench --compare-torch``.

``state_dict_from_params`` maps our pytree (``w: (out, in)``, LSTM gates (i, f, g, o)) one to one
onto torch's ``Linear`` / ``LSTM`` tensors: ``stage2.legs_pose.lstm.l1.w_hh`` ->
``stage2.legs_pose.lstm.weight_hh_l1``, ``.../init_net/l0/w`` -> ``...init_net.0.weight``.

Also: ``joint_loss`` / ``make_train_step``, the Stage II+III joint training step (forward, the same
loss terms and weights as ``train.stage2_terms`` + ``train.stage3_terms``, backward, AdamW with
global-norm clipping, Stage I frozen). Needs ``torch`` (the ``test`` extra).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from imuhoi_jax.model import body, stage1 as S1, stage2 as S2

EPS = 1e-12
ORTHO_TOL = 0.1


# ------------------------------------------------------------------------------ geometry (torch)
def safe_norm(v, keepdim=False):
    sq = (v * v).sum(-1, keepdim=keepdim)
    ok = sq > EPS
    return torch.where(ok, torch.sqrt(torch.where(ok, sq, torch.ones_like(sq))), torch.zeros_like(sq))


def safe_normalize(v, eps=1e-8):
    return v / torch.clamp(safe_norm(v, keepdim=True), min=eps)


def r6d_to_matrix(r6d):
    """(..., 6) -> (..., 3, 3), Gram-Schmidt as ``geometry.r6d_to_matrix``."""
    a, b = r6d[..., 0:3], r6d[..., 3:6]
    c0 = safe_normalize(a)
    c1 = safe_normalize(b - (c0 * b).sum(-1, keepdim=True) * c0)
    return torch.stack([c0, c1, torch.linalg.cross(c0, c1)], -1)


def matrix_to_r6d(R):
    return torch.cat([R[..., :, 0], R[..., :, 1]], -1)


def _sqrt_pos(x):
    ok = x > 0
    return torch.where(ok, torch.sqrt(torch.where(ok, x, torch.ones_like(x))), torch.zeros_like(x))


def matrix_to_axis_angle(R):
    """(..., 3, 3) -> (..., 3): Shepperd's quaternion then axis-angle, as ``geometry``."""
    m = [[R[..., i, j] for j in range(3)] for i in range(3)]
    piv = torch.stack([1 + m[0][0] + m[1][1] + m[2][2], 1 + m[0][0] - m[1][1] - m[2][2],
                       1 - m[0][0] + m[1][1] - m[2][2], 1 - m[0][0] - m[1][1] + m[2][2]], -1)  # fmt: skip
    q_abs = _sqrt_pos(piv)
    cands = torch.stack([
        torch.stack([q_abs[..., 0] ** 2, m[2][1] - m[1][2], m[0][2] - m[2][0], m[1][0] - m[0][1]], -1),
        torch.stack([m[2][1] - m[1][2], q_abs[..., 1] ** 2, m[1][0] + m[0][1], m[0][2] + m[2][0]], -1),
        torch.stack([m[0][2] - m[2][0], m[1][0] + m[0][1], q_abs[..., 2] ** 2, m[2][1] + m[1][2]], -1),
        torch.stack([m[1][0] - m[0][1], m[2][0] + m[0][2], m[2][1] + m[1][2], q_abs[..., 3] ** 2], -1),
    ], -2)  # fmt: skip
    cands = cands / (2.0 * torch.clamp(q_abs[..., :, None], min=0.1))
    q = torch.gather(cands, -2, q_abs.argmax(-1)[..., None, None].expand(*q_abs.shape[:-1], 1, 4))[..., 0, :]
    q = torch.where(q[..., :1] < 0, -q, q)
    q = safe_normalize(safe_normalize(q))
    w, v = q[..., 0], q[..., 1:]
    s2 = (v * v).sum(-1)
    small = s2 < 1e-10
    s = torch.sqrt(torch.where(small, torch.ones_like(s2), s2))
    angle = 2.0 * torch.atan2(s, w)
    wsafe = torch.where(small, w, torch.ones_like(w))
    scale = torch.where(small, 2.0 / wsafe * (1.0 + s2 / (3.0 * wsafe * wsafe)), angle / s)
    return v * scale[..., None]


PARENTS = body.SMPL_PARENTS


def forward_kinematics(offsets, pose, root):
    """offsets (..., 24, 3), pose (..., 24, 3, 3) local, root (..., 3) -> (global_rot, joints)."""
    g, p = [pose[..., 0, :, :]], [root.expand(*pose.shape[:-3], 3)]
    for j in range(1, 24):
        g.append(g[PARENTS[j]] @ pose[..., j, :, :])
        p.append(p[PARENTS[j]] + (g[PARENTS[j]] @ offsets[..., j, :, None])[..., 0])
    return torch.stack(g, -3), torch.stack(p, -2)


def inverse_kinematics(global_rot):
    par = global_rot[..., list(PARENTS[1:]), :, :]
    return torch.cat([global_rot[..., :1, :, :], par.transpose(-1, -2) @ global_rot[..., 1:, :, :]], -3)


def body_features(imu_acc, imu_ori, acc_scale):
    """The pelvis-normalised (54) and world (54) body features, as ``features``."""
    R0, a0 = imu_ori[..., :1, :, :], imu_acc[..., :1, :]
    rel_acc = torch.cat([a0, imu_acc[..., 1:, :] - a0], -2)
    acc_n = (rel_acc @ R0[..., 0, :, :]) / acc_scale  # rows R0ᵀ a
    ori_n = torch.cat([R0, R0.transpose(-1, -2) @ imu_ori[..., 1:, :, :]], -3)
    norm = torch.cat([acc_n, matrix_to_r6d(ori_n)], -1).flatten(-2)
    world = torch.cat([imu_acc / acc_scale, matrix_to_r6d(imu_ori)], -1).flatten(-2)
    return norm, world


def sensor_valid(acc, ori):
    """acc (..., 7, 3), ori (..., 7, 3, 3) -> (..., 7) bool, as ``inputs.sensor_valid``."""
    fin = torch.isfinite(ori).all(-1).all(-1)
    Rs = torch.where(fin[..., None, None], ori, torch.eye(3))
    err = (Rs.transpose(-1, -2) @ Rs - torch.eye(3)).abs().amax((-1, -2))
    return torch.isfinite(acc).all(-1) & fin & (err <= ORTHO_TOL)


# ------------------------------------------------------------------------------ modules
class RNN(nn.Module):
    """``nn.rnn`` / ``nn.rnn_with_init``: Linear -> ReLU -> LSTM(L) -> Linear (+ init MLP)."""

    def __init__(self, n_in, n_out, n_hidden, n_layers, n_init=None):
        super().__init__()
        self.n_layers, self.n_hidden = n_layers, n_hidden
        self.linear1 = nn.Linear(n_in, n_hidden)
        self.lstm = nn.LSTM(n_hidden, n_hidden, n_layers)
        self.linear2 = nn.Linear(n_hidden, n_out)
        self.init_net = None
        if n_init is not None:
            self.init_net = nn.Sequential(nn.Linear(n_init, n_hidden), nn.ReLU(), nn.Linear(n_hidden, 2 * n_layers * n_hidden))

    def initial_state(self, init=None, batch=1):
        """-> (h0, c0) each (L, B, H). init: (B, n_init)."""
        if self.init_net is None:
            z = torch.zeros(self.n_layers, batch, self.n_hidden)
            return z, z
        hc = self.init_net(init).reshape(-1, 2, self.n_layers, self.n_hidden).permute(1, 2, 0, 3)
        return hc[0].contiguous(), hc[1].contiguous()

    def forward(self, x, state):
        """x: (T, B, in) -> (y (T, B, out), state)."""
        z, state = self.lstm(torch.relu(self.linear1(x)), state)
        return self.linear2(z), state


class Scalars(nn.Module):
    def __init__(self, names):
        super().__init__()
        for n in names:
            self.register_parameter(n, nn.Parameter(torch.zeros(())))


def _rnn_from_shapes(t):
    n_hidden, n_in = t["linear1"]["w"].shape
    n_init = t["init_net"]["l0"]["w"].shape[1] if "init_net" in t else None
    return RNN(n_in, t["linear2"]["w"].shape[0], n_hidden, len(t["lstm"]), n_init)


def _module_from_tree(t):
    if set(t) >= {"linear1", "lstm", "linear2"}:
        return _rnn_from_shapes(t)
    m = nn.Module()
    leaves = [k for k, v in t.items() if not isinstance(v, dict)]
    for k, v in t.items():
        if isinstance(v, dict):
            m.add_module(k, _module_from_tree(v))
    for k in leaves:
        m.register_parameter(k, nn.Parameter(torch.zeros(tuple(t[k].shape))))
    return m


def _torch_name(keys):
    out, i = [], 0
    while i < len(keys):
        k = keys[i]
        if k == "lstm":  # lstm/l{n}/w_ih -> lstm.weight_ih_l{n}
            layer, leaf = keys[i + 1][1:], keys[i + 2]
            out.append(f"lstm.{ {'w_ih': 'weight_ih', 'w_hh': 'weight_hh', 'b_ih': 'bias_ih', 'b_hh': 'bias_hh'}[leaf]}_l{layer}")
            i += 3
            continue
        if k == "init_net":  # init_net/l{n} -> init_net.{2n} (Sequential with ReLU between)
            out.append(f"init_net.{2 * int(keys[i + 1][1:])}")
            i += 2
            continue
        out.append({"w": "weight", "b": "bias"}.get(k, k) if i == len(keys) - 1 else k)
        i += 1
    return ".".join(out)


def state_dict_from_params(params) -> dict:
    """Our parameter pytree -> a torch state_dict for ``TorchIMUHOI`` (float32 copies)."""
    import jax

    sd = {}
    for path, leaf in jax.tree_util.tree_flatten_with_path(params)[0]:
        sd[_torch_name([p.key for p in path])] = torch.from_numpy(np.array(leaf, np.float32))
    return sd


def _f(a):
    return torch.from_numpy(np.array(a, np.float32))


# ------------------------------------------------------------------------------ the model
class TorchIMUHOI(nn.Module):
    """The IMU-HOI model in torch. Tensors are time-major inside: (T, B, ...)."""

    def __init__(self, cfg, param_shapes):
        super().__init__()
        self.cfg = cfg
        for k in ("stage1", "stage2", "stage3"):
            self.add_module(k, _module_from_tree(param_shapes[k]))

    @classmethod
    def from_params(cls, params, cfg):
        twin = cls(cfg, params)
        twin.load_state_dict(state_dict_from_params(params), strict=True)
        return twin.eval()

    # -------------------------------------------------------------------- initial states (S0)
    def initial_states(self, ib: dict) -> dict:
        """ib: batched InitState fields as tensors (B, ...). -> {stage: {head: (h, c)}}."""
        B = ib["root"].shape[0]
        wrists = ib["joints"][:, list(body.HAND_JOINTS)]
        p1, p2, p3 = self.stage1, self.stage2, self.stage3
        st1 = {"hand_vel": p1.hand_vel.initial_state(ib["joint_vel"][:, list(body.HAND_JOINTS)].reshape(B, 6)),
               "obj_vel": p1.obj_vel.initial_state(ib["obj_vel"]),
               "contact": p1.contact.initial_state((ib["obj_pos"][:, None] - wrists).reshape(B, 6))}  # fmt: skip
        grot, _ = forward_kinematics(ib["offsets"], ib["pose"], ib["root"])
        R0 = grot[:, 0]
        vel_local = ib["joint_vel"] @ R0
        rel = R0.transpose(-1, -2)[:, None] @ grot
        st2 = {}
        for name, _, vj, pj in S2.PARTS:
            st2[f"{name}_vel"] = getattr(p2, f"{name}_vel").initial_state(vel_local[:, list(vj)].reshape(B, -1))
            st2[f"{name}_pose"] = getattr(p2, f"{name}_pose").initial_state(matrix_to_r6d(rel[:, list(pj)]).reshape(B, -1))
        for k in ("global", "foot_contact", "trunk_vel"):
            st2[k] = getattr(p2, k).initial_state(batch=B)
        d = ((ib["obj_pos"][:, None] - wrists)[:, :, None, :] @ ib["obj_rot"][:, None])[:, :, 0]  # rows R_Oᵀ (p_O - p_H)
        st3 = {"fk_left": p3.fk_left.initial_state(d[:, 0]), "fk_right": p3.fk_right.initial_state(d[:, 1]),
               "gate": p3.gate.initial_state(d.reshape(B, 6))}  # fmt: skip
        return {"stage1": st1, "stage2": st2, "stage3": st3}

    # -------------------------------------------------------------------- stages (sequence or frame)
    def _stage1(self, x, st, still=None):
        """x: dict of (T, B, ...) tensors. still: None (sequence) or the (B, W-1) history (T = 1)."""
        cfg, p = self.cfg, self.stage1
        hv, st_h = p.hand_vel(x["body_world"], st["hand_vel"])
        ov, st_o = p.obj_vel(torch.cat([x["obj"], x["obj_drot"]], -1), st["obj_vel"])
        sp = p.stationarity
        a0, w0 = sp.acc_threshold.abs() + 1e-3, sp.gyro_threshold.abs() + 1e-3
        s = torch.sigmoid(-sp.sharpness * (safe_norm(x["obj_acc"]) / a0 + safe_norm(x["obj_drot"]) * cfg.fps / w0 - 1.0))
        if not cfg.use_stationarity_gate:
            g = torch.ones_like(s)
        elif still is None:
            prod = s
            for i in range(1, cfg.stationarity_window):
                prod = prod * torch.cat([torch.ones_like(s[:i]), s[:-i]])[: s.shape[0]]
            g = 1.0 - prod
        else:
            g = 1.0 - s * still.prod(-1)
            still = torch.cat([s, still[:, :-1].T]).T if still.shape[1] else still
        obj_vel = ov * g[..., None]
        c_in = torch.cat([x["body_world"][..., S1.FOREARM_FEATS], x["obj"], hv, obj_vel], -1)
        logits, st_c = p.contact(c_in, st["contact"])
        raw = logits[..., :2]
        eff = raw / torch.clamp(p.temperature, min=1e-3) if cfg.use_temperature else raw
        if cfg.use_stationarity_gate:
            eff = eff + torch.log(g + 1e-6)[..., None]
        prob = torch.sigmoid(eff)
        prior = torch.cat([prob, 1.0 - prob.amax(-1, keepdim=True)], -1)
        out = {"hand_vel": hv.unflatten(-1, (2, 3)), "obj_vel_raw": ov, "obj_vel": obj_vel, "stationarity": g,
               "contact_logits_raw": raw, "contact_logits": eff, "contact_prob": prob, "contact_prior": prior}  # fmt: skip
        return out, {"hand_vel": st_h, "obj_vel": st_o, "contact": st_c}, still

    def _stage2_pose(self, x, offsets, st):
        p, new = self.stage2, {}
        feats = lambda imus: torch.cat([x["body"][..., 9 * i : 9 * i + 9] for i in imus], -1)
        ctx, new["global"] = getattr(p, "global")(x["body"], st["global"])
        vels, r6ds = [], []
        for name, imus, _, _ in S2.PARTS:
            imu = torch.cat([feats(imus), ctx], -1)
            v, new[f"{name}_vel"] = getattr(p, f"{name}_vel")(imu, st[f"{name}_vel"])
            r, new[f"{name}_pose"] = getattr(p, f"{name}_pose")(torch.cat([imu, v], -1), st[f"{name}_pose"])
            vels.append(v)
            r6ds.append(r)
        r6d = torch.cat(r6ds, -1).unflatten(-1, (len(S2.POSE_JOINTS), 6))
        joint_vel = torch.cat(vels, -1).unflatten(-1, (len(S2.VEL_JOINTS), 3))
        ori = x["imu_ori"]
        R0 = ori[..., 0, :, :]
        sensor_rel = R0.transpose(-1, -2)[..., None, :, :] @ ori
        rots = [None] * 24
        red = r6d_to_matrix(r6d)
        for i, j in enumerate(S2.SENSOR_JOINTS):
            rots[j] = sensor_rel[..., i, :, :]
        for i, j in enumerate(S2.POSE_JOINTS):
            rots[j] = red[..., i, :, :]
        for j in S2.COPY_JOINTS:
            rots[j] = rots[PARENTS[j]]
        global_rot = R0[..., None, :, :] @ torch.stack(rots, -3)
        pose = inverse_kinematics(global_rot)
        _, joints_rel = forward_kinematics(offsets, pose, torch.zeros(3))
        return {"context": ctx, "joint_vel": joint_vel, "reduced_pose_6d": r6d, "global_rot": global_rot, "pose": pose,
                "joints_rel": joints_rel}, new  # fmt: skip

    def _stage2_translation(self, x, pose_out, prev_jr, st):
        cfg, p = self.cfg, self.stage2
        feats = lambda imus: torch.cat([x["body"][..., 9 * i : 9 * i + 9] for i in imus], -1)
        ctx, jr = pose_out["context"], pose_out["joints_rel"]
        R0 = x["imu_ori"][..., 0, :, :]
        d = (jr - prev_jr) * cfg.fps
        trunk = d[..., list(S2.TRUNK_JOINTS), :] @ R0  # rows R0ᵀ d
        feet = pose_out["joint_vel"][..., list(S2.FOOT_VEL_ROWS), :].flatten(-2)
        foot_logits, st_f = p.foot_contact(torch.cat([feet, feats(S2.LOWER_LEG_IMUS), ctx], -1), st["foot_contact"])
        v_local, st_t = p.trunk_vel(torch.cat([trunk.flatten(-2), feats(S2.TRUNK_IMUS), ctx], -1), st["trunk_vel"])
        foot_prob = torch.sigmoid(foot_logits)
        w = (torch.clamp(foot_prob.amax(-1), 0.5, 0.9) - 0.5) / 0.4
        v_trunk = (R0 @ v_local[..., None])[..., 0]
        left = foot_prob[..., 0] >= foot_prob[..., 1]
        foot_d = torch.where(left[..., None], d[..., S2.FOOT_JOINTS[0], :], d[..., S2.FOOT_JOINTS[1], :])
        v_stance = -foot_d + R0 @ p.stance_bias
        v = v_trunk + w[..., None] * (v_stance - v_trunk)
        out = {"foot_contact_logits": foot_logits, "foot_contact_prob": foot_prob, "root_vel_local": v_local, "root_vel": v}
        return out, {"foot_contact": st_f, "trunk_vel": st_t}

    def _floor(self, jr):
        return self.cfg.floor_y - jr[..., list(S2.FLOOR_JOINTS), 1].amin(-1)

    def _integrate_root(self, root0, v, jr):
        """r(t) = r(t-1) + v Δt with r_y(t) >= floor(t): closed form r_y = c + max(r0, cummax(floor - c))."""
        c = torch.cumsum(v / self.cfg.fps, 0)
        r = root0 + c
        if self.cfg.floor_constraint:
            ry = c[..., 1] + torch.maximum(root0[..., 1], torch.cummax(self._floor(jr) - c[..., 1], 0).values)
            r = torch.cat([r[..., :1], ry[..., None], r[..., 2:]], -1)
        return r

    def _stage3_inputs(self, x, s1, jr, root):
        wrist_rel = jr[..., list(body.HAND_JOINTS), :]
        wrist_world = wrist_rel + root[..., None, :]
        wrist_in = wrist_rel if self.cfg.wrist_input == "root_relative" else wrist_world
        prob = s1["contact_prob"]
        ins = [torch.cat([x["obj"][..., 3:9], wrist_in[..., s, :], prob[..., s : s + 1], x["obj"],
                          x["body_world"][..., 9 * (4 + s) : 9 * (5 + s)], s1["obj_vel"], x["obj_drot"]], -1)
               for s in range(2)]  # fmt: skip
        return ins, torch.cat([prob, s1["obj_vel"], x["obj"]], -1), wrist_world

    def _stage3_frame(self, ins, g_in, wrist_world, obj_ori, prior, st, p_prev, obj_vel):
        """One frame of Stage III (all inputs (1, B, ...)) -> (out, states, p̂_O)."""
        p3, new, pos, us, ls = self.stage3, {}, [], [], []
        for s, b in enumerate(("fk_left", "fk_right")):
            o, new[b] = getattr(p3, b)(ins[s], st[b])
            u, length = safe_normalize(o[..., :3]), nn.functional.softplus(o[..., 3]) + 1e-4
            pos.append(wrist_world[..., s, :] + (obj_ori @ (u * length[..., None])[..., None])[..., 0])
            us.append(u)
            ls.append(length)
        z, new["gate"] = p3.gate(g_in, st["gate"])
        logits = (z + p3.beta * torch.log(prior + 1e-6)) / torch.clamp(p3.tau, min=1e-3)
        w2 = torch.softmax(logits[..., :2], -1)
        head = self.cfg.head
        w = {"fusion": torch.softmax(logits, -1), "fk_only": torch.cat([w2, torch.zeros_like(w2[..., :1])], -1),
             "imu_only": torch.zeros_like(logits) + torch.tensor([0.0, 0.0, 1.0])}[head]  # fmt: skip
        p_imu = p_prev + obj_vel / self.cfg.fps
        p = w[..., 0:1] * pos[0] + w[..., 1:2] * pos[1] + w[..., 2:3] * p_imu
        out = {"obj_pos": p, "obj_pos_imu": p_imu, "obj_pos_fk_left": pos[0], "obj_pos_fk_right": pos[1],
               "obj_pos_fk_only": w2[..., 0:1] * pos[0] + w2[..., 1:2] * pos[1], "gate_weights": w,
               "offset_dir": torch.stack(us, -2), "offset_len": torch.stack(ls, -1)}  # fmt: skip
        return out, new, p

    # -------------------------------------------------------------------- offline
    def forward_time_major(self, x: dict, ib: dict, stage1_grad: bool = True):
        """x: Inputs fields (T, B, ...), ib: InitState fields (B, ...). -> (s1, s2, s3, root), time-major."""
        st = self.initial_states(ib)
        with torch.set_grad_enabled(stage1_grad and torch.is_grad_enabled()):
            s1, _, _ = self._stage1(x, st["stage1"])
        pose_out, _ = self._stage2_pose(x, ib["offsets"][None], st["stage2"])
        jr = pose_out["joints_rel"]
        tr, _ = self._stage2_translation(x, pose_out, torch.cat([jr[:1], jr[:-1]]), st["stage2"])
        root = self._integrate_root(ib["root"][None], tr["root_vel"], jr)
        ins, g_in, wrist_world = self._stage3_inputs(x, s1, jr, root)
        st3, p_prev, frames = st["stage3"], ib["obj_pos"], []
        for t in range(jr.shape[0]):  # the official Stage III: one frame at a time
            o, st3, p_prev = self._stage3_frame([i[t : t + 1] for i in ins], g_in[t : t + 1], wrist_world[t : t + 1],
                                                x["obj_ori"][t : t + 1], s1["contact_prior"][t : t + 1], st3,
                                                p_prev, s1["obj_vel"][t : t + 1])  # fmt: skip
            frames.append(o)
        s3 = {k: torch.cat([f[k] for f in frames]) for k in frames[0]}
        s3["obj_pos_imu_only"] = ib["obj_pos"][None] + torch.cumsum(s1["obj_vel"] / self.cfg.fps, 0)
        return s1, {**pose_out, **tr}, s3, root

    def forward_batch(self, xb: dict, ib: dict) -> dict:
        """xb: Inputs fields as (B, T, ...) tensors, ib: InitState fields (B, ...). -> outputs (B, T, ...)."""
        s1, s2, s3, root = self.forward_time_major({k: v.transpose(0, 1) for k, v in xb.items()}, ib)
        out = {**s1, **{k: v for k, v in s2.items() if k != "context"}, **s3, "root": root,
               "joints": s2["joints_rel"] + root[..., None, :]}  # fmt: skip
        return {k: v.transpose(0, 1) for k, v in out.items()}

    def run(self, x, init) -> dict:
        """One unbatched sequence: x ``inputs.Inputs``, init ``InitState`` -> {field: np.ndarray (T, ...)}."""
        xb, ib = inputs_to_torch(x, init, batch=False)
        with torch.inference_mode():
            out = self.forward_batch(xb, ib)
        return {k: v[0].numpy() for k, v in out.items()}

    # -------------------------------------------------------------------- streaming
    def init_carry(self, init) -> dict:
        """The per-frame state before frame 0 (batch 1) from an unbatched ``InitState``."""
        _, ib = inputs_to_torch(None, init, batch=False)
        grot, _ = forward_kinematics(ib["offsets"], ib["pose"], ib["root"])
        fb_acc = torch.zeros(1, 7, 3)
        fb_ori = torch.cat([grot[:, list(body.IMU_JOINTS_ORI)], ib["obj_rot"][:, None]], 1)
        with torch.inference_mode():
            st = self.initial_states(ib)
        return {"states": st, "offsets": ib["offsets"], "last_acc": fb_acc, "last_ori": fb_ori, "prev_obj_ori": None,
                "still": torch.ones(1, self.cfg.stationarity_window - 1), "prev_jr": None, "root": ib["root"],
                "obj_pos": ib["obj_pos"]}  # fmt: skip

    @torch.inference_mode()
    def step(self, carry: dict, frame) -> tuple:
        """One raw frame (``inputs.Frame`` fields, unbatched, numpy or torch): invalid samples are
        held from the last valid one, as ``model.step``. -> (carry, {field: (1, ...) tensor})."""
        cfg = self.cfg
        acc = torch.cat([torch.as_tensor(frame.imu_acc), torch.as_tensor(frame.obj_acc)[None]])[None]
        ori = torch.cat([torch.as_tensor(frame.imu_ori), torch.as_tensor(frame.obj_ori)[None]])[None]
        ok = sensor_valid(acc, ori)
        acc = torch.where(ok[..., None], acc, carry["last_acc"])
        ori = torch.where(ok[..., None, None], ori, carry["last_ori"])
        prev_ori = ori[:, 6] if carry["prev_obj_ori"] is None else carry["prev_obj_ori"]
        b, bw = body_features(acc[:, :6], ori[:, :6], cfg.acc_scale)
        x = {"body": b, "body_world": bw, "obj": torch.cat([acc[:, 6] / cfg.acc_scale, matrix_to_r6d(ori[:, 6])], -1),
             "obj_drot": matrix_to_axis_angle(ori[:, 6].transpose(-1, -2) @ prev_ori), "imu_ori": ori[:, :6],
             "obj_ori": ori[:, 6], "obj_acc": acc[:, 6]}  # fmt: skip
        x = {k: v[None] for k, v in x.items()}  # T = 1
        st = carry["states"]
        s1, st1, still = self._stage1(x, st["stage1"], carry["still"])
        pose_out, st2 = self._stage2_pose(x, carry["offsets"], st["stage2"])
        jr = pose_out["joints_rel"]
        tr, st2b = self._stage2_translation(x, pose_out, jr if carry["prev_jr"] is None else carry["prev_jr"], st["stage2"])
        root = carry["root"] + tr["root_vel"][0] / cfg.fps
        if cfg.floor_constraint:
            root = torch.cat([root[:, :1], torch.maximum(root[:, 1:2], self._floor(jr)[0][:, None]), root[:, 2:]], -1)
        ins, g_in, wrist_world = self._stage3_inputs(x, s1, jr, root[None])
        s3, st3, p = self._stage3_frame(ins, g_in, wrist_world, x["obj_ori"], s1["contact_prior"], st["stage3"],
                                        carry["obj_pos"], s1["obj_vel"])  # fmt: skip
        new = {"states": {"stage1": st1, "stage2": {**st2, **st2b}, "stage3": st3}, "offsets": carry["offsets"],
               "last_acc": acc, "last_ori": ori, "prev_obj_ori": ori[:, 6], "still": still, "prev_jr": jr,
               "root": root, "obj_pos": p[0]}  # fmt: skip
        out = {**s1, **{k: v for k, v in pose_out.items() if k != "context"}, **tr, **s3}
        out = {k: v[0] for k, v in out.items()}
        out.update(root=root, joints=jr[0] + root[:, None])
        return new, out


def inputs_to_torch(x, init, batch: bool = True):
    """``Inputs`` / ``InitState`` (jax or numpy) -> dicts of float tensors; ``batch=False`` adds
    a batch axis of 1 (x may be None)."""
    keys = ("body", "body_world", "obj", "obj_drot", "imu_ori", "obj_ori", "obj_acc")
    add = (lambda a: a[None]) if not batch else (lambda a: a)
    xb = None if x is None else {k: add(_f(getattr(x, k))) for k in keys}
    ib = {k: add(_f(getattr(init, k))) for k in ("pose", "root", "offsets", "joints", "joint_vel", "obj_pos", "obj_rot",
                                                 "obj_vel")}  # fmt: skip
    return xb, ib


# ------------------------------------------------------------------------------ training (joint II + III)
def _masked_mean(x, m):
    m = m.to(x.dtype).reshape(m.shape + (1,) * (x.ndim - m.ndim)).expand(x.shape)
    return (x * m).sum() / torch.clamp(m.sum(), min=1.0)


def _l2(a, b, m):
    return _masked_mean(torch.sqrt(((a - b) ** 2).sum(-1) + 1e-12), m)


def _bvel(p, fps):  # (B, T, ...) backward difference, zero at t = 0
    return torch.cat([torch.zeros_like(p[:, :1]), p[:, 1:] - p[:, :-1]], 1) * fps


def _smooth(x, m):
    return _masked_mean((x[:, 1:] - x[:, :-1]) ** 2, m[:, 1:] & m[:, :-1])


def window_inputs(cfg, batch):
    """Sampler windows (tensors (B, T, ...)) -> (xb, ib) for ``forward_batch``, as
    ``train.window_model_inputs`` without augmentation (S0 from frame 0, zero velocities;
    valid samples assumed, so no hold)."""
    acc, ori, oacc, oori = batch["imu_acc"], batch["imu_ori"], batch["obj_imu_acc"], batch["obj_imu_ori"]
    b, bw = body_features(acc, ori, cfg.acc_scale)
    prev = torch.cat([oori[:, :1], oori[:, :-1]], 1)
    xb = {"body": b, "body_world": bw, "obj": torch.cat([oacc / cfg.acc_scale, matrix_to_r6d(oori)], -1),
          "obj_drot": matrix_to_axis_angle(oori.transpose(-1, -2) @ prev), "imu_ori": ori, "obj_ori": oori,
          "obj_acc": oacc}  # fmt: skip
    B = acc.shape[0]
    ib = {"pose": batch["pose"][:, 0], "root": batch["root"][:, 0], "offsets": batch["offsets"],
          "joints": batch["joints"][:, 0], "joint_vel": torch.zeros(B, 24, 3), "obj_pos": batch["obj_pos"][:, 0],
          "obj_rot": oori[:, 0], "obj_vel": torch.zeros(B, 3)}  # fmt: skip
    return xb, ib


def joint_loss(twin, batch, weights) -> torch.Tensor:
    """The Stage II+III joint loss of ``train.stage_losses(stage="joint")`` (no augmentation) on
    sampler windows (``batch``: tensors (B, T, ...), float32 / bool); Stage I runs without
    gradients (frozen), as in the JAX trainer."""
    fps = twin.cfg.fps
    xb, ib = window_inputs(twin.cfg, batch)
    s1, s2, s3, root = twin.forward_time_major({k: v.transpose(0, 1) for k, v in xb.items()}, ib, stage1_grad=False)
    s3 = {k: v.transpose(0, 1) for k, v in s3.items()}
    s2 = {k: v.transpose(0, 1) for k, v in s2.items()}
    root = root.transpose(0, 1)
    mask = batch["mask"]
    vmask = mask.clone()
    vmask[:, 0] = False
    pelvis = batch["imu_ori"][:, :, 0]
    terms = {}
    # Stage II (train.stage2_terms)
    v = _bvel(batch["joints"], fps)[:, :, list(S2.VEL_JOINTS)] @ pelvis  # rows pelvisᵀ v
    terms["joint_vel"] = _masked_mean((s2["joint_vel"] - v) ** 2, vmask)
    gt_global, _ = forward_kinematics(batch["offsets"][:, None], batch["pose"], batch["root"])
    rel = gt_global[:, :, :1].transpose(-1, -2) @ gt_global[:, :, list(S2.POSE_JOINTS)]
    terms["reduced_pose"] = _masked_mean((s2["reduced_pose_6d"] - matrix_to_r6d(rel)) ** 2, mask)
    rv_world = _bvel(batch["root"], fps)
    rv_local = (rv_world[..., None, :] @ pelvis)[..., 0, :]
    terms["root_vel_local"] = _masked_mean((s2["root_vel_local"] - rv_local) ** 2, vmask)
    terms["root_vel_world"] = _masked_mean((s2["root_vel"] - rv_world) ** 2, vmask)
    terms["root_trans"] = _l2(root, batch["root"], mask)
    wrists = s2["joints_rel"][:, :, 20:22] + root[:, :, None]
    terms["wrist"] = _l2(wrists, batch["joints"][:, :, 20:22], mask[..., None])
    fl, fy = s2["foot_contact_logits"], batch["foot_contact"].float()
    terms["foot_contact"] = _masked_mean(fl.clamp(min=0) - fl * fy + torch.log1p(torch.exp(-fl.abs())), mask)
    # Stage III (train.stage3_terms)
    gt, contact, R_O = batch["obj_pos"], batch["contact"], batch["obj_imu_ori"]
    terms["obj_trans"] = _l2(s3["obj_pos"], gt, mask)
    terms["obj_trans_imu"] = _l2(s3["obj_pos_imu"], gt, mask)
    d_gt = ((gt[:, :, None] - batch["joints"][:, :, 20:22])[..., None, :] @ R_O[:, :, None])[..., 0, :]
    len_gt = torch.sqrt((d_gt**2).sum(-1) + 1e-12)
    cmask = contact & mask[..., None]
    terms["offset_dir"] = _masked_mean(1.0 - (s3["offset_dir"] * d_gt / len_gt[..., None]).sum(-1), cmask)
    terms["offset_len"] = _masked_mean((s3["offset_len"] - len_gt).abs(), cmask)
    fk = torch.stack([s3["obj_pos_fk_left"], s3["obj_pos_fk_right"]], 2)
    hoi = ((fk - wrists)[..., None, :] @ R_O[:, :, None])[..., 0, :]
    terms["hoi_offset"] = _masked_mean(torch.sqrt(((hoi - d_gt) ** 2).sum(-1) + 1e-12), cmask)
    v_pred = _bvel(s3["obj_pos"], fps)
    terms["vel_consistency"] = _l2(v_pred, _bvel(gt, fps), vmask)
    amask = vmask.clone()
    amask[:, 1] = False
    terms["acc_consistency"] = _l2(_bvel(v_pred, fps), _bvel(_bvel(gt, fps), fps), amask)
    terms["gate_smooth"] = _smooth(s3["gate_weights"], mask)
    terms["fk_smooth"] = _smooth(fk.flatten(2), mask)
    return sum(weights[k] * v for k, v in terms.items())


def make_train_step(twin, lr=2e-3, weight_decay=1e-4, clip_norm=1.0, weights=None, learn_beta_tau=False):
    """-> step(batch) -> loss: one joint-stage step (forward, backward, global-norm clip,
    AdamW on Stage II + III; β, τ frozen unless ``learn_beta_tau``), as ``train``'s optimiser."""
    from imuhoi_jax.train.loop import DEFAULT_WEIGHTS

    weights = weights or DEFAULT_WEIGHTS
    twin.train()
    for p in twin.stage1.parameters():
        p.requires_grad_(False)
    train = [p for n, p in twin.named_parameters()
             if n.startswith(("stage2.", "stage3.")) and (learn_beta_tau or n not in ("stage3.beta", "stage3.tau"))]  # fmt: skip
    for n, p in twin.stage3.named_parameters():
        if n in ("beta", "tau"):
            p.requires_grad_(learn_beta_tau)
    opt = torch.optim.AdamW(train, lr=lr, weight_decay=weight_decay)

    def step(batch):
        opt.zero_grad(set_to_none=True)
        loss = joint_loss(twin, batch, weights)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(train, clip_norm)
        opt.step()
        return loss.detach()

    return step
