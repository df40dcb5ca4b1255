"""The paper's tables and figures on the embedded synthetic data (docs/baselines.md).

Reproduces: experiments/results/tables.md, results.json, sizes.json, timings.json,
stage1_ablation.json and fig*.png (docs/baselines.md, docs/results.md "Baselines").

    .venv/bin/python experiments/run_tables.py --out experiments/results            # full (~1 h on 2 cores)
    .venv/bin/python experiments/run_tables.py --out /tmp/tables --quick            # smoke test (minutes)

What it does (every trained run is reused when its weights already exist in --workdir):
1. data: --data (default runs/synth-v1/data, the main model's dataset, seed 2026, if it exists;
   else a new one with seed 2026 in <workdir>/data). --quick builds a tiny set (seed 2026).
2. the main model's weights: --main-weights (default weights/imuhoi-synth-v1, else
   runs/synth-v1/weights); --quick trains a tiny main model instead.
3. DIP*, TransPose*, TIP*, GlobalPose*: experiments/configs/baselines_<kind>.json (stages
   backbone, obj_head) -> <workdir>/<kind>_star.
4. plug-in: experiments/configs/baselines_plugin.json per backbone: the "*" run's backbone + the
   main model's Stage I (frozen) + its Stage III fine-tuned on the backbone's body.
5. Stage I ablation: the main run's training config with one switch off (focal loss,
   stationarity gate, integral consistency; Stage I only, same seed and steps); temperature
   calibration off = the main model's Stage I with T = 1. Contact F1 / NLL / ECE and object
   velocity error on the test split.
6. evaluation (evaluate.evaluate, test split, both protocols; long split with error-vs-time
   curves) and the markdown tables / PNG figures in --out, plus results.json and timings.json.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from imuhoi_jax.model import baselines as B  # noqa: E402
from imuhoi_jax.evaluation import evaluate as E  # noqa: E402
from imuhoi_jax.model import inputs, pipeline as model  # noqa: E402
from imuhoi_jax.evaluation import metrics as M  # noqa: E402
from imuhoi_jax.io.checkpoint import load_weights  # noqa: E402
from imuhoi_jax.motion.dataset import build_dataset, load_split  # noqa: E402
from imuhoi_jax.motion.imu import NoiseConfig  # noqa: E402
from imuhoi_jax.train.loop import TrainConfig, train  # noqa: E402

CONFIGS = ROOT / "experiments" / "configs"
DATA_SEED = 2026
KIND_ORDER = ("dip", "tip", "transpose", "globalpose")  # the paper's row order
QUICK_MODEL = dict(hand_vel_hidden=16, obj_vel_hidden=16, contact_hidden=8, global_hidden=8, poser_hidden=16,
                   foot_hidden=8, trunk_hidden=16, fk_hidden=16, gate_hidden=8)  # fmt: skip
QUICK_BASELINE = dict(dip_hidden=16, tp_leaf_hidden=16, tp_all_hidden=16, tp_pose_hidden=16, tp_foot_hidden=8,
                      tp_vel_hidden=16, tip_dim=16, tip_heads=2, tip_mlp=32, gp_leaf_hidden=16, gp_all_hidden=16,
                      gp_pose_hidden=16, gp_contact_hidden=8, gp_vel_hidden=16, obj_hidden=16)  # fmt: skip
QUICK_STEPS = 3
ABLATIONS = (  # (row label, training-config change)
    ("no focal loss (BCE)", {"use_focal": False}),
    ("no stationarity gate", {"model": {"use_stationarity_gate": False}}),
    ("no integral consistency", {"use_integral": False}),
)


def log(msg):
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def n_params(tree) -> int:
    return int(sum(np.prod(np.shape(a)) for a in jax.tree.leaves(tree)))


def _load_cfg(path) -> dict:
    d = json.loads(Path(path).read_text())
    return {k: v for k, v in d.items() if not k.startswith("_")}


def _quick_stages(stages: dict) -> dict:
    return {k: {"steps": QUICK_STEPS, "lr": v.get("lr", 2e-3)} for k, v in stages.items()}


def trained(workdir: Path, tcfg: TrainConfig, timings: dict, name: str, stages=None):
    """Train (or reuse) a run (``train.train`` with ``stages``). -> its weights folder."""
    wdir = workdir / "weights"
    if (wdir / "config.json").exists():
        log(f"{name}: reusing {wdir}")
        return wdir
    log(f"{name}: training in {workdir}")
    t0 = time.time()
    train(tcfg, workdir, stages=stages, resume=(workdir / "config.json").exists(), progress=False)
    timings[name] = {"train_wall_s": round(time.time() - t0, 1),
                     "steps": {k: v.steps for k, v in tcfg.stages.items()}}  # fmt: skip
    (workdir / "wall_time.json").write_text(json.dumps(timings[name]))
    return wdir


def reuse_timing(workdir: Path, timings: dict, name: str):
    p = workdir / "wall_time.json"
    if name not in timings and p.exists():
        timings[name] = json.loads(p.read_text())


# ----------------------------------------------------------------------------- data / main model
def get_data(args, work: Path) -> Path:
    if args.data:
        return Path(args.data)
    if args.quick:
        d = work / "data_quick"
        if not (d / "manifest.json").exists():
            log("building the quick dataset (seed 2026)")
            build_dataset(d, 6, 2, 3, 1, seed=DATA_SEED, noise=NoiseConfig.default(), progress=False,
                          long_duration_s=(20.0, 25.0))  # fmt: skip
        return d
    d = ROOT / "runs" / "synth-v1" / "data"
    if (d / "manifest.json").exists():
        return d
    d = work / "data"
    if not (d / "manifest.json").exists():
        log("building the dataset (seed 2026, 400/40/40/4 as the main run)")
        build_dataset(d, 400, 40, 40, 4, seed=DATA_SEED, noise=NoiseConfig.default(), progress=True)
    return d


def get_main(args, work: Path, data: Path, timings: dict):
    """-> (main weights folder, its TrainConfig dict)."""
    if args.main_weights:
        w = Path(args.main_weights)
    elif args.quick:
        tc = _load_cfg(CONFIGS / "tiny.json")
        tc.update(dataset=str(data), model=QUICK_MODEL, batch_size=4, window=120)
        tc["stages"] = {s: {"steps": QUICK_STEPS, "lr": 1e-3} for s in ("1", "2", "3", "joint")}
        w = trained(work / "main_quick", TrainConfig.from_dict(tc), timings, "main (quick)")
        return w, tc
    else:
        cands = [ROOT / "weights" / "imuhoi-synth-v1", ROOT / "runs" / "synth-v1" / "weights"]
        w = next((c for c in cands if (c / "config.json").exists()), None)
        if w is None:
            raise SystemExit(f"no main-model weights in {[str(c) for c in cands]}; pass --main-weights")
    meta = json.loads((w / "config.json").read_text())
    tc = meta.get("train") or _load_cfg(CONFIGS / "synthetic.json")
    return w, tc


# ----------------------------------------------------------------------------- baseline configs
def star_config(kind, args, data, main_model: dict) -> TrainConfig:
    d = _load_cfg(CONFIGS / f"baselines_{kind}.json")
    d.update(dataset=str(data), model=main_model)
    if args.quick:
        d["baseline"] = {**d["baseline"], **{k: v for k, v in QUICK_BASELINE.items() if k in B.BaselineConfig.__dataclass_fields__}}
        d.update(stages=_quick_stages(d["stages"]), batch_size=4, val_batches=1, log_every=1)
    return TrainConfig.from_dict(d)


def plugin_config(kind, star: TrainConfig, star_weights: Path, main_weights: Path, args) -> TrainConfig:
    d = _load_cfg(CONFIGS / "baselines_plugin.json")
    d.update(dataset=star.dataset, model=star.model, baseline={**star.baseline, "variant": "plugin"},
             init_from={"stage1": str(main_weights), "stage3": str(main_weights), "backbone": str(star_weights)})  # fmt: skip
    if args.quick:
        d.update(stages=_quick_stages(d["stages"]), batch_size=4, val_batches=1, log_every=1)
    return TrainConfig.from_dict(d)


# ----------------------------------------------------------------------------- Stage I ablation
def _merge(base: dict, change: dict) -> dict:
    out = dict(base)
    for k, v in change.items():
        out[k] = {**out.get(k, {}), **v} if isinstance(v, dict) else v
    return out


def stage1_scores(params, mcfg, seqs, temperature_one: bool = False) -> dict:
    """Stage I on full test sequences: contact P/R/F1 per hand (threshold 0.5), the wrong-hand
    share (metrics.contact_wrong_hand, both hands pooled), contact NLL and ECE (10 bins) of p_L,
    p_R, and the object-velocity error (cm/s, frames t >= 1)."""
    p = params
    if temperature_one:
        p = dict(params, stage1=dict(params["stage1"], temperature=jnp.ones_like(params["stage1"]["temperature"])))
    f = jax.jit(lambda p, fr, ini: model.run_stage1(p, mcfg, inputs.make_inputs(fr, ini, mcfg.acc_scale), ini))
    probs, labels, verr = [], [], []
    for s in seqs:
        T = s.n_frames
        Tp = E.padded_length(T)
        idx = np.minimum(np.arange(Tp), T - 1)
        fr = inputs.Frame(imu_acc=jnp.asarray(s.imu_acc[idx]), imu_ori=jnp.asarray(s.imu_ori[idx]),
                          obj_acc=jnp.asarray(s.obj_imu_acc[idx]), obj_ori=jnp.asarray(s.obj_imu_ori[idx]))  # fmt: skip
        o = jax.device_get(f(p, fr, inputs.init_from_ground_truth(s)))
        probs.append(np.asarray(o["contact_prob"])[:T])
        labels.append(np.asarray(s.contact, bool))
        v_gt = np.diff(np.asarray(s.obj_pos, np.float64), axis=0) * mcfg.fps
        verr.append(np.linalg.norm(np.asarray(o["obj_vel"])[1:T] - v_gt, axis=-1) * 100.0)
    P, Y = np.concatenate(probs), np.concatenate(labels)
    pred = P > M.CONTACT_THRESHOLD
    tp, fp, fn = ((pred & Y).sum(0), (pred & ~Y).sum(0), (~pred & Y).sum(0))
    prec, rec, f1 = M.precision_recall_f1(tp, fp, fn)
    wrong, n_contact = (np.asarray(a) for a in M.contact_wrong_hand(P, Y))
    Pc = np.clip(P, 1e-6, 1 - 1e-6)
    nll = float(np.mean(-(Y * np.log(Pc) + (~Y) * np.log(1 - Pc))))
    bins = np.minimum((P.ravel() * 10).astype(int), 9)
    ece = sum(abs(P.ravel()[bins == b].mean() - Y.ravel()[bins == b].mean()) * (bins == b).mean()
              for b in range(10) if (bins == b).any())  # fmt: skip
    return {"contact_f1_left": float(f1[0]), "contact_f1_right": float(f1[1]), "contact_f1_mean": float(np.mean(f1)),
            "contact_wrong_hand": float(M.masked_mean(np.sum(wrong), np.sum(n_contact))),
            "contact_precision_mean": float(np.mean(prec)), "contact_recall_mean": float(np.mean(rec)),
            "contact_nll": nll, "contact_ece": float(ece), "obj_vel_err_cm_s": float(np.concatenate(verr).mean()),
            "temperature": float(np.asarray(p["stage1"]["temperature"]))}  # fmt: skip


# ----------------------------------------------------------------------------- tables
def _f(v, d=2):
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{d}f}"


HIGHER_IS_BETTER = ("contact_f1", "contact_precision", "contact_recall")


def md_table(title, note, columns, rows):
    """columns: [(key, header)], rows: [(label, {key: value})]. Bold = best per column (lowest;
    highest for F1 / precision / recall)."""
    best = {}
    for k, _ in columns:
        vals = [r[k] for _, r in rows if r.get(k) is not None and math.isfinite(r[k])]
        if vals:
            best[k] = max(vals) if k.startswith(HIGHER_IS_BETTER) else min(vals)
    out = [f"## {title}", "", note, "", "| Method | " + " | ".join(h for _, h in columns) + " |",
           "|---|" + "---|" * len(columns)]  # fmt: skip
    for label, r in rows:
        cells = []
        for k, _ in columns:
            v = r.get(k)
            s = _f(v, 3 if k.startswith("contact") else 2)
            cells.append(f"**{s}**" if k in best and v is not None and abs(v - best[k]) < 1e-9 else s)
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def protocol_row(res, protocol, head):
    return res["protocols"][protocol][head]


def plot_lines(curves: dict, key: str, path: Path, title: str, ylabel: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for label, (c, head, style) in curves.items():
        t = np.asarray(c["time_s"])
        y = np.array([np.nan if v is None else v for v in c[head][key]], np.float64)
        ax.plot(t[: len(y)], y, style, label=label, lw=2.0 if "Ours" in label else 1.3)
    c = next(iter(curves.values()))[0]
    t, n_run = np.asarray(c["time_s"]), np.asarray(c.get("n_running", []))
    ends = t[1:][np.diff(n_run) < 0] if n_run.size == t.size else []
    for i, te in enumerate(ends):  # the pooled curve jumps where a sequence stops contributing
        ax.axvline(te, color="0.6", ls=":", lw=1, label="a sequence ends" if i == 0 else None)
    ax.set_xlabel("time since start (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results"), help="tables, figures, JSON")
    ap.add_argument("--quick", action="store_true", help=f"tiny data, sizes and {QUICK_STEPS} steps per stage (smoke test)")
    ap.add_argument("--workdir", default=None, help="training runs (default runs/tables, or runs/tables-quick)")
    ap.add_argument("--data", default=None, help="dataset folder (default: runs/synth-v1/data if present)")
    ap.add_argument("--main-weights", default=None, help="the main model's weights (default weights/imuhoi-synth-v1 or runs/synth-v1/weights)")
    ap.add_argument("--kinds", nargs="+", default=list(KIND_ORDER), choices=KIND_ORDER)
    ap.add_argument("--no-ablation", action="store_true", help="skip the Stage I ablation")
    args = ap.parse_args(argv)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(args.workdir or ROOT / "runs" / ("tables-quick" if args.quick else "tables"))
    work.mkdir(parents=True, exist_ok=True)
    timings: dict = {}
    t_start = time.time()

    data = get_data(args, work)
    manifest = json.loads((data / "manifest.json").read_text())
    test, long_ = load_split(data, "test"), load_split(data, "long")
    log(f"data {data}: seed {manifest.get('seed')}, {len(test)} test, {len(long_)} long sequences")
    main_w, main_tc = get_main(args, work, data, timings)
    main_params, main_cfg = load_weights(main_w)
    main_model_overrides = {k: v for k, v in main_cfg.to_dict().items() if v != model.ModelConfig().to_dict()[k]}
    log(f"main weights {main_w} ({n_params(main_params)} parameters)")

    results, sizes = {}, {"Ours": {"n_params": n_params(main_params), "model": main_model_overrides}}

    def run_eval(name, params, cfg, seqs, cache: Path, curves=False):
        """evaluate.evaluate, cached in ``cache`` (a re-run reuses it)."""
        if cache.exists():
            r = json.loads(cache.read_text())
            timings[f"eval {name}"] = {"eval_wall_s": r.pop("_eval_wall_s", None), "n_sequences": len(seqs)}
            return r
        t0 = time.time()
        r = E.evaluate(params, cfg, seqs, progress=False, curves=curves, **({"curve_protocol": "with_root"} if curves else {}))
        timings[f"eval {name}"] = {"eval_wall_s": round(time.time() - t0, 1), "n_sequences": len(seqs)}
        cache.parent.mkdir(parents=True, exist_ok=True)
        E.write_json({**r, "_eval_wall_s": timings[f"eval {name}"]["eval_wall_s"]}, cache)
        return r

    def evaluations(name, params, cfg, folder: Path):
        log(f"evaluating {name}")
        return {"test": run_eval(f"{name} test", params, cfg, test, folder / "eval_test.json"),
                "long": run_eval(f"{name} long", params, cfg, long_, folder / "eval_long.json", curves=True) if long_ else None}  # fmt: skip

    def checkpoint_outputs(ablation=None):  # tables so far (a killed run still leaves them)
        write_outputs(out, args, data, manifest, main_w, results, sizes, timings, ablation, time.time() - t_start)

    results["Ours"] = evaluations("Ours", main_params, main_cfg, work / f"main_eval_{main_w.parent.name}_{main_w.name}")
    checkpoint_outputs()

    for kind in args.kinds:
        label = B.LABELS[kind]
        sc = star_config(kind, args, data, main_model_overrides)
        sdir = work / f"{kind}_star"
        sw = trained(sdir, sc, timings, f"{label}*")
        reuse_timing(sdir, timings, f"{label}*")
        sp, scfg = B.load_weights(sw)
        sizes[f"{label}*"] = {"n_params": n_params(sp), "backbone_params": n_params(sp["backbone"]),
                              "obj_head_params": n_params(sp["obj_head"]), "baseline": sc.baseline}  # fmt: skip
        results[f"{label}*"] = evaluations(f"{label}*", sp, scfg, sdir)
        checkpoint_outputs()
        pc = plugin_config(kind, sc, sw, main_w, args)
        pdir = work / f"{kind}_plugin"
        pw = trained(pdir, pc, timings, f"{label} + Fusion")
        reuse_timing(pdir, timings, f"{label} + Fusion")
        pp, pcfg = B.load_weights(pw)
        sizes[f"{label} + Fusion"] = {"n_params": n_params(pp)}
        results[f"{label} + Fusion"] = evaluations(f"{label} + Fusion", pp, pcfg, pdir)
        checkpoint_outputs()

    ablation = None
    if not args.no_ablation:
        ablation = []
        mcfg = main_cfg
        log("Stage I ablation: full model")
        ablation.append(("full (main model's Stage I)", stage1_scores(main_params, mcfg, test)))
        ablation.append(("no temperature calibration (T = 1)", stage1_scores(main_params, mcfg, test, temperature_one=True)))
        base = dict(main_tc)
        base.update(dataset=str(data))
        base["stages"] = {"1": base["stages"]["1"]}
        base.pop("baseline", None)
        base.pop("init_from", None)
        for label, change in ABLATIONS:
            tc = TrainConfig.from_dict(_merge(base, change))
            name = "ablation: " + label
            adir = work / ("ablation_" + label.replace(" ", "_").replace("(", "").replace(")", ""))
            aw = trained(adir, tc, timings, name, stages=("1",))
            reuse_timing(adir, timings, name)
            ap_, acfg = load_weights(aw)
            ablation.append((label, stage1_scores(ap_, acfg, test)))
            checkpoint_outputs(ablation)

    write_outputs(out, args, data, manifest, main_w, results, sizes, timings, ablation, time.time() - t_start)
    log(f"done in {time.time() - t_start:.0f} s; tables in {out}")
    return 0


def write_outputs(out, args, data, manifest, main_w, results, sizes, timings, ablation, total_s):
    stars = [f"{B.LABELS[k]}*" for k in KIND_ORDER if f"{B.LABELS[k]}*" in results]
    n_test = results["Ours"]["test"]["n_sequences"]
    quick = " **QUICK SMOKE RUN: tiny models, a few steps, numbers meaningless.**" if args.quick else ""
    data, main_w = E.display_path(data, ROOT), E.display_path(main_w, ROOT)  # no machine paths in results
    common = (f"Synthetic test split of `{data}` (seed {manifest.get('seed')}, {n_test} sequences, "
              f"{results['Ours']['test']['n_frames']} frames), frame-weighted means; cm, degrees, km/s³ "
              f"(jerk of the world joints). Definitions: docs/metrics.md.{quick}")  # fmt: skip
    md = []

    cols1 = [("obj_err_cm", "Obj Err (cm)"), ("hoi_err_cm", "HOI Err (cm)"), ("ang_err_deg", "Ang Err (deg)"),
             ("pos_err_cm", "Pos Err (cm)"), ("jitter_km_s3", "Jitter (km/s³)")]  # fmt: skip
    rows = [(s, protocol_row(results[s]["test"], "without_root", "star")) for s in stars]
    rows.append(("Ours (Fusion)", protocol_row(results["Ours"]["test"], "without_root", "fusion")))
    md.append(md_table("Table 1: without root translation (ground-truth root)",
                       common + " The ground-truth root drives the body and the wrists (Stage III re-run).", cols1, rows))

    cols2 = [("obj_err_cm", "Obj Err (cm)"), ("hoi_err_cm", "HOI Err (cm)"), ("pos_err_cm", "Pos Err (cm)"),
             ("trans_err_cm", "Trans Err (cm)"), ("jitter_km_s3", "Jitter (km/s³)")]  # fmt: skip
    order2 = [s for s in ("TransPose*", "GlobalPose*", "TIP*", "DIP*") if s in results]
    rows = [(s + (" †" if s in ("TIP*", "DIP*") else ""), protocol_row(results[s]["test"], "with_root", "star")) for s in order2]
    rows.append(("Ours (Fusion)", protocol_row(results["Ours"]["test"], "with_root", "fusion")))
    md.append(md_table("Table 2: with root translation", common + " † not in the paper's Table 2: TIP*'s root is "
                       "its integrated velocity output; DIP has no translation, its root here is a parameter-free "
                       "stance-foot heuristic (docs/baselines.md).", cols2, rows))  # fmt: skip
    md.append("## Root speed ratio per true-speed band (Table 2's rows, with root)\n\nPredicted over true horizontal "
              "root speed on 0.5 s hops, summed over the frames whose true speed lies in the band (frames in "
              "parentheses; docs/metrics.md).\n\n" + E.format_speed_bands([(lab, r.get(M.SPEED_BANDS_KEY)) for lab, r in rows], "Method"))  # fmt: skip

    cols3 = [("obj_err_cm", "Obj Err (cm)"), ("hoi_err_cm", "HOI Err (cm)")]
    heads = (("fk_only", "Our Method – FK"), ("imu_only", "Our Method – IMU Only"), ("fusion", "Our Method – Fusion"))
    for proto, ptitle in (("with_root", "with root"), ("without_root", "without root")):
        rows = [(lab, protocol_row(results["Ours"]["test"], proto, h)) for h, lab in heads]
        if results["Ours"].get("long"):
            rows += [(lab + " (long split)", protocol_row(results["Ours"]["long"], proto, h)) for h, lab in heads]
        md.append(md_table(f"Table 3: object-translation heads ({ptitle})", common + f" Main model weights: `{main_w}`. "
                           "The long split (60-120 s sequences) is scored separately; bold = best over all rows.", cols3, rows))  # fmt: skip

    cols4 = [("obj_err_cm", "Obj Err (cm)"), ("hoi_err_cm", "HOI Err (cm)")]
    rows = []
    for s in stars:
        plug = s[:-1] + " + Fusion"
        rows.append((s, protocol_row(results[s]["test"], "without_root", "star")))
        if plug in results:
            rows.append((s + " – Fusion", protocol_row(results[plug]["test"], "without_root", "fusion")))
    rows.append(("Ours (Fusion)", protocol_row(results["Ours"]["test"], "without_root", "fusion")))
    md.append(md_table("Table 4: Fusion on the backbones (plug-in; without root translation)", common +
                       " \"– Fusion\": the backbone in place of Stage II, the main model's Stage I (frozen) and its "
                       "Stage III fine-tuned on the backbone's body. Bold = best over all rows; compare each pair.", cols4, rows))  # fmt: skip
    rows = []
    for s in stars:
        plug = s[:-1] + " + Fusion"
        rows.append((s, protocol_row(results[s]["test"], "with_root", "star")))
        if plug in results:
            rows.append((s + " – Fusion", protocol_row(results[plug]["test"], "with_root", "fusion")))
    rows.append(("Ours (Fusion)", protocol_row(results["Ours"]["test"], "with_root", "fusion")))
    md.append(md_table("Table 4b: the plug-in study with root translation", common, cols4 + [("trans_err_cm", "Trans Err (cm)")], rows))

    if results["Ours"].get("long"):
        n_long = results["Ours"]["long"]["n_sequences"]
        rows = [(s, protocol_row(results[s]["long"], "with_root", "star")) for s in stars]
        for s in stars:
            plug = s[:-1] + " + Fusion"
            if plug in results:
                rows.append((plug, protocol_row(results[plug]["long"], "with_root", "fusion")))
        rows.append(("Ours (Fusion)", protocol_row(results["Ours"]["long"], "with_root", "fusion")))
        md.append(md_table(f"Long sequences (with root; {n_long} sequences of 60-120 s)", "Frame-weighted means over the long split.",
                           cols2, rows))  # fmt: skip

    if ablation:
        cola = [("contact_f1_mean", "Contact F1 (mean L/R)"), ("contact_f1_left", "F1 L"), ("contact_f1_right", "F1 R"),
                ("contact_wrong_hand", "Wrong hand"),
                ("contact_nll", "Contact NLL"), ("contact_ece", "Contact ECE"), ("obj_vel_err_cm_s", "Obj vel err (cm/s)")]  # fmt: skip
        note = (common + " Stage I only, trained with the main run's config and seed, one switch off at a time; "
                "contact threshold 0.5; wrong hand = share of true contact frames predicted for the other hand only; "
                "NLL / ECE (10 bins) of p_L, p_R; obj vel err = mean ‖v̂_O - v_O‖ over frames t >= 1. "
                "Bold = best (highest F1, lowest wrong hand / NLL / ECE / error).")  # fmt: skip
        md.append(md_table("Stage I ablation", note, cola, ablation))

    work_s = sum(v.get("train_wall_s") or v.get("eval_wall_s") or 0.0 for v in timings.values())
    lines = [f"# Tables on the synthetic data{' (quick smoke run)' if args.quick else ''}", "",
             f"Generated by `experiments/run_tables.py{' --quick' if args.quick else ''} --out {E.display_path(args.out, ROOT)}`: "
             f"training + evaluation wall time {work_s / 60:.1f} min in total (sum of `timings.json`, 2 shared CPU "
             f"cores); this invocation {total_s / 60:.1f} min (finished runs and evaluations are reused). Sizes: "
             "`sizes.json`; pooled metrics: `results.json` (per sequence and curves: `<workdir>/<run>/eval_*.json`). "
             "Baselines: docs/baselines.md.", ""]  # fmt: skip
    (out / ("tables_quick.md" if args.quick else "tables.md")).write_text("\n".join(lines + md))
    tag = "_quick" if args.quick else ""
    pooled = {name: {split: None if r is None else {k: r[k] for k in ("n_sequences", "n_frames", "weighting", "protocols")}
                     for split, r in res.items()} for name, res in results.items()}  # fmt: skip
    # pooled metrics only (per-sequence metrics and curves: <workdir>/<run>/eval_*.json)
    (out / f"results{tag}.json").write_text(json.dumps(E.to_jsonable(pooled), indent=1))
    (out / f"sizes{tag}.json").write_text(json.dumps(sizes, indent=1, default=str))
    (out / f"timings{tag}.json").write_text(json.dumps(timings, indent=1))
    if ablation:
        (out / f"stage1_ablation{tag}.json").write_text(json.dumps(E.to_jsonable(dict(ablation)), indent=1))

    if results["Ours"].get("long") and "curves" in results["Ours"]["long"]:
        E.plot_curves(results["Ours"]["long"]["curves"], out / f"fig5_heads_error_vs_time{tag}.png",
                      title="Main model, long split (with root): cumulative error vs time per object head")  # fmt: skip
        styles = {"DIP*": "c-", "TIP*": "m-", "TransPose*": "b-", "GlobalPose*": "g-"}
        tr = {s: (results[s]["long"]["curves"], "star", styles[s]) for s in stars if results[s].get("long")}
        tr["Ours (Fusion)"] = (results["Ours"]["long"]["curves"], "fusion", "r-")
        plot_lines(tr, "trans_err_cm", out / f"fig3_trans_error_vs_time{tag}.png",
                   "Cumulative root-translation error, long split", "cumulative mean Trans Err (cm)")
        ob = dict(tr)
        for s in stars:
            plug = s[:-1] + " + Fusion"
            if plug in results and results[plug].get("long"):
                ob[plug] = (results[plug]["long"]["curves"], "fusion", styles[s].replace("-", "--"))
        plot_lines(ob, "obj_err_cm", out / f"fig_obj_error_vs_time{tag}.png",
                   "Cumulative object error, long split (with root)", "cumulative mean Obj Err (cm)")
        plot_lines(ob, "hoi_err_cm", out / f"fig_hoi_error_vs_time{tag}.png",
                   "Cumulative HOI error, long split (with root)", "cumulative mean HOI Err (cm)")


if __name__ == "__main__":
    raise SystemExit(main())
