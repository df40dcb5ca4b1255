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

Layout: the JAX programs and ``analyze`` are here; the numpy post-processing (``assemble``,
``lag_profile``, ``physics_arrays``, ``physics_summary``) is in ``analysis_arrays`` and the figures
in ``analysis_plots``, both re-exported here. Docs: docs/analysis.md.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from imuhoi_jax.evaluation import metrics
from imuhoi_jax.model import stage1, stage3
from imuhoi_jax.evaluation.analysis_arrays import PHYS_CUES, assemble, horizontal_speed, json_list, lag_profile, physics_arrays, physics_summary, seq_field
from imuhoi_jax.evaluation.analysis_plots import FIGURES, figure_names, plot_branch_errors, plot_physics, plot_sensitivity, plot_sweep, plot_weights, write_figures
from imuhoi_jax.geometry import safe_norm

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
    from imuhoi_jax.model import pipeline as model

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


def prepare_from_outputs(params, cfg, outputs, init, gt_obj_pos, return_aux: bool = False):
    """``prepare`` from the ``model.run`` outputs of the same sequence (its fusion head, under the
    protocol analysed: ``root_override`` passed to ``model.run``) instead of running Stages I-III
    again: the same functions of the same inputs (``model.run`` = ``run_stage1``, ``run_stage2``,
    ``run_stage3``), so a program that already ran the model (``imuhoi demo``'s animations) needs
    no second compile. outputs: ``model.Outputs`` or its ``to_numpy()`` dict, (T, ...) per field.
    -> as ``prepare``."""
    out = outputs.to_numpy() if hasattr(outputs, "to_numpy") else dict(outputs)
    if cfg.head != "fusion":
        raise ValueError(f"prepare_from_outputs: the outputs' obj_pos is the {cfg.head!r} head; the analysis needs "
                         "the fusion head (use prepare)")  # fmt: skip
    T = int(np.shape(out["gate_logits"])[0])
    gt = np.asarray(gt_obj_pos, np.float32)
    if gt.shape != (T, 3):
        raise ValueError(f"gt_obj_pos: expected shape ({T}, 3), found {gt.shape}")
    if not np.isfinite(gt).all():
        raise ValueError("gt_obj_pos: contains NaN/Inf; the analysis needs a ground-truth object trajectory")
    f = lambda k: jnp.asarray(out[k], jnp.float32)  # noqa: E731
    p3 = params["stage3"]
    fx = Fixed(
        z=f("gate_logits"), contact_logits=f("contact_logits"), prior=f("contact_prior"),
        p_left=f("obj_pos_fk_left"), p_right=f("obj_pos_fk_right"), obj_vel=f("obj_vel"),
        p0=jnp.asarray(init.obj_pos, jnp.float32), gt_obj_pos=jnp.asarray(gt), obj_pos_imu_only=f("obj_pos_imu_only"),
        model_obj_pos=f("obj_pos"), beta=jnp.asarray(p3["beta"], jnp.float32), tau=jnp.asarray(p3["tau"], jnp.float32),
        dt=1.0 / cfg.fps, contact_cap=bool(cfg.gate_contact_cap),
    )  # fmt: skip
    if not return_aux:
        return fx
    phys = {k[len("phys_"):]: out[k] for k in out if k.startswith("phys_")}
    aux = {"stage1": {"phys": phys, "contact_prob": out["contact_prob"]}, "joints_rel": out["joints_rel"],
           "root": out["root"], "root_vel": out["root_vel"], "root_vel_learned": out["root_vel_learned"]}  # fmt: skip
    if "offset_len" in out:
        aux["offset_len"] = out["offset_len"]
    return fx, aux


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
def analyze(params, cfg, seq, window: int = 150, betas=DEFAULT_BETAS, taus=DEFAULT_TAUS,
            protocol: str = "with_root", gt_prior_eps: float = GT_PRIOR_EPS, progress=None, outputs=None):  # fmt: skip
    """All analyses for one sequence with ground truth (a ``data.Sequence`` or a mapping with the
    schema-1 keys; needs the IMU keys, pose, root, obj_pos, and contact for the GT-prior run).
    protocol: "with_root" (the model's root) or "without_root" (the ground-truth root drives the
    wrists of Stage III). progress: optional callable(str) told before each step. outputs: the
    ``model.run`` outputs of this sequence under this protocol when they are at hand (an animation
    ran it): Stages I-III are then taken from them (``prepare_from_outputs``), not run again.

    -> (results: JSON-able dict (see docs/analysis.md), arrays: dict of numpy arrays for the
    figures and ``analysis.npz``)."""
    from imuhoi_jax.model import inputs

    say = progress or (lambda s: None)
    if protocol not in ("with_root", "without_root"):
        raise ValueError(f"protocol: expected 'with_root' or 'without_root', found {protocol!r}")
    gt_pos = seq_field(seq, "obj_pos")
    if gt_pos is None:
        raise ValueError("the input has no 'obj_pos' (T, 3): the analysis needs the ground-truth object trajectory")
    contact = seq_field(seq, "contact")
    say("Stage I, II and the Stage III heads")
    init = inputs.init_from_ground_truth(seq)
    if outputs is not None:
        fx, aux = prepare_from_outputs(params, cfg, outputs, init, gt_pos, return_aux=True)
    else:
        x = inputs.prepare_inputs(seq, cfg, init)
        root = seq_field(seq, "root") if protocol == "without_root" else None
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
                "mean_by_lag": json_list(lags[name][:31]),
                "units": {"gate": "cm per unit gate logit", "prior": "cm per unit log prior",
                          "contact": "cm per unit contact logit"}[name]}  # fmt: skip

    results = {
        "n_frames": T, "fps": float(cfg.fps), "protocol": protocol, "beta": beta, "tau": tau,
        "obj_err_cm": err0,
        "model_obj_pos_max_abs_diff_m": model_gap,
        "gradients": {"d_obj_err_d_beta": g_beta, "d_obj_err_d_tau": g_tau, "units": "cm per unit"},
        "sensitivity": {w: summary(w) for w in WRT},
        "sweep": {"beta": json_list(betas), "tau": json_list(taus), "obj_err_cm": json_list(sw_err),
                  "gate_entropy": json_list(sw_ent),
                  "best": {"beta": float(betas[ib]), "tau": float(taus[it]), "obj_err_cm": float(sw_err[ib, it])}},
        "counterfactuals": {"obj_err_cm": cf, "gt_prior_eps": float(gt_prior_eps)},
        "gate": {"mean_weights": json_list(w.mean(0)), "mean_entropy": float(ent.mean()),
                 "max_entropy": math.log(3.0)},
    }  # fmt: skip
    if phys_arrays:
        results["physics"] = physics_summary(phys_arrays, contact)
    if contact is not None:
        c = np.asarray(contact, bool)
        results["gate"]["mean_weights_by_gt_contact"] = {
            name: (json_list(w[m].mean(0)) if m.any() else None)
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
