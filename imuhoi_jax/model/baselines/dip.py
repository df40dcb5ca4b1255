"""DIP* backbone (Huang et al. 2018, "Deep Inertial Poser"): a stacked bidirectional LSTM poser.

Structure: Linear(54 -> H) -> ReLU -> bidirectional LSTM (``dip_layers`` layers, H per direction;
layer l > 0 reads both directions of layer l - 1) -> Linear(2 H -> 10 x 6D): the root-relative
rotations of the non-sensor joints ``stage2.POSE_JOINTS``, assembled into the body as Stage II
does (sensor joints from the IMUs, leaf joints copy their parent). Published size: 2 x 512 per
direction, 60 fps, SMPL pose of 15 joints; here ``dip_hidden`` (default 128), 30 fps, the reduced
pose of this project. DIP's auxiliary acceleration-reconstruction output is omitted.

Training (DIP's recipe): the bidirectional LSTM runs over the whole training window
(``offline=True``). Evaluation (DIP's online mode): for every frame t the network runs on its own
window of ``dip_past`` past and ``dip_future`` future frames [t - P, t + F] (clipped to the
sequence; frames outside it are masked, i.e. the LSTMs start / stop at the sequence ends) and frame
t's output is kept. DIP's choice is P = 20, F = 5 at 60 fps (latency 83 ms); we keep the frame
counts at 30 fps, so the latency is F / fps = 5 / 30 s = 167 ms and outputs at t depend on inputs
up to t + 5 only.

Root: DIP has no translation. For the with-root protocol only (the paper reports DIP* without
root), the root follows a parameter-free stance-foot heuristic: the lower of the two feet (FK
height) is planted, so the root moves by minus its FK displacement; integrated from S0.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax.model import body, nn
from imuhoi_jax.model.baselines import common as C

HAS_TRANSLATION = False  # no learned root (the stance-foot heuristic is not trained)


def init_params(key, bcfg):
    h = C.HostInit(key)
    H = bcfg.dip_hidden
    return {
        "linear1": h.linear(54, H),
        "bilstm": h.bilstm(H, H, bcfg.dip_layers),
        "linear2": C.shift_to_rest(h.linear(2 * H, 6 * C.N_POSE), C.N_POSE),
    }


def window_indices(T: int, past: int, future: int):
    """(W, T) frame indices of the sliding windows (W = past + 1 + future; row ``past`` is t
    itself) and their validity inside [0, T)."""
    idx = np.arange(T)[None, :] + np.arange(-past, future + 1)[:, None]
    return np.clip(idx, 0, T - 1), (idx >= 0) & (idx < T)


def apply(p, bcfg, x, init, offline: bool = False) -> dict:
    """x: ``inputs.Inputs`` (T frames); init: ``InitState``. -> the backbone dict (common)."""
    feats = jax.nn.relu(nn.linear(p["linear1"], x.body))  # (T, H)
    T = feats.shape[0]
    if offline:
        h = C.bilstm_scan(p["bilstm"], feats)
    else:
        idx, valid = window_indices(T, bcfg.dip_past, bcfg.dip_future)
        h = C.bilstm_scan(p["bilstm"], feats[idx], jnp.asarray(valid))[bcfg.dip_past]  # (T, 2H)
    r6d = nn.linear(p["linear2"], h).reshape(T, C.N_POSE, 6)
    out = C.body_from_reduced(r6d, x, init.offsets)
    jr = out["joints_rel"]
    feet = np.asarray(body.FOOT_JOINTS)
    lower_left = jr[:, feet[0], 1] <= jr[:, feet[1], 1]
    planted = jnp.stack([lower_left, ~lower_left], -1).astype(jnp.float32)
    v = C.stance_velocity(jr, planted, bcfg.fps)
    out["root_vel"] = v
    out["root"] = C.integrate_root(bcfg, init, v, jr, floor=False)
    return out
