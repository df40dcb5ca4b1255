"""Differentiable analysis of the contact-gated object fusion (paper Eq. 7-9; DESIGN section 5).

Everything of the model that does not depend on the fusion's free quantities is computed ONCE
(``prepare``): Stage I (contact prior π, object velocity v̂_O), Stage II (wrists), and the
Stage III heads (FK hypotheses p_L, p_R and the gate's logits z from its LSTM, none of which read
the fused output). What remains is ONE small program, ``fuse``: the gate (Eq. 8) and the fused
recurrence (Eq. 7 + 9, ``stage3.fuse_sequence``) as a function of

    β, τ (scalars), δz (T, 3) gate-logit perturbations, δlogπ (T, 3) log-prior perturbations,
    δℓ (T, 2) Stage I contact-logit perturbations,

    π'  = contact_prior(σ(ℓ + δℓ))                       (Eq. 3; π' = π at δℓ = 0)
    w_t = softmax((z_t + δz_t + β (log(π'_t + 1e-6) + δlogπ_t)) / τ)      (Eq. 8)
    p_IMU(t) = p̂_O(t-1) + v̂_O(t) Δt,   p̂_O(t) = Σ_k w_t,k p_k(t)         (Eq. 7, 9)

whose derivatives are taken with ``jax.grad`` / ``jax.jacrev`` and whose grids with ``jax.vmap``.
At zero perturbation and the model's own β, τ (``params["stage3"]["beta"/"tau"]``) it reproduces
``model.run``'s ``obj_pos`` (tests check it, and that d/dβ equals the gradient through
``model.run_stage3`` with β substituted in the parameter tree). The perturbations act on Eq. 8
only: the contact probabilities also feed the FK-branch and gate LSTMs, a path this analysis holds
fixed (it is the fusion that is analysed, not the networks).

Per-frame object error e_t = |p̂_O(t) - p_O(t)| (cm); Obj Err = mean_t e_t (``metrics.obj_err``).

- ``obj_err_grad``: Obj Err and d(Obj Err)/dβ, d(Obj Err)/dτ.
- ``sensitivity``: S[t, t'] = |∂e_t / ∂δ_{t'}| (2-norm over the perturbed components) for δ = δz,
  δlogπ or δℓ. Causal: S[t, t'] = 0 for t' > t. Windowed: frames are cut into windows of W
  frames; inside window k (frames kW .. kW+W-1) the recurrence restarts from the *unperturbed*
  fused state p̂_O(kW - 1) and S is computed only for t, t' in the same window (entries across
  windows are not computed: NaN in ``assemble``, except the causal zeros t' > t). The influence
  of t' on t decays as the product of the IMU weights Π_{s=t'+1..t} w_IMU(s) (the only path from
  one frame to the next is the IMU branch), so a window longer than the gate's IMU "memory" loses
  little. Since δlogπ enters as
  β δlogπ next to δz, S_prior = β S_gate exactly (a test checks it); δℓ is the informative prior
  perturbation (it passes through σ, Eq. 3 and the log).
- ``sweep``: Obj Err and the mean gate entropy on a β x τ grid (vmap).
- ``counterfactuals``: Obj Err with the ground-truth contact prior (``gt_prior``), the FK-only and
  IMU-only heads, and each branch alone.
- ``analyze``: all of it for one sequence -> (JSON-able results, arrays for the figures);
  ``write_figures`` draws weights.png, branch_errors.png, sensitivity.png, sweep.png and
  physics.png (the ``physics`` cues beside the gate, DESIGN 13; ``physics_arrays``).

Docs: docs/analysis.md.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from . import metrics, stage1, stage3
from .geometry import safe_norm

CM = metrics.CM
GT_PRIOR_EPS = 0.01  # ground-truth prior label smoothing: π_gt = (1 - ε) [c_L, c_R, 1 - max] + ε
LOG_EPS = 1e-6  # the 1e-6 of stage3.gate_logits: log(π + 1e-6)
WRT = ("gate", "prior", "contact")  # sensitivity targets: δz (3), δlogπ (3), δℓ (2)
BRANCHES = ("fusion", "fk_left", "fk_right", "imu_branch")
DEFAULT_BETAS = (0.0, 1.0, 2.0, 5.0, 10.0)
DEFAULT_TAUS = (0.5, 1.0, 2.0, 5.0, 10.0)


@struct.dataclass
class Fixed:
    """The fixed part of Stage III for one sequence (T frames; world frame, m, m/s).

    z (T, 3) gate logits (gate LSTM output, before the prior); contact_logits (T, 2) Stage I
    effective contact logits ℓ (π = contact_prior(σ(ℓ))); prior (T, 3) π; p_left, p_right (T, 3)
    FK hypotheses; obj_vel (T, 3) v̂_O; p0 (3,) p̂_O(-1) = p_O(0) of S0; gt_obj_pos (T, 3) p_O;
    obj_pos_imu_only (T, 3) the IMU-only head; model_obj_pos (T, 3) ``model.run_stage3``'s fused
    output at the model's β, τ; beta, tau () the model's β, τ. dt (static): 1 / fps.
    """

    z: jax.Array
    contact_logits: jax.Array
    prior: jax.Array
    p_left: jax.Array
    p_right: jax.Array
    obj_vel: jax.Array
    p0: jax.Array
    gt_obj_pos: jax.Array
    obj_pos_imu_only: jax.Array
    model_obj_pos: jax.Array
    beta: jax.Array
    tau: jax.Array
    dt: float = struct.field(pytree_node=False, default=1.0 / 30.0)
    contact_cap: bool = struct.field(pytree_node=False, default=False)  # cfg.gate_contact_cap

    @property
    def n_frames(self) -> int:
        return int(self.z.shape[-2])


# ------------------------------------------------------------------------------ preparation
def with_beta_tau(params, beta, tau):
    """The parameter tree with params["stage3"]["beta"/"tau"] replaced (a new tree; traceable)."""
    return {**params, "stage3": {**params["stage3"], "beta": jnp.asarray(beta, jnp.float32),
                                 "tau": jnp.asarray(tau, jnp.float32)}}  # fmt: skip


def _prepare(params, cfg, x, init, gt_obj_pos, root_override):
    from . import model

    s1 = model.run_stage1(params, cfg, x, init)
    s2, root = model.run_stage2(params, cfg, x, init, s1["phys"])
    if root_override is not None:
        root = jnp.asarray(root_override, jnp.float32).reshape(root.shape)
    s3 = model.run_stage3(params, cfg, x, init, s1, s2["joints_rel"], root, head="fusion")
    p3 = params["stage3"]
    aux = {"stage1": s1, "joints_rel": s2["joints_rel"], "root": root, "root_vel": s2["root_vel"],
           "root_vel_learned": s2.get("root_vel_learned", s2["root_vel"])}  # fmt: skip
    if "offset_len" in s3:
        aux["offset_len"] = s3["offset_len"]
    return aux, Fixed(
        z=s3["gate_logits"], contact_logits=s1["contact_logits"], prior=s1["contact_prior"],
        p_left=s3["obj_pos_fk_left"], p_right=s3["obj_pos_fk_right"], obj_vel=s1["obj_vel"],
        p0=jnp.asarray(init.obj_pos, jnp.float32), gt_obj_pos=jnp.asarray(gt_obj_pos, jnp.float32),
        obj_pos_imu_only=s3["obj_pos_imu_only"], model_obj_pos=s3["obj_pos"],
        beta=jnp.asarray(p3["beta"], jnp.float32), tau=jnp.asarray(p3["tau"], jnp.float32), dt=1.0 / cfg.fps,
        contact_cap=bool(cfg.gate_contact_cap),
    )  # fmt: skip


_prepare_jit = jax.jit(_prepare, static_argnums=1)


def prepare(params, cfg, x, init, gt_obj_pos, root_override=None, return_aux: bool = False):
    """Run Stages I, II and the Stage III heads once (jitted). x: ``inputs.Inputs`` (T frames);
    init: ``inputs.InitState``; gt_obj_pos (T, 3) the ground-truth object positions; root_override
    (T, 3) the ground-truth root for the "without root translation" protocol (None: predicted).
    -> ``Fixed``; with ``return_aux`` (Fixed, {"stage1": Stage I out dict (with "phys", the
    ``physics`` cues), "joints_rel" (T, 24, 3), "root" (T, 3)}, the inputs of ``model.run_stage3``,
    and "root_vel", "root_vel_learned" (T, 3) of Stage II, "offset_len" (T, 2) of Stage III)."""
    T = x.n_frames
    gt = np.asarray(gt_obj_pos, np.float32)
    if gt.shape != (T, 3):
        raise ValueError(f"gt_obj_pos: expected shape ({T}, 3), found {gt.shape}")
    if not np.isfinite(gt).all():
        raise ValueError("gt_obj_pos: contains NaN/Inf; the analysis needs a ground-truth object trajectory")
    if root_override is not None:
        r = np.asarray(root_override, np.float32)
        if r.shape != (T, 3):
            raise ValueError(f"root_override: expected shape ({T}, 3), found {r.shape}")
    aux, fx = _prepare_jit(params, cfg, x, init, gt, root_override)
    return (fx, aux) if return_aux else fx


# ------------------------------------------------------------------------------ the program
def _zeros(fx: Fixed, n: int):
    return jnp.zeros(fx.z.shape[:-1] + (n,), fx.z.dtype)


def gate_weights(fx: Fixed, beta, tau, dz=None, dlogpi=None, dlogit=None, head: str = "fusion"):
    """Paper Eq. (8) with perturbations (``stage3.gate_weights``). dz, dlogpi (T, 3), dlogit
    (T, 2) or None (zero). -> w (T, 3) over (L, R, IMU)."""
    prior = fx.prior if dlogit is None else stage1.contact_prior(jax.nn.sigmoid(fx.contact_logits + dlogit))
    z = fx.z
    if dz is not None:
        z = z + dz
    if dlogpi is not None:  # β (log(π + 1e-6) + δlogπ) = β log(π + 1e-6) + β δlogπ
        z = z + beta * dlogpi
    cap = None
    if fx.contact_cap:
        cap = jax.nn.sigmoid(fx.contact_logits if dlogit is None else fx.contact_logits + dlogit)
    return stage3.gate_weights(z, prior, beta, tau, head, cap)


def fuse(fx: Fixed, beta, tau, dz=None, dlogpi=None, dlogit=None) -> dict:
    """The Stage III fusion program (paper Eq. 7-9) from the fixed heads. -> {"obj_pos" (T, 3)
    p̂_O, "obj_pos_imu" (T, 3) the IMU branch, "gate_weights" (T, 3), "obj_pos_fk_only" (T, 3)
    the FK-only head at the same β, τ and perturbations}."""
    w = gate_weights(fx, beta, tau, dz, dlogpi, dlogit)
    p, p_imu = stage3.fuse_sequence(fx.p0, w, fx.p_left, fx.p_right, fx.obj_vel, fx.dt)
    w_fk = gate_weights(fx, beta, tau, dz, dlogpi, dlogit, head="fk_only")
    return {"obj_pos": p, "obj_pos_imu": p_imu, "gate_weights": w,
            "obj_pos_fk_only": w_fk[..., 0:1] * fx.p_left + w_fk[..., 1:2] * fx.p_right}  # fmt: skip


def frame_errors(pred, gt):
    """e_t = |p̂_O(t) - p_O(t)| in cm. (T, 3), (T, 3) -> (T,)."""
    return safe_norm(pred - gt) * CM


def obj_err(fx: Fixed, beta, tau, dz=None, dlogpi=None, dlogit=None):
    """Obj Err (cm) of the fused output: mean_t |p̂_O(t) - p_O(t)| (``metrics.obj_err``). -> ()."""
    s, n = metrics.obj_err(fuse(fx, beta, tau, dz, dlogpi, dlogit)["obj_pos"], fx.gt_obj_pos)
    return s / n


@jax.jit
def obj_err_grad(fx: Fixed, beta, tau):
    """-> (Obj Err (cm), d(Obj Err)/dβ (cm per unit β), d(Obj Err)/dτ (cm per unit τ))."""
    val, (gb, gt) = jax.value_and_grad(obj_err, argnums=(1, 2))(fx, jnp.float32(beta), jnp.float32(tau))
    return val, gb, gt


_run_jit = jax.jit(fuse)
_obj_err_jit = jax.jit(obj_err)


def run(fx: Fixed, beta=None, tau=None, dz=None, dlogpi=None, dlogit=None) -> dict:
    """``fuse`` jitted, at the model's β, τ unless given. -> dict of (T, ...) arrays."""
    beta = fx.beta if beta is None else jnp.float32(beta)
    tau = fx.tau if tau is None else jnp.float32(tau)
    return _run_jit(fx, beta, tau, dz, dlogpi, dlogit)


# ------------------------------------------------------------------------------ sensitivity
def _windows(fx: Fixed, p_fused, W: int):
    """Cut the sequence into n_w = ceil(T / W) windows of W frames (the last one padded by
    repeating its final frame: padding lies after every real frame, so causally it cannot reach
    them). Window k starts from the unperturbed fused state p̂_O(kW - 1) (p0 for k = 0).
    -> Fixed with leading (n_w, W) time axes and p0 (n_w, 3)."""
    T = fx.n_frames
    n_w = -(-T // W)
    pad = n_w * W - T

    def cut(a):
        a = jnp.concatenate([a, jnp.repeat(a[-1:], pad, 0)], 0) if pad else a
        return a.reshape((n_w, W) + a.shape[1:])

    starts = jnp.concatenate([fx.p0[None], p_fused[W - 1 : (n_w - 1) * W : W]], 0) if n_w > 1 else fx.p0[None]
    return fx.replace(
        z=cut(fx.z), contact_logits=cut(fx.contact_logits), prior=cut(fx.prior), p_left=cut(fx.p_left),
        p_right=cut(fx.p_right), obj_vel=cut(fx.obj_vel), p0=starts, gt_obj_pos=cut(fx.gt_obj_pos),
        obj_pos_imu_only=cut(fx.obj_pos_imu_only), model_obj_pos=cut(fx.model_obj_pos),
        beta=jnp.broadcast_to(fx.beta, (n_w,)), tau=jnp.broadcast_to(fx.tau, (n_w,)),
    )  # fmt: skip


def _window_jacobian(fw: Fixed, beta, tau, wrt: str):
    """∂e_t/∂δ_{t'} on one window (unbatched fw, W frames). -> (W, W, k)."""
    k = 2 if wrt == "contact" else 3

    def errs(d):
        kw = {"gate": "dz", "prior": "dlogpi", "contact": "dlogit"}[wrt]
        return frame_errors(fuse(fw, beta, tau, **{kw: d})["obj_pos"], fw.gt_obj_pos)

    return jax.jacrev(errs)(_zeros(fw, k))


def _sensitivity_blocks(fx: Fixed, beta, tau, W: int, wrt: str):
    p = fuse(fx, beta, tau)["obj_pos"]
    fw = _windows(fx, p, W)
    J = jax.vmap(lambda f: _window_jacobian(f, beta, tau, wrt))(fw)  # (n_w, W, W, k)
    return jnp.sqrt(jnp.sum(J * J, -1)), J


_sensitivity_jit = jax.jit(_sensitivity_blocks, static_argnums=(3, 4))


def sensitivity(fx: Fixed, beta=None, tau=None, window: int = 150, wrt: str = "gate", return_jacobian: bool = False):
    """Windowed causal sensitivity S[t, t'] = |∂e_t / ∂δ_{t'}| (2-norm over δ's components; e in cm).

    wrt: "gate" (δz, per unit logit), "prior" (δlogπ, per unit log-prior), "contact" (δℓ, per unit
    Stage I contact logit). window: W (capped at T). -> blocks (n_w, W, W) float32 numpy, with
    blocks[k, i, j] = S[kW + i, kW + j] (rows and columns beyond T are padding); with
    ``return_jacobian`` also the signed Jacobian (n_w, W, W, k). ``assemble`` gives (T, T).
    """
    if wrt not in WRT:
        raise ValueError(f"wrt: expected one of {WRT}, found {wrt!r}")
    if int(window) < 1:
        raise ValueError(f"window: expected >= 1 frames, found {window}")
    beta = fx.beta if beta is None else jnp.float32(beta)
    tau = fx.tau if tau is None else jnp.float32(tau)
    W = min(int(window), fx.n_frames)
    S, J = _sensitivity_jit(fx, beta, tau, W, wrt)
    return (np.asarray(S), np.asarray(J)) if return_jacobian else np.asarray(S)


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


# ------------------------------------------------------------------------------ sweep
def _sweep(fx: Fixed, betas, taus):
    def one(b, t):
        w = gate_weights(fx, b, t)
        ent = jnp.mean(jnp.sum(jax.scipy.special.entr(w), -1))
        return obj_err(fx, b, t), ent

    B, Tg = jnp.meshgrid(betas, taus, indexing="ij")
    e, h = jax.vmap(one)(B.reshape(-1), Tg.reshape(-1))
    return e.reshape(B.shape), h.reshape(B.shape)


_sweep_jit = jax.jit(_sweep)


def sweep(fx: Fixed, betas, taus):
    """Obj Err (cm) and mean gate entropy (nats; log 3 = uniform) on the grid betas x taus (vmap).
    -> (obj_err (nβ, nτ), entropy (nβ, nτ)) numpy; row i = betas[i], column j = taus[j]."""
    betas = np.asarray(betas, np.float32).reshape(-1)
    taus = np.asarray(taus, np.float32).reshape(-1)
    if betas.size == 0 or taus.size == 0:
        raise ValueError("sweep: betas and taus need at least one value each")
    if (taus <= 0).any():
        raise ValueError(f"sweep: every tau must be > 0, found {taus.tolist()}")
    e, h = _sweep_jit(fx, jnp.asarray(betas), jnp.asarray(taus))
    return np.asarray(e), np.asarray(h)


# ------------------------------------------------------------------------------ counterfactuals
def gt_prior(contact, eps: float = GT_PRIOR_EPS):
    """The ground-truth contact prior: π_gt = (1 - ε) [c_L, c_R, 1 - max(c_L, c_R)] + ε (label
    smoothing keeps log π finite and lets the gate's z still matter a little). contact (T, 2)
    bool / 0-1 -> (T, 3) float32."""
    c = np.asarray(contact, np.float32)
    if c.ndim != 2 or c.shape[1] != 2:
        raise ValueError(f"contact: expected shape (T, 2), found {c.shape}")
    if not 0.0 <= eps < 1.0:
        raise ValueError(f"eps: expected 0 <= eps < 1, found {eps}")
    raw = np.concatenate([c, 1.0 - c.max(-1, keepdims=True)], -1)
    return ((1.0 - eps) * raw + eps).astype(np.float32)


def gt_prior_delta(fx: Fixed, contact, eps: float = GT_PRIOR_EPS):
    """δlogπ that makes the program's prior the ground-truth one: log(π_gt + 1e-6) - log(π + 1e-6).
    -> (T, 3)."""
    pg = jnp.asarray(gt_prior(contact, eps))
    if pg.shape != fx.prior.shape:
        raise ValueError(f"contact: expected {fx.prior.shape[0]} frames, found {pg.shape[0]}")
    return jnp.log(pg + LOG_EPS) - jnp.log(fx.prior + LOG_EPS)


def counterfactuals(fx: Fixed, contact=None, beta=None, tau=None, eps: float = GT_PRIOR_EPS) -> dict:
    """Obj Err (cm) of: the model ("fusion"), the ground-truth prior ("gt_prior", needs contact
    (T, 2)), the FK-only head, the IMU-only head, and each branch of the fused run (FK-L, FK-R,
    the IMU branch p_IMU). -> {name: float}."""
    beta = fx.beta if beta is None else jnp.float32(beta)
    tau = fx.tau if tau is None else jnp.float32(tau)
    base = _run_jit(fx, beta, tau, None, None, None)
    gt = fx.gt_obj_pos

    def err(p):
        return float(metrics.obj_err_cm(p, gt))

    out = {"fusion": err(base["obj_pos"]), "fk_only": err(base["obj_pos_fk_only"]),
           "imu_only": err(fx.obj_pos_imu_only), "fk_left": err(fx.p_left), "fk_right": err(fx.p_right),
           "imu_branch": err(base["obj_pos_imu"])}  # fmt: skip
    if contact is not None:
        out["gt_prior"] = float(_obj_err_jit(fx, beta, tau, None, gt_prior_delta(fx, contact, eps), None))
    return out


# ------------------------------------------------------------------------------ everything
def _field(seq, key):
    v = seq.get(key) if isinstance(seq, dict) else getattr(seq, key, None)
    return None if v is None else np.asarray(v)


def analyze(params, cfg, seq, window: int = 150, betas=DEFAULT_BETAS, taus=DEFAULT_TAUS,
            protocol: str = "with_root", gt_prior_eps: float = GT_PRIOR_EPS, progress=None):  # fmt: skip
    """All analyses for one sequence with ground truth (a ``data.Sequence`` or a mapping with the
    schema-1 keys; needs the IMU keys, pose, root, obj_pos, and contact for the GT-prior run).
    protocol: "with_root" (the model's root) or "without_root" (the ground-truth root drives the
    wrists of Stage III). progress: optional callable(str) told before each step.

    -> (results: JSON-able dict (see docs/analysis.md), arrays: dict of numpy arrays for the
    figures and ``analysis.npz``)."""
    from . import inputs

    say = progress or (lambda s: None)
    if protocol not in ("with_root", "without_root"):
        raise ValueError(f"protocol: expected 'with_root' or 'without_root', found {protocol!r}")
    gt_pos = _field(seq, "obj_pos")
    if gt_pos is None:
        raise ValueError("the input has no 'obj_pos' (T, 3): the analysis needs the ground-truth object trajectory")
    contact = _field(seq, "contact")
    say("Stage I, II and the Stage III heads")
    init = inputs.init_from_ground_truth(seq)
    x = inputs.prepare_inputs(seq, cfg, init)
    root = None
    if protocol == "without_root":
        root = _field(seq, "root")
    fx, aux = prepare(params, cfg, x, init, gt_pos, root, return_aux=True)
    phys_arrays = physics_arrays(aux, seq, float(cfg.fps))
    T = fx.n_frames
    beta, tau = float(fx.beta), float(fx.tau)
    W = min(int(window), T)

    say("fusion program and d(Obj Err)/d(beta, tau)")
    base = jax.tree.map(np.asarray, run(fx))
    err0, g_beta, g_tau = (float(v) for v in obj_err_grad(fx, beta, tau))
    model_gap = float(np.abs(base["obj_pos"] - np.asarray(fx.model_obj_pos)).max())

    say("sensitivity maps (jacrev over one window at a time)")
    S = {w: sensitivity(fx, beta, tau, W, w) for w in WRT}
    lags = {w: lag_profile(S[w], T) for w in WRT}

    say("beta-tau sweep (vmap)")
    betas = np.asarray(betas, np.float32).reshape(-1)
    taus = np.asarray(taus, np.float32).reshape(-1)
    sw_err, sw_ent = sweep(fx, betas, taus)
    ib, it = np.unravel_index(int(np.nanargmin(sw_err)), sw_err.shape)

    say("counterfactuals")
    cf = counterfactuals(fx, contact, beta, tau, gt_prior_eps)
    gt_w = None
    if contact is not None:
        gt_w = np.asarray(run(fx, dlogpi=gt_prior_delta(fx, contact, gt_prior_eps))["gate_weights"])

    gt = np.asarray(fx.gt_obj_pos)
    branch_err = {
        "fusion": np.asarray(frame_errors(base["obj_pos"], gt)),
        "fk_left": np.asarray(frame_errors(fx.p_left, gt)),
        "fk_right": np.asarray(frame_errors(fx.p_right, gt)),
        "imu_branch": np.asarray(frame_errors(base["obj_pos_imu"], gt)),
        "fk_only": np.asarray(frame_errors(base["obj_pos_fk_only"], gt)),
        "imu_only": np.asarray(frame_errors(fx.obj_pos_imu_only, gt)),
    }
    w = base["gate_weights"]
    ent = -np.sum(np.where(w > 0, w * np.log(np.maximum(w, 1e-30)), 0.0), -1)

    def summary(name):
        s = S[name]
        valid = s[np.isfinite(s)]
        return {"window": W, "n_windows": int(s.shape[0]), "max": float(valid.max()),
                "mean_by_lag": _list(lags[name][:31]),
                "units": {"gate": "cm per unit gate logit", "prior": "cm per unit log prior",
                          "contact": "cm per unit contact logit"}[name]}  # fmt: skip

    results = {
        "n_frames": T, "fps": float(cfg.fps), "protocol": protocol, "beta": beta, "tau": tau,
        "obj_err_cm": err0,
        "model_obj_pos_max_abs_diff_m": model_gap,
        "gradients": {"d_obj_err_d_beta": g_beta, "d_obj_err_d_tau": g_tau, "units": "cm per unit"},
        "sensitivity": {w: summary(w) for w in WRT},
        "sweep": {"beta": _list(betas), "tau": _list(taus), "obj_err_cm": _list(sw_err),
                  "gate_entropy": _list(sw_ent),
                  "best": {"beta": float(betas[ib]), "tau": float(taus[it]), "obj_err_cm": float(sw_err[ib, it])}},
        "counterfactuals": {"obj_err_cm": cf, "gt_prior_eps": float(gt_prior_eps)},
        "gate": {"mean_weights": _list(w.mean(0)), "mean_entropy": float(ent.mean()),
                 "max_entropy": math.log(3.0)},
    }  # fmt: skip
    if phys_arrays:
        results["physics"] = physics_summary(phys_arrays, contact)
    if contact is not None:
        c = np.asarray(contact, bool)
        results["gate"]["mean_weights_by_gt_contact"] = {
            name: (_list(w[m].mean(0)) if m.any() else None)
            for name, m in (("left", c[:, 0]), ("right", c[:, 1]), ("none", ~c.any(-1)))
        }
    arrays = {
        "gate_weights": w, "gate_weights_gt_prior": gt_w, "contact_prior": np.asarray(fx.prior),
        "contact_gt": None if contact is None else np.asarray(contact, bool),
        "obj_pos": base["obj_pos"], "obj_pos_imu": base["obj_pos_imu"], "obj_pos_fk_left": np.asarray(fx.p_left),
        "obj_pos_fk_right": np.asarray(fx.p_right), "obj_pos_gt": gt,
        **{f"err_{k}": v for k, v in branch_err.items()},
        **{f"sensitivity_{k}": v for k, v in S.items()},
        **{f"sensitivity_lag_{k}": v for k, v in lags.items()},
        "sweep_beta": betas, "sweep_tau": taus, "sweep_obj_err": sw_err, "sweep_entropy": sw_ent,
        "beta": np.float32(beta), "tau": np.float32(tau), "fps": np.float32(cfg.fps),
        **phys_arrays,
    }  # fmt: skip
    return results, {k: v for k, v in arrays.items() if v is not None}


# ------------------------------------------------------------------------------ physics cues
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
    joints, gt_pos, ori = _field(seq, "joints"), _field(seq, "obj_pos"), _field(seq, "obj_imu_ori")
    if joints is not None and gt_pos is not None and ori is not None:
        p_imu = np.asarray(gt_pos, np.float64)
        rot, ref = _field(seq, "obj_rot"), _field(seq, "obj_ref_offset")
        if rot is not None and ref is not None:
            p_imu = p_imu - np.einsum("tij,j->ti", rot, ref)
        d = p_imu[:, None, :] - np.asarray(joints, np.float64)[:, list(stage1.HAND_JOINTS), :]  # (T, 2, 3) world
        r = np.einsum("tji,tsj->tsi", np.asarray(ori, np.float64), d)  # R_O^T d
        out["offset_len_gt"] = np.linalg.norm(r, axis=-1).astype(np.float32)
    root = _field(seq, "root")
    if root is not None and len(root) > 1:
        out["root_vel_gt"] = (np.gradient(np.asarray(root, np.float64), axis=0) * fps).astype(np.float32)
    return out


def _hspeed(v):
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
    speeds = {name: _mean(_hspeed(pa[k])) for name, k in (("fused", "root_vel"), ("learned", "root_vel_learned"),
                                                           ("inertial", "phys_root_vel"), ("gt", "root_vel_gt"))
              if k in pa}  # fmt: skip
    if speeds:
        out["root_speed_mean_m_s"] = speeds
    if "phys_stride_ready" in pa:
        out["stride_ready_share"] = _mean(pa["phys_stride_ready"] > 0.5)
    return out


def _list(a):
    a = np.asarray(a, np.float64)
    return [None if not np.isfinite(v) else float(v) for v in a.reshape(-1)] if a.ndim <= 1 else [_list(r) for r in a]


# ------------------------------------------------------------------------------ figures
_COL = {"L": "#2874a6", "R": "#c0392b", "IMU": "#7d3c98", "fusion": "#111111", "hold": "#1e8449"}


def _finish(plt, fig, path, title, rect=None):
    """Common tail of the figures: optional title, tight layout, save, close. -> path."""
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout(**({} if rect is None else {"rect": rect}))
    fig.savefig(path)
    plt.close(fig)
    return path


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _runs(mask):
    """[(start, length)] of the True runs of a (T,) bool array, in frames."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [(int(a), int(b - a)) for a, b in zip(starts, ends)]


def _contact_strip(ax, contact, fps, T):
    """Ground-truth contact as two bars (L above R) on a thin axis."""
    ax.set_xlim(-0.5 / fps, (T - 0.5) / fps)
    ax.set_ylim(0, 2)
    ax.set_yticks([1.5, 0.5], ["L", "R"])
    ax.tick_params(labelsize=7, length=0)
    ax.set_title("ground-truth contact", fontsize=8, loc="left")
    for k, row in ((0, 1), (1, 0)):
        segs = [((a - 0.5) / fps, n / fps) for a, n in _runs(contact[:, k])]
        ax.broken_barh(segs, (row + 0.1, 0.8), color=_COL["LR"[k]])
    for s in ("top", "right", "left"):
        ax.spines[s].set_visible(False)


def _shade_any(ax, t, contact):
    if contact is not None:
        ax.fill_between(t, 0, 1, where=contact.any(-1), step="mid", color="#999999", alpha=0.12, lw=0,
                        transform=ax.get_xaxis_transform())  # fmt: skip


def _with_strip(plt, contact, n_panels, panel_h, width=7.5):
    """A figure with a contact strip on top (if contact) and n_panels axes below sharing x."""
    strip = contact is not None
    ratios = ([0.42 / panel_h] if strip else []) + [1.0] * n_panels
    fig, axes = plt.subplots(len(ratios), 1, figsize=(width, panel_h * (sum(ratios)) + 0.7), dpi=90, sharex=True,
                             gridspec_kw={"height_ratios": ratios})  # fmt: skip
    axes = list(np.atleast_1d(axes))
    return fig, (axes[0] if strip else None), axes[1:] if strip else axes


def plot_weights(arrays, path, title=""):
    """Gate weights w_L, w_R, w_IMU over time (the model's prior), the Stage I prior π, and the
    weights under the ground-truth prior (if available), below a strip of the ground-truth contact."""
    plt = _plt()
    w, fps = arrays["gate_weights"], float(arrays["fps"])
    T = w.shape[0]
    t = np.arange(T) / fps
    c = arrays.get("contact_gt")
    rows = [("gate weights w", w), ("Stage I contact prior pi = [p_L, p_R, 1 - max]", arrays["contact_prior"])]
    if "gate_weights_gt_prior" in arrays:
        rows.append(("gate weights w with the ground-truth prior (counterfactual)", arrays["gate_weights_gt_prior"]))
    fig, strip, axes = _with_strip(plt, c, len(rows), 1.45)
    if strip is not None:
        _contact_strip(strip, c, fps, T)
    for ax, (name, v) in zip(axes, rows):
        _shade_any(ax, t, c)
        for k, (lab, col) in enumerate((("left FK (L)", _COL["L"]), ("right FK (R)", _COL["R"]),
                                        ("IMU", _COL["IMU"]))):  # fmt: skip
            ax.plot(t, v[:, k], color=col, lw=1.3, label=lab)
        ax.set_ylim(-0.03, 1.03)
        ax.set_title(name, fontsize=8, loc="left")
        ax.tick_params(labelsize=7)
    axes[0].legend(fontsize=6.5, ncol=3, loc="center right", framealpha=0.85)
    axes[-1].set_xlabel("time (s); grey: any ground-truth contact", fontsize=7)
    return _finish(plt, fig, path, title)


def plot_branch_errors(arrays, path, title=""):
    """Per-frame object error (cm, log scale) of the fused output, each branch of the fused run
    (FK-L, FK-R, the IMU branch) and the IMU-only head, below a strip of the ground-truth contact."""
    plt = _plt()
    fps = float(arrays["fps"])
    e = arrays["err_fusion"]
    T = e.shape[0]
    t = np.arange(T) / fps
    c = arrays.get("contact_gt")
    fig, strip, (ax,) = _with_strip(plt, c, 1, 2.6)
    if strip is not None:
        _contact_strip(strip, c, fps, T)
    _shade_any(ax, t, c)
    for key, lab, col, ls in (("err_fk_left", "FK-L", _COL["L"], "-"), ("err_fk_right", "FK-R", _COL["R"], "-"),
                              ("err_imu_branch", "IMU branch", _COL["IMU"], "-"),
                              ("err_imu_only", "IMU-only head", _COL["IMU"], ":"),
                              ("err_fusion", "fusion", _COL["fusion"], "-")):  # fmt: skip
        if key in arrays:
            v = arrays[key]
            ax.plot(t, np.maximum(v, 1e-3), ls, color=col, lw=1.8 if key == "err_fusion" else 1.0,
                    label=f"{lab} ({np.mean(v):.1f})")  # fmt: skip
    ax.set_yscale("log")
    ax.set_ylabel("|p - p_O| (cm)", fontsize=8)
    ax.set_xlabel("time (s); grey: any ground-truth contact; legend: mean over frames (cm)", fontsize=7)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6.5, ncol=5, loc="lower right", framealpha=0.85)
    return _finish(plt, fig, path, title)


def plot_sensitivity(arrays, path, title=""):
    """The sensitivity maps S_gate and S_contact (log colour; t' > t blank = exactly 0, grey = not
    computed, across windows) and the mean S by lag t - t' for all three perturbations."""
    plt = _plt()
    from matplotlib.colors import LogNorm

    fps = float(arrays["fps"])
    T = arrays["gate_weights"].shape[0]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4), dpi=90, gridspec_kw={"width_ratios": [1, 1, 1.1]})
    maps = ((axes[0], "gate", "S_gate = |de_t / dz_t'|"), (axes[1], "contact", "S_contact = |de_t / dl_t'|"))
    for ax, key, name in maps:
        S = assemble(arrays[f"sensitivity_{key}"], T)
        causal = np.tril(np.ones((T, T), bool))
        finite = np.isfinite(S) & causal & (S > 0)
        vmax = float(S[finite].max()) if finite.any() else 1.0
        vmin = max(vmax * 1e-4, 1e-12)
        img = np.where(causal, np.clip(S, vmin, None), np.nan)
        ax.set_facecolor("#bbbbbb")  # NaN: across windows, not computed
        ext = (0, T / fps, T / fps, 0)
        upper = np.where(~causal, 0.0, np.nan)  # t' > t: white (exactly zero)
        ax.imshow(upper, extent=ext, cmap="Greys", vmin=0, vmax=1, interpolation="nearest")
        im = ax.imshow(img, extent=ext, norm=LogNorm(vmin=vmin, vmax=vmax), cmap="magma", interpolation="nearest")
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02).ax.tick_params(labelsize=6)
        ax.set_xlabel("t' (s), perturbed frame", fontsize=7)
        ax.set_ylabel("t (s), error frame", fontsize=7)
        ax.set_title(name + " (cm / unit)", fontsize=8)
        ax.tick_params(labelsize=7)
    ax = axes[2]
    for key, lab, col in (("gate", "gate logit z", "#1f77b4"), ("prior", "log prior (= beta x gate)", "#ff7f0e"),
                          ("contact", "contact logit", "#2ca02c")):  # fmt: skip
        v = arrays[f"sensitivity_lag_{key}"]
        ax.plot(np.arange(len(v)) / fps, v, color=col, lw=1.2, label=lab)
    ax.set_yscale("log")
    ax.set_xlabel("lag t - t' (s)", fontsize=7)
    ax.set_ylabel("mean S (cm / unit)", fontsize=7)
    ax.set_title("influence decay with lag", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6.5)
    fig.text(0.01, 0.01, "maps: white = exactly 0 (t' > t: causal); grey = across windows, not computed; "
             "window = %d frames" % arrays[f"sensitivity_gate"].shape[1], fontsize=6.5)
    return _finish(plt, fig, path, title, rect=(0, 0.04, 1, 1))


def plot_sweep(arrays, path, title=""):
    """Heat maps of Obj Err (cm) and mean gate entropy over the β x τ grid; the model's (β, τ) and
    the best grid point marked."""
    plt = _plt()
    b, t = arrays["sweep_beta"], arrays["sweep_tau"]
    fig, axes = plt.subplots(1, 2, figsize=(8.5, 3.4), dpi=90)
    panels = ((axes[0], "sweep_obj_err", "Obj Err (cm)", "viridis"),
              (axes[1], "sweep_entropy", "mean gate entropy (nats, max log 3 = 1.10)", "cividis"))
    for ax, key, name, cmap in panels:
        v = arrays[key]
        im = ax.imshow(v, origin="lower", aspect="auto", cmap=cmap)
        for i in range(v.shape[0]):
            for j in range(v.shape[1]):
                ax.text(j, i, f"{v[i, j]:.{1 if key == 'sweep_obj_err' else 2}f}", ha="center", va="center",
                        fontsize=6.5, color="w" if v[i, j] < np.nanmean(v) else "k")  # fmt: skip
        ax.set_xticks(range(len(t)), [f"{x:g}" for x in t])
        ax.set_yticks(range(len(b)), [f"{x:g}" for x in b])
        ax.set_xlabel("tau", fontsize=8)
        ax.set_ylabel("beta", fontsize=8)
        ax.set_title(name, fontsize=8)
        ax.tick_params(labelsize=7)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02).ax.tick_params(labelsize=6)
        mb, mt = float(arrays["beta"]), float(arrays["tau"])
        if np.any(np.isclose(b, mb)) and np.any(np.isclose(t, mt)):
            ax.plot(int(np.argmin(np.abs(t - mt))), int(np.argmin(np.abs(b - mb))), "s", mfc="none", mec="r",
                    ms=14, mew=1.5)  # fmt: skip
        if key == "sweep_obj_err":
            i, j = np.unravel_index(int(np.nanargmin(v)), v.shape)
            ax.plot(j + 0.32, i + 0.3, "*", color="#ffdd00", ms=8, mec="k", mew=0.5)
    fig.text(0.01, 0.01, "red square: the model's (beta, tau); star: lowest Obj Err on the grid", fontsize=6.5)
    return _finish(plt, fig, path, title, rect=(0, 0.03, 1, 1))


def _shade(ax, t, mask, color, alpha=0.13):
    if mask is not None and np.any(mask):
        ax.fill_between(t, 0, 1, where=np.asarray(mask, bool), step="mid", color=color, alpha=alpha, lw=0,
                        transform=ax.get_xaxis_transform())  # fmt: skip


def _legend_right(ax):
    ax.legend(fontsize=6.5, loc="upper left", bbox_to_anchor=(1.005, 1.02), framealpha=0.9, borderaxespad=0.2)


def plot_physics(arrays, path, title=""):
    """The physics cues beside the gate (DESIGN 13), five panels sharing the time axis below a
    strip of the ground-truth contact: (1) the gate weights w_L, w_R, w_IMU; (2, 3) per hand the
    rigid-fit residual, the hold score and Stage I's contact probability, that hand's ground-truth
    contact shaded; (4) the latched lever-arm length |phys_lever_arm| per hand, Stage III's FK
    offset length, and the true hand-object offset on that hand's contact frames; (5) the
    horizontal root speed of the model (after and before the inertial fusion), of the inertial
    stride and of the ground truth, frames before stride_ready shaded."""
    plt = _plt()
    w, fps = arrays["gate_weights"], float(arrays["fps"])
    T = w.shape[0]
    t = np.arange(T) / fps
    c = arrays.get("contact_gt")
    fig, strip, axes = _with_strip(plt, c, 5, 1.3, width=9.0)
    if strip is not None:
        _contact_strip(strip, c, fps, T)
    ax = axes[0]
    _shade_any(ax, t, c)
    for k, (lab, col) in enumerate((("w_L (left FK)", _COL["L"]), ("w_R (right FK)", _COL["R"]),
                                    ("w_IMU", _COL["IMU"]))):  # fmt: skip
        ax.plot(t, w[:, k], color=col, lw=1.3, label=lab)
    ax.set_ylim(-0.03, 1.03)
    ax.set_title("gate weights w (grey: any ground-truth contact)", fontsize=8, loc="left")
    _legend_right(ax)
    for s, hand in enumerate(("left", "right")):
        ax = axes[1 + s]
        col = _COL["LR"[s]]
        _shade(ax, t, None if c is None else c[:, s], col)
        top = 1.03
        if "phys_residual" in arrays:
            rho = arrays["phys_residual"][:, s]
            ax.plot(t, rho, color=col, lw=1.3, label="rigid-fit residual rho")
            top = max(top, min(1.6, float(np.nanmax(rho)) * 1.03 if np.isfinite(rho).any() else top))
        if "phys_hold" in arrays:
            ax.plot(t, arrays["phys_hold"][:, s], "--", color=_COL["hold"], lw=1.3, label="hold score")
        if "contact_prob" in arrays:
            ax.plot(t, arrays["contact_prob"][:, s], ":", color=_COL["fusion"], lw=1.3, label="contact prob (Stage I)")
        ax.set_ylim(-0.03, top)
        ax.set_title(f"{hand} hand: rigid fit of forearm and object IMU"
                     + ("" if c is None else f" (shaded: {hand} ground-truth contact)"), fontsize=8, loc="left")
        _legend_right(ax)
    ax = axes[3]
    tops = [10.0]  # y range: the FK offset's 75th percentile (its transient after S0 goes off-scale), others' 95th
    for s, hand in enumerate(("L", "R")):
        col = _COL[hand]
        if "phys_lever_arm_len" in arrays:
            v = arrays["phys_lever_arm_len"][:, s] * CM
            ax.plot(t, v, color=col, lw=1.3, label=f"latched lever arm {hand}")
            tops.append(float(np.nanpercentile(v, 95)))
        if "offset_len" in arrays:
            v = arrays["offset_len"][:, s] * CM
            ax.plot(t, v, ":", color=col, lw=1.0, label=f"FK offset l {hand}")
            tops.append(float(np.nanpercentile(v, 75)))
        if c is not None and "offset_len_gt" in arrays and c[:, s].any():
            v = np.where(c[:, s], arrays["offset_len_gt"][:, s] * CM, np.nan)
            ax.plot(t, v, color=col, lw=4.5, alpha=0.35, solid_capstyle="butt",
                    label=f"true offset {hand} (contact)")  # fmt: skip
            tops.append(float(np.nanmax(v)))
    ax.set_ylim(0, min(max(t_ for t_ in tops if np.isfinite(t_)) * 1.25, 150.0))
    ax.set_ylabel("cm", fontsize=7)
    ax.set_title("lever-arm length, wrist to object IMU (object frame)", fontsize=8, loc="left")
    _legend_right(ax)
    ax = axes[4]
    if "phys_stride_ready" in arrays:
        _shade(ax, t, arrays["phys_stride_ready"] < 0.5, "#d4ac0d", alpha=0.15)
    same = "root_vel_learned" in arrays and "root_vel" in arrays and np.allclose(
        arrays["root_vel_learned"], arrays["root_vel"], atol=1e-6)  # fmt: skip
    rows = [("root_vel_gt", "ground truth", "#7f8c8d", 2.6),
            ("root_vel_learned", "learned (before inertial fusion)", "#e67e22", 1.0),
            ("phys_root_vel", "inertial stride", _COL["hold"], 1.0),
            ("root_vel", "model root_vel (= learned)" if same else "model root_vel (fused)",
             _COL["fusion"], 1.3)]  # fmt: skip
    tops = [0.5]  # y range: the ground truth's maximum and the others' 98th percentiles (spikes clipped)
    for key, lab, col, lw in rows:
        if key not in arrays or (same and key == "root_vel_learned"):
            continue
        v = _hspeed(arrays[key])
        ax.plot(t, v, color=col, lw=lw, alpha=0.6 if key == "root_vel_gt" else 1.0, label=f"{lab} ({np.mean(v):.2f})")
        tops.append(float(np.nanmax(v) if key == "root_vel_gt" else np.nanpercentile(v, 98)))
    ax.set_ylim(0, max(tops) * 1.15)
    ax.set_ylabel("m/s", fontsize=7)
    ax.set_title("horizontal root speed (legend: mean, m/s"
                 + ("; yellow: stride not ready)" if "phys_stride_ready" in arrays else ")"), fontsize=8, loc="left")
    _legend_right(ax)
    for ax in axes:
        ax.tick_params(labelsize=7)
    axes[-1].set_xlabel("time (s)", fontsize=7)
    return _finish(plt, fig, path, title)


FIGURES = {"weights.png": plot_weights, "branch_errors.png": plot_branch_errors,
           "sensitivity.png": plot_sensitivity, "sweep.png": plot_sweep, "physics.png": plot_physics}  # fmt: skip


def figure_names(arrays) -> list:
    """The figures ``write_figures`` draws for these arrays (physics.png only when the model's
    physics cues are in them)."""
    return [n for n in FIGURES if n != "physics.png" or "phys_residual" in arrays]


def write_figures(arrays, out_dir, title: str = "") -> list:
    """Draw the figures (``figure_names``) into out_dir. -> list of paths."""
    from pathlib import Path

    out = Path(out_dir)
    return [FIGURES[name](arrays, out / name, title) for name in figure_names(arrays)]
