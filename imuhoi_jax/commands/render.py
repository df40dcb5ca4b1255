"""`imuhoi render`: a sequence (and optionally a prediction) as GIF, PNG contact sheet, MP4 or GLB."""

from __future__ import annotations

HELP = "render a sequence (and optionally a prediction): .gif, .png (contact sheet), .mp4 or .glb (glTF scene)"
EXAMPLE = "imuhoi render --input data/synth/test_0000.npz --pred pred.npz --out test_0000.gif"

FORMATS = (".gif", ".png", ".mp4", ".glb")


def add_arguments(p):
    p.add_argument("--input", required=True, help="schema-1 sequence .npz (ground truth is drawn)")
    p.add_argument("--pred", default=None, help="optional prediction .npz (`imuhoi infer` output), drawn beside it")
    p.add_argument("--out", required=True, help="output file: .gif / .mp4 (animation), .png (contact sheet), "
                   ".glb (glTF: one node per drawn frame, animated; see docs/analysis.md)")
    p.add_argument("--fps", type=float, default=10.0, help="GIF/MP4 playback rate (default 10)")
    p.add_argument("--stride", type=int, default=3, help="GIF/MP4/GLB: draw every n-th frame (default 3)")
    p.add_argument("--frames", type=int, default=8, help="PNG: frames on the contact sheet (default 8; with --pred a second row)")


def _load(path, what):
    """A Sequence via imuhoi_jax.io.data.load_sequence, or the raw arrays of a motion-only file."""
    from pathlib import Path

    import numpy as np

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{what} file not found: {path}")
    if what == "input":
        try:
            from imuhoi_jax.io.data import load_sequence
        except ImportError:  # pragma: no cover - data module not installed
            load_sequence = None
        if load_sequence is not None:
            try:
                return load_sequence(path, allow_nan=True)
            except ValueError as e:
                with np.load(path, allow_pickle=False) as z:
                    if "joints" not in z.files and "pose" not in z.files:
                        raise
                    print(f"note: {path} is not a full schema-1 sequence ({e}); drawing its motion arrays")
    with np.load(path, allow_pickle=False) as z:
        return {k: (str(z[k]) if z[k].dtype.kind in "US" else z[k]) for k in z.files}


def main(args) -> int:
    import sys
    from pathlib import Path

    out = Path(args.out)
    ext = out.suffix.lower()
    if ext not in FORMATS:
        print(f"imuhoi render: --out must end in one of {', '.join(FORMATS)} (found {out.name!r})", file=sys.stderr)
        return 2
    from tqdm import tqdm

    from imuhoi_jax.io import export
    from imuhoi_jax.evaluation import render

    try:
        seq = _load(args.input, "input")
        pred = _load(args.pred, "prediction") if args.pred else None
        out.parent.mkdir(parents=True, exist_ok=True)
        with tqdm(total=1, desc=f"rendering {out.name}", unit="file") as bar:
            if ext == ".gif":
                if pred is None:
                    render.render_gif(seq, out, fps=args.fps, stride=args.stride)
                else:
                    render.render_gif(seq, out, pred=pred, fps=args.fps, stride=args.stride)
            elif ext == ".png":
                render.render_contact_sheet(seq, out, n_frames=args.frames, pred=pred)
            elif ext == ".mp4":
                export.write_mp4(seq, out, pred=pred, fps=args.fps, stride=args.stride)
            else:
                export.write_glb(seq, out, pred=pred, stride=args.stride)
            bar.update(1)
    except (ValueError, export.FFmpegNotFoundError) as e:
        print(f"imuhoi render: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out.resolve()}")
    return 0
