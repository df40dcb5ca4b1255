"""Ship a trained run as ``weights/<name>/``: checkpoint, config, metrics on the synthetic test split
(and on the real-motion test split).

Reproduces: weights/<name>/metrics.json, metrics.md, metrics_real.md, metrics_real_b.md,
comparison.md, curves.png and dataset.json (the figures of every model card).

    .venv/bin/python experiments/ship_weights.py --run runs/synth-v1 --data runs/synth-2026 --name imuhoi-synth-v1
    .venv/bin/python experiments/ship_weights.py --run runs/v2 --data runs/synth-2026 \
        --real-data runs/real-test --name imuhoi-v2-real --compare weights/imuhoi-synth-v1

``--real-data``: a real-motion test set (``realmotion.build_mixed_dataset(..., real_share=1)``, CMU
subject 06); its ``imuhoi eval`` JSON goes into ``metrics.json["real_test"]`` and
``metrics_real.md``. ``--compare W``: ``comparison.md``, the same sets evaluated with the weights W
side by side.

``--real-data-b``: real test B (``experiments/make_test_sets.py``: the Bandai ``elderly`` clips,
never trained on), into ``metrics.json["real_test_b"]``, ``metrics_real_b.md`` with one row per
content, and the comparison. ``--credits FILE``: the weights' ``CREDITS.md``; ``--license FILE``:
their ``LICENSE`` (default the repository's MIT ``LICENSE``; weights trained on the Bandai library
take its CC BY-NC 4.0 one).

``--data`` is a dataset made by ``imuhoi synth`` (documented seed); its ``test`` split is evaluated
with both protocols and all three heads (``metrics.json``, the ``imuhoi eval`` JSON), its ``long``
split gives the error-vs-time curves (``curves.png``). ``dataset.json`` records the seed, generator
config and sha256 of the evaluation dataset and of the training dataset.
"""

import argparse
import json
import shutil
import time
from pathlib import Path

from imuhoi_jax.evaluation import evaluate as E
from imuhoi_jax.evaluation import metrics as M
from imuhoi_jax.io.checkpoint import load_weights, save_weights
from imuhoi_jax.io.data import load_manifest
from imuhoi_jax.motion.dataset import load_split


def _summary(manifest):
    keys = ("name", "seed", "sha256", "fps", "generator", "noise", "created_by")
    out = {k: manifest[k] for k in keys if k in manifest}
    out["n_sequences"] = {k: len(v) for k, v in manifest["splits"].items()}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", required=True, help="training workdir (holds weights/ and config.json)")
    ap.add_argument("--data", required=True, help="evaluation dataset folder (imuhoi synth output)")
    ap.add_argument("--name", default="imuhoi-synth-v1")
    ap.add_argument("--real-data", default=None, help="real-motion test dataset folder")
    ap.add_argument("--real-data-b", default=None, help="real test B dataset folder (Bandai elderly)")
    ap.add_argument("--compare", default=None, help="other weights to evaluate on the same sets (comparison.md)")
    ap.add_argument("--credits", default=None, help="CREDITS.md of the weights (training data, credits, license)")
    ap.add_argument("--license", default=str(ROOT / "LICENSE"), help="LICENSE of the weights")
    ap.add_argument("--model-set", action="append", default=[], metavar="FIELD=JSON",
                    help="change a model-config field of the shipped weights (e.g. gate_contact_cap=true: "
                         "a switch that needs no training), evaluated and saved that way")
    a = ap.parse_args()
    run, data = Path(a.run), Path(a.data)
    params, cfg = load_weights(run / "weights")
    overrides = {}
    for kv in a.model_set:
        k, _, v = kv.partition("=")
        overrides[k] = json.loads(v)
    if overrides:
        import dataclasses

        cfg = dataclasses.replace(cfg, **overrides)
    t0 = time.time()
    res = E.evaluate(params, cfg, load_split(data, "test"))
    res["weights"] = a.name
    res["eval_s"] = round(time.time() - t0, 1)
    lres = E.evaluate(params, cfg, load_split(data, "long"), protocols=("with_root",), curves=True)
    res["long"] = {k: lres[k] for k in ("n_sequences", "n_frames", "protocols")}
    if a.real_data:
        real = load_split(a.real_data, "test")
        res["real_test"] = E.evaluate(params, cfg, real)
        res["real_test"]["data"] = _rel(a.real_data)
    if a.real_data_b:
        res["real_test_b"] = E.evaluate(params, cfg, load_split(a.real_data_b, "test"))
        res["real_test_b"]["data"] = _rel(a.real_data_b)
        res["real_test_b"]["by_content"] = by_content(params, cfg, load_split(a.real_data_b, "test"))
    res["data"] = _rel(data)
    out = Path(__file__).resolve().parents[1] / "weights" / a.name
    if out.exists():
        shutil.rmtree(out)
    saved = json.loads((run / "weights" / "config.json").read_text())
    (saved["model"] if "model" in saved else saved).update(overrides)
    train_manifest = load_manifest(saved["dataset"]) if "dataset" in saved else None
    dataset = {"evaluation": _summary(load_manifest(data)),
               "training": _summary(train_manifest) if train_manifest else None}  # fmt: skip
    if a.real_data:
        dataset["real_test"] = _summary(load_manifest(a.real_data))
    if a.real_data_b:
        dataset["real_test_b"] = _summary(load_manifest(a.real_data_b))
    if "dataset" in saved:  # the training data, named relative to the repository (runs/...)
        saved["dataset"] = _rel_run(saved["dataset"], run)
    save_weights(out, params, saved, extra_files={"metrics.json": E.to_jsonable(res), "dataset.json": dataset})
    shutil.copyfile(a.license, out / "LICENSE")
    if a.credits:
        shutil.copyfile(a.credits, out / "CREDITS.md")
    E.plot_curves(lres["curves"], out / "curves.png", title=f"{a.name}: cumulative mean error, long synthetic sequences")
    (out / "metrics.md").write_text(E.format_table(res, title=f"{a.name} on the synthetic test split ({_rel(data)})") + "\n")
    print((out / "metrics.md").read_text())
    if a.real_data:
        (out / "metrics_real.md").write_text(E.format_table(res["real_test"], title=f"{a.name} on the real-motion "
                                                            f"test split ({_rel(a.real_data)})") + "\n")
        print((out / "metrics_real.md").read_text())
    if a.real_data_b:
        (out / "metrics_real_b.md").write_text(
            E.format_table(res["real_test_b"], title=f"{a.name} on real test B ({_rel(a.real_data_b)})") + "\n"
            + content_table(res["real_test_b"]["by_content"]))
        print((out / "metrics_real_b.md").read_text())
    if a.compare:
        (out / "comparison.md").write_text(comparison(a.name, res, a.compare, data, a.real_data, a.real_data_b))
        print((out / "comparison.md").read_text())
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    print(f"wrote {out} ({size / 1e6:.1f} MB)")


def _rel_run(path, run) -> str:
    """A training dataset path as ``runs/<run>/<...>`` when it lies in the run folder."""
    p, run = Path(path).resolve(), Path(run).resolve()
    try:
        return str(Path("runs") / run.name / p.relative_to(run))
    except ValueError:
        return _rel(path)


def _rel(p) -> str:
    """A path relative to the repository when it is inside it, else as given."""
    p = Path(p).resolve()
    try:
        return str(p.relative_to(ROOT))
    except ValueError:
        return str(Path(p).name if p.is_absolute() else p)


ROWS = (("with_root", "fusion"), ("with_root", "fk_only"), ("with_root", "imu_only"),
        ("without_root", "fusion"), ("without_root", "fk_only"), ("without_root", "imu_only"))
COLS = (("obj_err_cm", "Obj Err (cm)"), ("hoi_err_cm", "HOI Err (cm)"), ("pos_err_cm", "Pos Err (cm)"),
        ("ang_err_deg", "Ang Err (deg)"), ("trans_err_cm", "Trans Err (cm)"), ("trans_err_1s_cm", "Trans Err 1 s (cm)"),
        ("path_ratio", "Path ratio"), ("jitter_km_s3", "Jitter (km/s³)"))


def _content(seq) -> str:
    """A Bandai sequence's content (``dataset-2_{content}_{style}_{n}+...`` in its activity)."""
    clip = seq.activity.split("+")[0]
    return clip.split("_")[1] if clip.startswith("dataset-2_") else "other"


def by_content(params, cfg, seqs) -> dict:
    """Fusion with root per content of real test B. -> {content: {n_sequences, metrics}}."""
    groups = {}
    for sq in seqs:
        groups.setdefault(_content(sq), []).append(sq)
    out = {}
    for c, ss in sorted(groups.items()):
        r = E.evaluate(params, cfg, ss, protocols=("with_root",), heads=("fusion",))
        out[c] = {"n_sequences": len(ss), "n_frames": r["n_frames"], **r["protocols"]["with_root"]["fusion"]}
    return out


CONTENT_COLS = (("obj_err_cm", "Obj Err (cm)"), ("pos_err_cm", "Pos Err (cm)"), ("ang_err_deg", "Ang Err (deg)"),
                ("trans_err_cm", "Trans Err (cm)"), ("trans_err_1s_cm", "Trans Err 1 s (cm)"),
                ("path_ratio", "Path ratio"), ("contact_f1_left", "F1 L"), ("contact_f1_right", "F1 R"),
                ("contact_wrong_hand", "Wrong hand"))


def content_table(rows: dict) -> str:
    lines = ["## Per content (fusion, with root)", "",
             "| Content | Sequences | Frames | " + " | ".join(c for _, c in CONTENT_COLS) + " |",
             "|" + "---|" * (3 + len(CONTENT_COLS))]
    for c, m in rows.items():
        cells = [("–" if m.get(k) is None else f"{m[k]:.2f}") for k, _ in CONTENT_COLS]
        lines.append(f"| {c} | {m['n_sequences']} | {m['n_frames']} | " + " | ".join(cells) + " |")
    lines += ["", "Root speed ratio per true-speed band (predicted / true hop speed, frames in parentheses):", "",
              E.format_speed_bands([(c, m.get(M.SPEED_BANDS_KEY)) for c, m in rows.items()], "Content")]
    return "\n".join(lines)


def comparison(name, res, other, data, real_data, real_data_b=None) -> str:
    """Markdown: this run and ``other`` weights on the synthetic test, real tests and long splits."""
    params, cfg = load_weights(other)
    sets = [("synthetic test", res, load_split(data, "test"))]
    if real_data:
        sets.append(("real test A (CMU subject 06)", res["real_test"], load_split(real_data, "test")))
    if real_data_b:
        sets.append(("real test B (Bandai elderly)", res["real_test_b"], load_split(real_data_b, "test")))
    sets.append(("long synthetic (60-120 s)", res["long"], load_split(data, "long")))
    lines = [f"## {name} vs {Path(other).name}", "",
             "| Set | Protocol | Head | Weights | " + " | ".join(c for _, c in COLS) + " | Contact F1 L / R | Wrong hand |",
             "|" + "---|" * (6 + len(COLS))]
    bands = []  # (set, weights) -> with-root speed bands
    for title, mine, seqs in sets:
        prots = tuple(mine["protocols"])
        theirs = E.evaluate(params, cfg, seqs, protocols=prots)
        for prot, head in ROWS:
            if prot not in prots:
                continue
            for wname, r in ((name, mine), (Path(other).name, theirs)):
                h = r["protocols"][prot][head]
                f1 = r["protocols"][prot]["fusion"]
                f1s = (f"{f1['contact_f1_left']:.3f} / {f1['contact_f1_right']:.3f}"
                       if head == "fusion" and "contact_f1_left" in f1 else "")
                wrong = f"{f1['contact_wrong_hand']:.3f}" if head == "fusion" and f1.get("contact_wrong_hand") is not None else ""
                lines.append(f"| {title} | {prot.replace('_', ' ')} | {head} | {wname} | "
                             + " | ".join("–" if h.get(k) is None else f"{h[k]:.2f}" for k, _ in COLS) + f" | {f1s} | {wrong} |")
                if (prot, head) == ("with_root", "fusion"):
                    bands.append((f"{title}, {wname}", h.get(M.SPEED_BANDS_KEY)))
    lines += ["", "Root speed ratio per true-speed band (with root; predicted / true hop speed, frames in parentheses):", "",
              E.format_speed_bands(bands, "Set, weights")]
    return "\n".join(lines)


ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    main()
