"""The figures of the fusion analysis (``imuhoi analyze``, docs/analysis.md) from the arrays of
``analysis.analyze``: weights.png, branch_errors.png, sensitivity.png, sweep.png and physics.png
(``write_figures``; re-exported by ``imuhoi_jax.evaluation.analysis``). Matplotlib (Agg), imported on use.
"""

from __future__ import annotations

import numpy as np

from imuhoi_jax.evaluation.analysis_arrays import assemble, horizontal_speed
from imuhoi_jax.evaluation.metrics_base import CM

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
        v = horizontal_speed(arrays[key])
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
