"""`imuhoi eval`: evaluate weights on a dataset -> metrics JSON, markdown table, per-sequence CSV,
optional error-vs-time curves (DESIGN sections 7 and 10; docs/metrics.md "Running an evaluation")."""

from __future__ import annotations

HELP = "evaluate weights on a dataset: metrics JSON + markdown table (+ per-sequence CSV, curves)"
EXAMPLE = ("imuhoi eval --weights imuhoi-v4-cmu --data data/synth --split test --out results/test.json "
           "--protocol both --curves results/curves.png")


def add_arguments(p):
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--weights", metavar="NAME|DIR", help="a shipped weights name (`imuhoi weights` lists them, e.g. imuhoi-v4-cmu) or a weights folder (config.json + params/)")
    src.add_argument("--config", help="instead of --weights: a model config (.json / .toml: ModelConfig fields, or "
                     "a training config whose 'model' table overrides the defaults); the model gets RANDOM "
                     "weights from --seed (for trying the pipeline before any training)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the random weights with --config (default 0)")
    p.add_argument("--data", required=True, help="a dataset folder (manifest.json + .npz files), a folder of "
                   ".npz files, or one .npz sequence file")
    p.add_argument("--split", default=None, help="with a manifest: the split to evaluate (default test; 'long' "
                   "for the drift curves; 'all' = every .npz file in the folder)")
    p.add_argument("--out", required=True, help="output JSON; FILE.md (table) and FILE.per_sequence.csv are "
                   "written beside it")
    p.add_argument("--protocol", default="both", choices=("with-root", "without-root", "both"),
                   help="with-root: the model's own root; without-root: the ground-truth root drives the "
                   "body and the wrists of Stage III (re-run); both (default)")
    p.add_argument("--heads", nargs="+", default=["fusion", "fk_only", "imu_only"],
                   choices=("fusion", "fk_only", "imu_only", "fk-only", "imu-only", "all"), metavar="HEAD",
                   help="object heads to score: fusion, fk_only, imu_only or all (default all three)")
    p.add_argument("--batch-size", type=int, default=8, help="sequences per vmapped batch (default 8)")
    p.add_argument("--pad-multiple", type=int, default=150,
                   help="batches are padded to a multiple of this many frames, so a dataset compiles few "
                   "shapes (default 150 = 5 s)")
    p.add_argument("--weighting", default="frame", choices=("frame", "sequence"),
                   help="pooling: frame (every valid frame weighs the same, default) or sequence (mean of "
                   "per-sequence means: the official protocol)")
    p.add_argument("--curves", default=None, metavar="FILE.png",
                   help="also write the error-vs-time figure (cumulative mean Obj/HOI/Trans Err per head, "
                   "with-root protocol when evaluated) and put the curves into the JSON")
    p.add_argument("--on-invalid", default="error", choices=("error", "hold"),
                   help="an invalid IMU sample (NaN, not a rotation): error (default) or hold the last valid one "
                   "(files are then read with NaN allowed in the IMU arrays)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _load_model(args):
    """-> (params, cfg, description)."""
    import json
    from pathlib import Path

    import jax

    from imuhoi_jax.model import pipeline as model

    if args.weights:
        from imuhoi_jax.evaluation.evaluate import display_path
        from imuhoi_jax.io.checkpoint import load_weights

        params, cfg = load_weights(args.weights)
        return params, cfg, display_path(args.weights)
    path = Path(args.config)
    if not path.is_file():
        raise FileNotFoundError(f"--config {path}: no such file")
    if path.suffix == ".toml":
        import tomllib

        d = tomllib.loads(path.read_text())
    else:
        try:
            d = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(f"--config {path}: not valid JSON ({e})") from None
    if not isinstance(d, dict):
        raise ValueError(f"--config {path}: expected a JSON object / TOML table, found {type(d).__name__}")
    d = d.get("model", d)
    try:
        cfg = model.ModelConfig.from_dict(d)
    except (TypeError, ValueError) as e:
        raise ValueError(f"--config {path}: {e}") from None
    params = model.init_params(jax.random.PRNGKey(args.seed), cfg)
    return params, cfg, f"random init (config {path}, seed {args.seed})"


def _load_data(args):
    """-> (sequences, description)."""
    from pathlib import Path

    from tqdm.auto import tqdm

    from imuhoi_jax.io import data
    from imuhoi_jax.evaluation.evaluate import display_path

    allow_nan = args.on_invalid == "hold"
    src = Path(args.data)
    if src.is_file():
        if args.split is not None:
            raise ValueError(f"--split {args.split}: --data {src} is a single file, not a dataset folder")
        return [data.load_sequence(src, allow_nan=allow_nan)], display_path(src)
    if not src.is_dir():
        raise FileNotFoundError(f"--data {src}: no such file or folder")
    has_manifest = (src / data.MANIFEST).is_file()
    split = args.split
    if split is None:
        split = "test" if has_manifest else "all"
    if split == "all":
        paths = data.list_sequences(src)
    else:
        if not has_manifest:
            raise ValueError(f"--split {split}: {src} has no {data.MANIFEST}; pass --split all (every .npz file)")
        m = data.load_manifest(src)
        if split not in m["splits"]:
            raise ValueError(f"--split {split}: {src / data.MANIFEST} has no split '{split}' "
                             f"(splits: {sorted(m['splits'])})")  # fmt: skip
        paths = [src / f"{n}.npz" for n in m["splits"][split]]
    if not paths:
        raise ValueError(f"--data {src}: split '{split}' holds no sequences")
    seqs = [data.load_sequence(p, allow_nan=allow_nan)
            for p in tqdm(paths, desc="load", unit="seq", disable=args.no_progress)]  # fmt: skip
    return seqs, f"{display_path(src)} (split {split})"


def main(args) -> int:
    import sys
    from pathlib import Path

    from imuhoi_jax.evaluation import evaluate as E
    from imuhoi_jax.io.checkpoint import CheckpointError

    out = Path(args.out)
    if out.suffix != ".json":
        print(f"imuhoi eval: --out {out}: expected a .json file name", file=sys.stderr)
        return 2
    try:
        protocols = E.normalize_protocols(args.protocol)
        heads = E.normalize_heads(args.heads)
        params, cfg, model_desc = _load_model(args)
        seqs, data_desc = _load_data(args)
        res = E.evaluate(params, cfg, seqs, protocols=protocols, heads=heads, batch_size=args.batch_size,
                         progress=not args.no_progress, curves=args.curves is not None,
                         pad_multiple=args.pad_multiple, weighting=args.weighting, on_invalid=args.on_invalid)
    except (ValueError, FileNotFoundError, CheckpointError) as e:
        print(f"imuhoi eval: {e}", file=sys.stderr)
        return 2
    res = {"weights": model_desc, "data": data_desc, **res}
    E.write_json(res, out)
    md = out.with_suffix(".md")
    table = E.format_table(res, title=f"imuhoi eval: {model_desc} on {data_desc}")
    md.write_text(table)
    csv_path = E.write_per_sequence_csv(res, out.with_suffix(".per_sequence.csv"))
    print(table)
    for line in plausibility_warnings(res):
        print(f"imuhoi eval: warning: {line}", file=sys.stderr)
    written = [out, md, csv_path]
    if args.curves is not None:
        written.append(E.plot_curves(res["curves"], args.curves))
    if args.config:
        print("note: random weights (--config); the numbers only show that the pipeline runs")
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def plausibility_warnings(res, n_named: int = 3) -> list:
    """One line per protocol whose predictions have implausible frames (``res["plausibility"]``),
    naming the first ``n_named`` flagged sequences with what flags them."""
    from imuhoi_jax.evaluation import evaluate as E
    from imuhoi_jax.evaluation.plausibility import describe

    lines = []
    for p, pooled in (res.get("plausibility") or {}).items():
        if not pooled["n_implausible"]:
            continue
        flagged = [s for s in res["per_sequence"] if s["plausibility"][p]["n_implausible"]]
        named = "; ".join(f"{s['name']}: {describe(s['plausibility'][p])}" for s in flagged[:n_named])
        more = f"; and {len(flagged) - n_named} more sequences" if len(flagged) > n_named else ""
        lines.append(f"{100 * pooled['implausible_share']:.1f} % of predicted frames implausible "
                     f"({E.PROTOCOL_LABELS.get(p, p)}) in {len(flagged)} of {pooled['n_sequences']} sequences "
                     f"(docs/metrics.md, Plausibility): {named}{more}")  # fmt: skip
    return lines
