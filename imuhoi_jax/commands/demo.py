"""`imuhoi demo`: the main job on the embedded default data.

Generates fresh synthetic test sequences (a seed the shipped model never saw, with realistic
test-time sensor noise), runs the shipped weights on them, prints the metrics table of both
protocols and all three heads, and writes plots and animations into ``--out``:

- ``metrics.json`` / ``metrics.md``: ``imuhoi eval`` output on the fresh test sequences;
- ``curves.png``: cumulative error against time on a long sequence (paper Figs. 3 and 5);
- ``analysis/``: ``imuhoi analyze`` on the first sequence: gate weights vs ground-truth contact
  (``weights.png``), per-branch object error (``branch_errors.png``), the gate-logit sensitivity
  map (``sensitivity.png``), the beta-tau sweep (``sweep.png``) and ``analysis.json``;
- ``demo.gif``: ground truth (left) and prediction (right), ``contact_sheet.png``;
- ``metrics_real.json`` / ``.md``, ``real_demo.gif``, ``real_contact_sheet.png``: the same on fresh
  real-motion test sequences (CMU subject 06, never trained on, HOI composed on the motion);
- ``demo.glb`` (and ``demo.mp4`` when ffmpeg is installed) when the export module is present.

The weights are the newest shipped (package data, ``imuhoi_jax.io.shipped``; ``imuhoi weights`` lists
them) unless ``--weights`` names others; the demo prints their license and credit file. It compiles
three model programs, once each, and compiles them at once on the cores (XLA compiles without the
GIL; the animations are drawn in a thread beside them): both test sets are evaluated in batches of
one shape (``evaluate(fill_batch=True)``); the long sequence's evaluation (a shape of its own) runs
in a thread from the start; the two animated predictions come from one ``model.run`` program
(sensor samples padded to a common length; the model is causal, so the padding changes no frame),
whose outputs are also the analysis's Stages I-III (``analysis.analyze(outputs=...)``).
``--quick`` (CI) runs 2 + 2 sequences and leaves out the long-sequence curves and the analysis.
"""

HELP = ("the main job: the newest shipped weights on fresh synthetic and real-motion test data: both metrics "
        "tables, error curves, analysis figures, animations")  # fmt: skip
EXAMPLE = "imuhoi demo --out demo_out            # or, smaller and faster: imuhoi demo --quick --out d"

QUICK = {"n_test": 2, "n_real": 2, "n_long": 0}


def add_arguments(p):
    p.add_argument("--out", default="demo_out", help="output folder (created)")
    p.add_argument("--weights", default=None, metavar="NAME|DIR", help="a shipped weights name (`imuhoi weights`) "
                   "or a weights folder (default: the newest freely usable (MIT) shipped weights; non-commercial ones "
                   "only when named)")  # fmt: skip
    p.add_argument("--n-test", type=int, default=None, help="number of fresh 5-10 s test sequences (default 8; 2 with --quick)")
    p.add_argument("--n-real", type=int, default=None, help="number of fresh real-motion test sequences (CMU "
                   "subject 06, never trained on, HOI composed on it; default 4; 2 with --quick)")
    p.add_argument("--n-long", type=int, default=None, help="number of fresh 60-120 s sequences for the drift "
                   "curves (default 1; 0 with --quick)")  # fmt: skip
    p.add_argument("--quick", action="store_true", help="a smaller demo (CI): 2 synthetic + 2 real-motion test "
                   "sequences, no long-sequence curves, no analysis figures; still both metrics tables and the "
                   "animations")  # fmt: skip
    p.add_argument("--seed", type=int, default=777, help="seed of the fresh data (default 777; the shipped weights "
                   "were trained on seeds 2026 (synth-v1) and 2028 (v2-real) and scored on 2026's test split)")  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def main(args) -> int:
    import sys
    import threading
    import time

    import jax
    import numpy as np

    import json
    from pathlib import Path

    from imuhoi_jax.evaluation import analysis
    from imuhoi_jax.model import pipeline as model
    from imuhoi_jax.motion import realmotion
    from imuhoi_jax.evaluation import evaluate as E
    from imuhoi_jax.io.checkpoint import CheckpointError, load_weights
    from imuhoi_jax.motion.dataset import build_dataset, load_split
    from imuhoi_jax.motion.imu import NoiseConfig

    from imuhoi_jax.io import shipped

    defaults = QUICK if args.quick else {"n_test": 8, "n_real": 4, "n_long": 1}
    for k, v in defaults.items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    if args.n_test < 1:
        raise ValueError(f"--n-test must be >= 1, found {args.n_test}")
    out = Path(args.out)
    progress = not args.no_progress
    t0 = time.time()
    try:
        wdir = shipped.resolve(args.weights if args.weights is not None else shipped.default())
        params, cfg = load_weights(wdir)
    except CheckpointError as e:
        print(f"imuhoi demo: error: {e}\n(train a model with `imuhoi train --config experiments/configs/synthetic.json "
              "--workdir runs/synth-v1` and pass --weights runs/synth-v1/weights)", file=sys.stderr)  # fmt: skip
        return 2
    out.mkdir(parents=True, exist_ok=True)
    print(f"[1/5] weights {wdir}")
    print(f"      {shipped.license_line(wdir)}")
    data = out / "data"
    build_dataset(data, 0, 0, args.n_test, args.n_long, args.seed, noise=NoiseConfig.default(), progress=progress,
                  overwrite=True)  # fmt: skip
    test = load_split(data, "test")
    print(f"[2/5] generated {len(test)} test sequences (seed {args.seed}, test-time sensor noise) in {data}")
    # Three programs compile at once on the cores (XLA compiles without the GIL), beside the
    # animations (matplotlib, GIL-bound): the long-sequence evaluation (a shape of its own) in a
    # thread from here on; the animations' model.run (one program for both shown sequences, their
    # sensor samples padded to one length; its outputs are also the analysis's Stages I-III),
    # whose results start the drawing thread; then the test sets' evaluation (one program for both).
    long = load_split(data, "long") if args.n_long > 0 else []
    long_eval = None
    if long:
        long_eval = _start(E.evaluate, params, cfg, long, protocols=("with_root",), progress=False, curves=True)
    real = []
    if args.n_real > 0:
        realmotion.build_mixed_dataset(out / "data_real", 0, 0, args.n_real, 0, args.seed, real_share=1.0,
                                       noise=NoiseConfig.default(), progress=progress, overwrite=True,
                                       name="imuhoi-real-test")
        real = load_split(out / "data_real", "test")
    seq = test[0]
    shown = [seq] + ([max(real, key=lambda q: (q.contact.any(1).mean() > 0.2, q.n_frames))] if real else [])
    run = jax.jit(model.run, static_argnums=1)
    T_pad = E.padded_length(max(s.n_frames for s in shown))
    preds = [_predict(run, params, cfg, s, T_pad) for s in shown]
    np.savez(out / f"pred_{seq.name}.npz", **preds[0])
    if real:
        np.savez(out / f"pred_real_{shown[1].name}.npz", **preds[1])
    # every other figure is drawn after the drawing thread has finished (pyplot state)
    pictures = {}
    drawer = threading.Thread(target=_draw_animations, args=(shown, preds, out, pictures), daemon=True)
    drawer.start()
    res = E.evaluate(params, cfg, test, progress=progress, fill_batch=True)
    E.write_json(res, out / "metrics.json")
    table = E.format_table(res, title=f"imuhoi demo: {res['n_sequences']} fresh synthetic test sequences, {res['n_frames']} frames")
    (out / "metrics.md").write_text(table + "\n")
    print(f"[3/5] metrics ({out / 'metrics.json'})\n")
    print(table + "\n")
    if real:
        rres = E.evaluate(params, cfg, real, progress=progress, fill_batch=True)  # the same program as above
        E.write_json(rres, out / "metrics_real.json")
        table = E.format_table(rres, title=f"imuhoi demo: {rres['n_sequences']} real-motion test sequences (CMU "
                                           f"subject 06, composed HOI), {rres['n_frames']} frames")
        (out / "metrics_real.md").write_text(table + "\n")
        print(f"      real motion ({out / 'metrics_real.json'})\n")
        print(table + "\n")
    if not args.quick:
        results, arrays = analysis.analyze(params, cfg, seq, outputs=preds[0])  # the model ran on seq above
    drawer.join()
    if "error" in pictures:
        raise pictures["error"]
    lres = _join(long_eval) if long_eval is not None else None
    if lres is not None:
        E.plot_curves(lres["curves"], out / "curves.png", title="cumulative mean error on long sequences (with root)")
        print(f"[4/5] error-vs-time curves on {len(long)} long sequence(s): {out / 'curves.png'}")
    written = []
    if not args.quick:
        (out / "analysis").mkdir(exist_ok=True)
        (out / "analysis" / "analysis.json").write_text(json.dumps(results, indent=2) + "\n")
        title = f"{seq.name} ({seq.object} {seq.activity})"
        written += [f"analysis/{p.name}" for p in analysis.write_figures(arrays, out / "analysis", title)]
    written += pictures["written"]
    if pictures.get("note"):
        print(f"      ({pictures['note']})")
    print(f"[5/5] {seq.name}: " + ", ".join(str(out / w) for w in written))
    print(f"done in {time.time() - t0:.0f} s")
    return 0


def _start(fn, *args, **kwargs) -> tuple:
    """``fn(*args, **kwargs)`` in a daemon thread. -> (thread, result dict) for ``_join``."""
    import threading

    result = {}

    def target():
        try:
            result["value"] = fn(*args, **kwargs)
        except BaseException as e:  # re-raised by _join in the main thread
            result["error"] = e

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return thread, result


def _join(started: tuple):
    """Wait for a ``_start``ed call. -> its value (its exception re-raised)."""
    thread, result = started
    thread.join()
    if "error" in result:
        raise result["error"]
    return result["value"]


def _predict(run, params, cfg, seq, T_pad: int) -> dict:
    """``run`` (jitted ``model.run``) on ``seq`` with its sensor samples padded to ``T_pad`` frames
    (the last frame repeated), cut back to its own frames: the input preparation and the model are
    causal, so frame t depends on frames <= t only (tests/test_packaging.py checks this) and every
    length shares one program (and one ``inputs.prepare_inputs`` program).
    -> ``model.Outputs.to_numpy()``, T frames."""
    import numpy as np

    from imuhoi_jax.io.data import IMU_KEYS
    from imuhoi_jax.model import inputs

    init = inputs.init_from_ground_truth(seq)
    T = seq.n_frames
    idx = np.minimum(np.arange(T_pad), T - 1)
    x = inputs.prepare_inputs({k: np.asarray(getattr(seq, k))[idx] for k in IMU_KEYS}, cfg, init)
    pred = run(params, cfg, x, init).to_numpy()
    return {k: (v[:T] if np.ndim(v) and np.shape(v)[0] == T_pad else v) for k, v in pred.items()}


def _draw_animations(shown, preds, out, result: dict):
    """GIFs and contact sheets of the shown sequences (and demo.glb / demo.mp4 of the first one);
    result gets ``written`` (file names), ``note`` (why there is no MP4), or ``error``."""
    from imuhoi_jax.evaluation.render import render_contact_sheet, render_gif

    try:
        written = []
        for (s, p), prefix in zip(zip(shown, preds), ("", "real_")):
            render_gif(s, out / f"{prefix}demo.gif", pred=p)
            render_contact_sheet(s, out / f"{prefix}contact_sheet.png", pred=p)
            written += [f"{prefix}demo.gif", f"{prefix}contact_sheet.png"]
        try:
            from imuhoi_jax.io import export
        except ImportError:
            export = None
        if export is not None:
            export.write_glb(shown[0], out / "demo.glb", pred=preds[0])
            written.append("demo.glb")
            try:
                export.write_mp4(shown[0], out / "demo.mp4", pred=preds[0])
                written.append("demo.mp4")
            except RuntimeError as e:  # no ffmpeg on this machine
                result["note"] = f"no MP4: {e}"
        result["written"] = written
    except BaseException as e:  # re-raised by the main thread
        result["error"] = e
