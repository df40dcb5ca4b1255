"""`imuhoi calibrate`: sensor-to-bone mountings, heading and accelerometer bias from a still pose.

The recording (an `imuhoi import-imu` output) starts with the subject standing still in a T-pose
or N-pose for ``--seconds``; see imuhoi_jax.io.calibration and docs/sensors.md.
"""

HELP = "calibrate sensor mountings + heading from a still T-pose / N-pose at the start of a recording"
EXAMPLE = "imuhoi calibrate --input seq.npz --pose npose --seconds 2 --obj-pos 0.3 0 0.5 --out calib.json"


def add_arguments(p):
    p.add_argument("--input", required=True, metavar="SEQ.npz", help="schema-1 sequence (imuhoi import-imu output)")
    p.add_argument("--pose", choices=("tpose", "npose"), default="tpose",
                   help="the still pose held: tpose (arms out sideways, palms down) or npose (arms down, palms in)")
    p.add_argument("--seconds", type=float, default=2.0, help="length of the still window (s)")
    p.add_argument("--start", type=float, default=0.0, help="start of the still window (s from the first frame)")
    p.add_argument("--out", required=True, metavar="CALIB.json", help="calibration file to write")
    p.add_argument("--obj-pos", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="object IMU position at the start (m): origin on the floor under the pelvis, +Z the "
                        "subject's facing, +X their left, +Y up (needed later by infer / stream)")  # fmt: skip
    p.add_argument("--height", type=float, default=1.75, help="body height (m) for the initial state")
    p.add_argument("--pelvis-forward", default="+z", choices=("+x", "-x", "+y", "-y", "+z", "-z"),
                   help="the pelvis sensor axis that points forward out of the body (default +z)")
    p.add_argument("--pelvis-up", default="+y", choices=("+x", "-x", "+y", "-y", "+z", "-z"),
                   help="the pelvis sensor axis that points up (default +y)")
    p.add_argument("--max-motion-deg", type=float, default=5.0, help="stillness limit: rotation from the mean (deg)")


def main(args) -> int:
    import sys

    from imuhoi_jax.io import calibration, data

    try:
        seq = data.load_sequence(args.input)
        c = calibration.calibrate(seq, pose=args.pose, seconds=args.seconds, start_s=args.start,
                                  pelvis_forward=args.pelvis_forward, pelvis_up=args.pelvis_up, obj_pos=args.obj_pos,
                                  height=args.height, max_motion_deg=args.max_motion_deg)  # fmt: skip
        c["source"] = str(args.input)
        calibration.save_calibration(c, args.out)
    except (ValueError, OSError) as e:
        print(f"imuhoi calibrate: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}: {args.pose}, frames {c['frames'][0]}-{c['frames'][1] - 1}, heading {c['heading_deg']:.1f}°")
    for s, a in c["mount_angle_deg"].items():
        st = c["stillness"][s]
        print(f"  {s:16s} mounting {a:5.1f}° from the bone axes, still to {st['max_rotation_deg']:.2f}°")
    if c["obj_pos"] is None:
        print("  note: no --obj-pos; give the object's start position to infer / stream with --obj-pos")
    return 0
