"""`imuhoi stream`: run the model live on UDP sensor frames; JSON lines out (stdout or UDP).

Datagram layouts, sequencing and the output record: imuhoi_jax.io.stream and docs/sensors.md.
"""

HELP = "run the model live on UDP sensor frames (JSON or binary datagrams) and write JSON lines"
EXAMPLE = ("imuhoi stream --weights imuhoi-v4-cmu --listen 127.0.0.1:9763 --calibration calib.json "
           "--out udp://127.0.0.1:9764")


def add_arguments(p):
    p.add_argument("--weights", metavar="NAME|DIR", help="a shipped weights name (`imuhoi weights` lists them, e.g. imuhoi-v4-cmu) or a weights folder (config.json + params/) (without it: random "
                   "weights from --config, plumbing only)")  # fmt: skip
    p.add_argument("--config", metavar="FILE", help="model config JSON for random weights (no --weights)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the random weights")
    p.add_argument("--listen", required=True, metavar="HOST:PORT", help="UDP address to receive frames on")
    p.add_argument("--out", default="-", metavar="udp://HOST:PORT|-", help="where the JSON lines go (default stdout)")
    p.add_argument("--calibration", metavar="CALIB.json", help="`imuhoi calibrate` output, applied to every frame; "
                   "S0 = its calibration pose")  # fmt: skip
    p.add_argument("--obj-pos", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="object start position (m); needed without a calibration that has one")
    p.add_argument("--height", type=float, default=1.75, help="body height (m) without a calibration")
    p.add_argument("--window", type=int, default=3, help="reorder window (frames) before a frame counts as missing")
    p.add_argument("--max-wait", type=float, default=0.1, metavar="S", help="longest wait for a missing frame (s)")
    p.add_argument("--idle-timeout", type=float, default=30.0, metavar="S",
                   help="stop after this long without a datagram (s)")
    p.add_argument("--max-frames", type=int, default=None, help="stop after this many output frames")
    p.add_argument("--allow-remote", action="store_true", help="allow non-loopback addresses (default: loopback only)")


def main(args) -> int:
    import json
    import sys
    from types import SimpleNamespace

    from imuhoi_jax.io import stream
    from imuhoi_jax.commands.infer import _model

    try:
        params, cfg, random_init = _model(SimpleNamespace(weights=args.weights, config=args.config, seed=args.seed))
        runner = stream.StreamRunner(params, cfg, calib=args.calibration, obj_pos=args.obj_pos, height=args.height)
        stream.parse_address(args.listen, "--listen", args.allow_remote)  # fail before compiling
        stream.parse_out(args.out, args.allow_remote)
        print("imuhoi stream: compiling the per-frame step ...", file=sys.stderr, flush=True)
        runner.warmup()
        server = stream.StreamServer(runner, args.listen, args.out, window=args.window, max_wait_s=args.max_wait,
                                     idle_timeout_s=args.idle_timeout, max_frames=args.max_frames,
                                     allow_remote=args.allow_remote)  # fmt: skip
    except (ValueError, OSError) as e:
        print(f"imuhoi stream: error: {e}", file=sys.stderr)
        return 2
    except Exception as e:  # checkpoint errors and the like: one clear line
        print(f"imuhoi stream: error: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    if random_init:
        print("imuhoi stream: WARNING: no --weights, RANDOMLY INITIALISED parameters", file=sys.stderr)
    print(f"imuhoi stream: listening on udp://{server.address[0]}:{server.address[1]}", file=sys.stderr, flush=True)
    try:
        summary = server.serve()
    except KeyboardInterrupt:
        summary = {"interrupted": True}
    print("imuhoi stream: " + json.dumps(summary), file=sys.stderr)
    return 0
