"""`imuhoi export`: a prediction as BVH motion (Blender, Unity) or a Rerun recording (.rrd).

See imuhoi_jax.io.motion_export and docs/sensors.md.
"""

HELP = "export a prediction (imuhoi infer output) as .bvh (SMPL-24 skeleton, Y up, metres) or .rrd (Rerun)"
EXAMPLE = "imuhoi export --pred pred.npz --input seq.npz --to motion.bvh"

FORMATS = (".bvh", ".rrd")


def add_arguments(p):
    p.add_argument("--pred", required=True, metavar="PRED.npz", help="`imuhoi infer` output")
    p.add_argument("--to", required=True, metavar="FILE.bvh|FILE.rrd", help="output file; the suffix picks the format")
    p.add_argument("--input", metavar="SEQ.npz",
                   help="the input sequence: ground truth drawn beside the prediction (.rrd), the object's "
                        "orientation and box (.rrd), the body's bone offsets (.bvh, else from the prediction)")  # fmt: skip
    p.add_argument("--fps", type=float, default=None, help="frame rate (default: the prediction's)")


def main(args) -> int:
    import sys
    from pathlib import Path

    import numpy as np

    from imuhoi_jax.io import motion_export

    out = Path(args.to)
    ext = out.suffix.lower()
    try:
        if ext not in FORMATS:
            raise ValueError(f"--to must end in {' or '.join(FORMATS)} (found {out.name!r})")
        if ext == ".rrd" and not motion_export.rerun_available():
            raise RuntimeError("the .rrd export needs rerun-sdk: pip install 'imuhoi-jax[rerun]' (or pip install "
                               "rerun-sdk)")  # fmt: skip
        if not Path(args.pred).is_file():
            raise ValueError(f"{args.pred}: no such prediction file")
        try:
            with np.load(args.pred, allow_pickle=False) as z:
                pred = {k: z[k] for k in z.files}
        except Exception as e:
            raise ValueError(f"{args.pred}: not a readable .npz file ({e})") from None
        if "fps" in pred:
            pred["fps"] = float(pred["fps"])
        seq = None
        if args.input:
            from imuhoi_jax.io import data

            seq = data.load_sequence(args.input, allow_nan=True)
        if ext == ".bvh":
            offsets = seq.offsets if seq is not None and seq.offsets is not None else None
            motion_export.write_bvh(pred, out, fps=args.fps, offsets=offsets)
        else:
            motion_export.write_rrd(pred, out, seq=seq, fps=args.fps)
    except (ValueError, OSError, RuntimeError) as e:
        print(f"imuhoi export: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0
