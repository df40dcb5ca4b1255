"""`imuhoi import-imu`: vendor IMU exports -> a schema-1 sequence (IMU fields only) at the model's rate.

Writes SEQ.npz and, beside it, SEQ.import.json: per sensor the file, device tag, rate, dropped
rows and why, clock wraps, missing source samples and the output frames that hold a value across
a gap (hold-and-flag). See docs/sensors.md.
"""

HELP = "read Xsens DOT / MT Manager / generic CSV IMU exports into a schema-1 sequence for `imuhoi infer`"
EXAMPLE = ("imuhoi import-imu --format xsens-dot --input recordings/ --map SENSORS.json --out seq.npz --fps 30")


def add_arguments(p):
    p.add_argument("--format", required=True, choices=("xsens-dot", "xsens-mt", "csv"),
                   help="xsens-dot: Movella/Xsens DOT app CSV; xsens-mt: MT Manager text export (MTw, MTi); "
                        "csv: the generic layout of docs/sensors.md (one row per time and sensor)")  # fmt: skip
    p.add_argument("--input", required=True, nargs="+", metavar="FILES_OR_DIR",
                   help="the export files, or folders holding them")
    p.add_argument("--map", required=True, metavar="SENSORS.json",
                   help="flat JSON object mapping each of pelvis, left_lower_leg, right_lower_leg, head, "
                        "left_forearm, right_forearm, object to a file name (or its start, e.g. 'Pelvis' for "
                        "Pelvis_2021...csv), a DeviceTag / sensor id, or a generic-CSV sensor id")  # fmt: skip
    p.add_argument("--out", required=True, metavar="SEQ.npz", help="schema-1 sequence to write")
    p.add_argument("--fps", type=float, default=30.0, help="output frame rate (the model's: 30)")
    p.add_argument("--align", choices=("auto", "clock", "start"), default="auto",
                   help="time base: the shared device clock (synced sensors), each file's first sample, or auto "
                        "(clock when every file says it was synced)")  # fmt: skip
    p.add_argument("--max-gap", type=float, default=None, metavar="S",
                   help="longest gap between samples that is interpolated (default 1.5 output frames); frames "
                        "inside longer gaps hold the last sample and are flagged")  # fmt: skip
    p.add_argument("--missing", choices=("hold", "nan"), default="hold",
                   help="frames in a gap: hold the last sample (default), or write NaN for "
                        "`imuhoi infer --on-invalid hold` to hold and flag per frame")  # fmt: skip
    p.add_argument("--gravity", type=float, default=9.81, help="gravity removed from raw acceleration (m/s²)")
    g = p.add_argument_group("generic CSV (--format csv)")
    g.add_argument("--acc", choices=("free", "raw"), default="free",
                   help="free: earth frame, gravity removed; raw: sensor-frame specific force incl. gravity")
    g.add_argument("--acc-unit", choices=("m/s2", "g"), default="m/s2")
    g.add_argument("--up", choices=("z", "y"), default="z", help="earth frame up axis (z: ENU / NWU; y: this project's)")
    g.add_argument("--quat-order", choices=("wxyz", "xyzw"), default=None, help="order of columns q0..q3")
    g.add_argument("--rate", type=float, default=None, help="nominal sample rate, Hz (default: median time step)")


def main(args) -> int:
    import sys
    import warnings
    from pathlib import Path

    from imuhoi_jax.io import checkpoint, data, sensors

    out = Path(args.out)
    try:
        if out.suffix != ".npz":
            raise ValueError(f"--out {out}: expected a .npz file name")
        opts = sensors.CsvOptions(acc=args.acc, acc_unit=args.acc_unit, up=args.up, quat_order=args.quat_order,
                                  rate_hz=args.rate)  # fmt: skip
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            seq, report = sensors.import_imu(args.format, args.input, args.map, fps=args.fps, align=args.align,
                                             max_gap=args.max_gap, gravity=args.gravity, missing=args.missing,
                                             csv_options=opts, name=out.stem)  # fmt: skip
        data.save_sequence(seq, out, allow_nan=args.missing == "nan", validate=False)
    except (ValueError, OSError) as e:
        print(f"imuhoi import-imu: error: {e}", file=sys.stderr)
        return 2
    for w in caught:
        print(f"imuhoi import-imu: warning: {w.message}", file=sys.stderr)
    rep_path = out.with_suffix(".import.json")
    checkpoint.write_json_atomic(rep_path, report)
    print(f"wrote {out}: {seq.n_frames} frames at {args.fps:g} fps ({report['duration_s']:.2f} s, align "
          f"{report['align']}); report {rep_path}")  # fmt: skip
    for s, r in report["sensors"].items():
        notes = [f"{k.replace('_', ' ')} {v}" for k, v in r["dropped"].items()]
        # what was cut to the common time range, and filled across gaps, in seconds (issue 31)
        for where, cut in zip(("start", "end"), r["trimmed_s"]):
            if cut >= 0.5 / args.fps:
                notes.append(f"trimmed {cut:.2f} s at the {where}")
        if r["missing_source_samples"]:
            notes.append(f"{r['missing_source_samples']} missing samples")
        if r["held_frames"]:
            notes.append(f"{r['held_frames']} frames ({r['held_frames'] / args.fps:.2f} s) held across gaps")
        print(f"  {s:16s} {Path(r['file']).name} ({r['device']}, {r['rate_hz']:.4g} Hz, {r['acc_kind']} acc)"
              + (": " + ", ".join(notes) if notes else ""))  # fmt: skip
    return 0
