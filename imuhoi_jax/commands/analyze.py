"""`imuhoi analyze`: differentiable analysis of the contact-gated object fusion on one sequence.

Writes into --out: ``analysis.json`` (gradients of Obj Err w.r.t. β and τ, sensitivity summaries,
the β-τ sweep, counterfactual Obj Errs), ``analysis.npz`` (the arrays: full window blocks of the
sensitivity maps, gate weights, per-frame errors, the physics cues), and five figures ``weights.png``,
``branch_errors.png``, ``sensitivity.png``, ``sweep.png``, ``physics.png`` (the model's physics cues
beside the gate, DESIGN 13). ``analysis.json["files"]`` lists what was written. See docs/analysis.md.
"""

HELP = ("differentiable analysis of the contact-gated fusion: dObjErr/d(beta,tau), sensitivity maps, sweep, "
        "counterfactuals")
EXAMPLE = "imuhoi analyze --weights imuhoi-v4-cmu --input data/synth/test_0000.npz --out results/analysis"


def _floats(text):
    import argparse

    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, found {text!r}") from None
    if not vals:
        raise argparse.ArgumentTypeError("expected at least one number")
    return vals


def add_arguments(p):
    p.add_argument("--weights", metavar="NAME|DIR", help="a shipped weights name (`imuhoi weights` lists them, e.g. imuhoi-v4-cmu) or a weights folder (config.json + params/). Without it the model "
                   "has RANDOMLY INITIALISED parameters from --config (or the default config): the analysis then "
                   "shows the machinery, not a trained fusion")  # fmt: skip
    p.add_argument("--config", metavar="FILE", help="model config JSON (ModelConfig fields, or a file with a 'model' "
                   "key) for random init; only without --weights")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the random parameters (without --weights)")
    p.add_argument("--input", required=True, metavar="FILE.npz",
                   help="schema-1 sequence with ground truth (pose, root, obj_pos; contact for the "
                   "ground-truth-prior run)")  # fmt: skip
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--window", type=int, default=150,
                   help="sensitivity window in frames (default 150 = 5 s): S[t, t'] is computed for t, t' in the "
                   "same window, each window restarting from the unperturbed fused state")  # fmt: skip
    p.add_argument("--sweep-beta", type=_floats, default=[0.0, 1.0, 2.0, 5.0, 10.0], metavar="B1,B2,...",
                   help="beta grid of the sweep (default 0,1,2,5,10)")
    p.add_argument("--sweep-tau", type=_floats, default=[0.5, 1.0, 2.0, 5.0, 10.0], metavar="T1,T2,...",
                   help="tau grid of the sweep, each > 0 (default 0.5,1,2,5,10)")
    p.add_argument("--protocol", choices=("with-root", "without-root"), default="with-root",
                   help="with-root (default): the model's root drives the wrists; without-root: the ground-truth root")
    p.add_argument("--gt-prior-eps", type=float, default=0.01,
                   help="label smoothing of the ground-truth prior: (1 - eps) [c_L, c_R, 1 - max] + eps (default 0.01)")
    p.add_argument("--no-figures", action="store_true", help="write analysis.json and analysis.npz only")


def _model(args):
    import json
    from pathlib import Path

    import jax

    from imuhoi_jax.model import pipeline as model

    if args.weights:
        if args.config:
            raise ValueError("give either --weights (which carries its config.json) or --config, not both")
        from imuhoi_jax.io.checkpoint import load_weights

        params, cfg = load_weights(args.weights)
        return params, cfg, False
    if args.config:
        path = Path(args.config)
        if not path.is_file():
            raise ValueError(f"--config {path}: no such file")
        try:
            d = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(f"--config {path}: not valid JSON ({e})") from None
        cfg = model.ModelConfig.from_dict(d.get("model", d) if isinstance(d, dict) else d)
    else:
        cfg = model.ModelConfig()
    return model.init_params(jax.random.PRNGKey(args.seed), cfg), cfg, True


def main(args) -> int:
    import json
    import sys
    from pathlib import Path

    import numpy as np
    from tqdm import tqdm

    from imuhoi_jax.evaluation import analysis
    from imuhoi_jax.io.data import load_sequence

    if args.window < 1:
        print(f"imuhoi analyze: error: --window must be >= 1, found {args.window}", file=sys.stderr)
        return 2
    if any(t <= 0 for t in args.sweep_tau):
        print(f"imuhoi analyze: error: every --sweep-tau value must be > 0, found {args.sweep_tau}", file=sys.stderr)
        return 2
    if not 0.0 <= args.gt_prior_eps < 1.0:
        print(f"imuhoi analyze: error: --gt-prior-eps must be in [0, 1), found {args.gt_prior_eps}", file=sys.stderr)
        return 2
    try:
        seq = load_sequence(args.input)
        params, cfg, random_init = _model(args)
    except (ValueError, FileNotFoundError, OSError) as e:
        print(f"imuhoi analyze: error: {e}", file=sys.stderr)
        return 2
    except Exception as e:  # checkpoint errors: one clear line
        print(f"imuhoi analyze: error: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    if random_init:
        print("imuhoi analyze: WARNING: no --weights given, analysing RANDOMLY INITIALISED parameters "
              f"(seed {args.seed})", file=sys.stderr)  # fmt: skip
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    n_steps = 5  # the progress() calls of analysis.analyze
    bar = tqdm(total=n_steps + (0 if args.no_figures else 1), desc="analyze", unit="step", file=sys.stderr)
    seen = []

    def progress(msg):
        if seen:
            bar.update(1)
        seen.append(msg)
        bar.set_postfix_str(msg[:40])

    try:
        results, arrays = analysis.analyze(
            params, cfg, seq, window=args.window, betas=args.sweep_beta, taus=args.sweep_tau,
            protocol=args.protocol.replace("-", "_"), gt_prior_eps=args.gt_prior_eps, progress=progress,
        )  # fmt: skip
    except ValueError as e:
        bar.close()
        print(f"imuhoi analyze: error: {args.input}: {e}", file=sys.stderr)
        return 2
    bar.update(1)
    results = {"input": str(args.input), "sequence": seq.name, "object": seq.object, "activity": seq.activity,
               "weights": None if random_init else str(args.weights), "random_init": random_init,
               **results}  # fmt: skip
    written = ["analysis.json", "analysis.npz"] + ([] if args.no_figures else analysis.figure_names(arrays))
    results["files"] = written
    (out / "analysis.json").write_text(json.dumps(results, indent=2) + "\n")
    np.savez_compressed(out / "analysis.npz", **arrays)
    if not args.no_figures:
        bar.set_postfix_str("figures")
        title = f"{seq.name} ({seq.object} {seq.activity})" + (" - RANDOM weights" if random_init else "")
        analysis.write_figures(arrays, out, title)
        bar.update(1)
    bar.close()
    cf = results["counterfactuals"]["obj_err_cm"]
    g = results["gradients"]
    print(f"Obj Err {results['obj_err_cm']:.2f} cm (beta {results['beta']:g}, tau {results['tau']:g}); "
          f"dObjErr/dbeta {g['d_obj_err_d_beta']:+.3f}, dObjErr/dtau {g['d_obj_err_d_tau']:+.3f} cm/unit")  # fmt: skip
    print("counterfactual Obj Err (cm): " + ", ".join(f"{k} {v:.2f}" for k, v in cf.items()))
    best = results["sweep"]["best"]
    print(f"sweep best: beta {best['beta']:g}, tau {best['tau']:g} -> {best['obj_err_cm']:.2f} cm")
    print(f"wrote {out.resolve()}: {', '.join(written)}")
    return 0
