"""`imuhoi infer`: run the IMU-HOI model on the IMU signals of one schema-1 sequence.

Ground-truth keys of the input are ignored, except frame 0 for the initial state S0 (pose,
root, offsets, joints, obj_pos, obj_rot) unless ``--calibrated-init`` is given: then S0 is the
calibration rest state (standing rest pose facing the pelvis IMU's frame-0 heading, zero
velocities, body of ``--height``, the object at ``--obj-pos`` with the object IMU's frame-0
orientation). ``--stream`` feeds the frames one by one through ``model.step`` (same numbers).
"""

HELP = "run trained weights (a shipped name or a folder) on IMU-only input: offline or frame by frame (--stream)"
EXAMPLE = "imuhoi infer --weights imuhoi-v4-cmu --input seq.npz --out pred.npz"

# DESIGN section 10: the keys every prediction file has (all other Outputs fields are written too)
REQUIRED_KEYS = ("pose", "root", "joints", "obj_pos", "obj_pos_fk_left", "obj_pos_fk_right", "obj_pos_imu",
                 "gate_weights", "contact_prob", "contact_prior", "foot_contact_prob", "obj_vel")  # fmt: skip


def add_arguments(p):
    p.add_argument("--weights", metavar="NAME|DIR",
                   help="a shipped weights name (`imuhoi weights` lists them, e.g. imuhoi-v4-cmu) or a weights folder (config.json + params/). Without it the model runs with RANDOMLY INITIALISED parameters built "
                        "from --config (or the default config): shapes and plumbing only, meaningless numbers")  # fmt: skip
    p.add_argument("--input", required=True, metavar="FILE.npz", help="schema-1 sequence (IMU keys required)")
    p.add_argument("--out", required=True, metavar="FILE.npz", help="prediction file to write")
    p.add_argument("--stream", action="store_true", help="run frame by frame through the streaming step function")
    p.add_argument("--config", metavar="FILE", help="model config JSON (ModelConfig fields, or a file with a 'model' "
                   "key); only used without --weights")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the random parameters (without --weights)")
    p.add_argument("--calibrated-init", action="store_true",
                   help="S0 from a calibration rest state instead of the input's frame-0 ground truth")
    p.add_argument("--height", type=float, default=1.75, help="body height (m) for --calibrated-init")
    p.add_argument("--obj-pos", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="object position at frame 0 (m, world) for --calibrated-init")
    p.add_argument("--on-invalid", choices=("error", "hold"), default="error",
                   help="a NaN/Inf or missing sensor sample: stop with an error naming frame and sensor (default) "
                        "or hold the last valid sample and flag the frame (output key invalid_frame)")  # fmt: skip
    p.add_argument("--calibration", metavar="CALIB.json",
                   help="`imuhoi calibrate` output: corrects the IMU signals (mountings, heading, accelerometer "
                        "bias) and takes S0 from it (the calibration pose at frame 0; --obj-pos overrides its object "
                        "position)")  # fmt: skip
    p.add_argument("--head", choices=("fusion", "fk_only", "imu_only"),
                   help="object head written as obj_pos (default: the config's, normally fusion)")


def _load_input(path):
    import numpy as np

    try:
        from imuhoi_jax.io.data import load_sequence
    except ImportError:  # the data module is not there: a minimal reader
        load_sequence = None
    if load_sequence is not None:
        return load_sequence(path, allow_nan=True)
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def _model(args):
    import jax

    from imuhoi_jax.model import pipeline as model

    if args.weights:
        if args.config:
            raise ValueError("give either --weights (which carries its config.json) or --config, not both")
        try:
            from imuhoi_jax.io.checkpoint import load_weights
        except ImportError as e:
            raise ValueError(f"--weights needs imuhoi_jax.io.checkpoint.load_weights, which is not available ({e})") from None
        params, cfg = load_weights(args.weights)
        return params, cfg, False
    if args.config:
        with open(args.config) as f:
            cfg = model.ModelConfig.from_json(f.read())
    else:
        cfg = model.ModelConfig()
    return model.init_params(jax.random.PRNGKey(args.seed), cfg), cfg, True


def _initial_state(args, seq):
    import numpy as np

    from imuhoi_jax.model import inputs

    if getattr(args, "calibration", None):
        from imuhoi_jax.io import calibration

        return calibration.initial_state(args.calibration, obj_pos=args.obj_pos)
    if args.calibrated_init:
        if args.obj_pos is None:
            raise ValueError("--calibrated-init needs --obj-pos X Y Z (the object's position at frame 0)")
        frames = inputs.frames_from_arrays(seq)
        pelvis, obj = np.asarray(frames.imu_ori[0, 0]), np.asarray(frames.obj_ori[0])
        heading = inputs.heading_rotation(pelvis) if np.isfinite(pelvis).all() else None
        obj_rot = obj if np.isfinite(obj).all() else None
        return inputs.init_from_calibration(args.obj_pos, height=args.height, obj_rot=obj_rot, heading=heading)
    try:
        return inputs.init_from_ground_truth(seq, frame=0, velocities="zero", height=args.height)
    except ValueError as e:
        raise ValueError(f"{args.input}: no frame-0 ground truth for the initial state ({e}); "
                         "use --calibrated-init --obj-pos X Y Z for IMU-only recordings") from None  # fmt: skip


def main(args) -> int:
    import sys

    import jax
    import numpy as np
    from tqdm import tqdm

    from imuhoi_jax.model import inputs, pipeline as model

    try:
        seq = _load_input(args.input)
        if getattr(args, "calibration", None):
            from imuhoi_jax.io import calibration

            seq = {**calibration.apply_calibration(seq, args.calibration), "fps": seq.fps}
        params, cfg, random_init = _model(args)
        if args.head:
            import dataclasses

            cfg = dataclasses.replace(cfg, head=args.head)
        init = _initial_state(args, seq)
        x = inputs.prepare_inputs(seq, cfg, init, on_invalid=args.on_invalid)
    except (ValueError, FileNotFoundError, OSError) as e:
        print(f"imuhoi infer: error: {e}", file=sys.stderr)
        return 2
    except Exception as e:  # checkpoint errors and the like: one clear line
        print(f"imuhoi infer: error: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    if random_init:
        print("imuhoi infer: WARNING: no --weights given, running RANDOMLY INITIALISED parameters "
              f"(seed {args.seed}); the outputs show shapes, not a trained model", file=sys.stderr)  # fmt: skip
    T = x.n_frames
    if args.stream:
        step = model.make_step(params, cfg)  # parameters as compile-time constants: lower latency
        frames = inputs.frames_from_arrays(seq)
        frames_np = jax.tree.map(np.asarray, frames)
        carry = jax.jit(model.init_carry, static_argnums=1)(params, cfg, init)
        outs = []
        for t in tqdm(range(T), desc="infer (stream)", unit="frame", file=sys.stderr):
            carry, o = step(carry, jax.tree.map(lambda a: a[t], frames_np))
            outs.append(jax.tree.map(np.asarray, o))
        out = jax.tree.map(lambda *a: np.stack(a), *outs)
    else:
        with tqdm(total=1, desc="infer (offline: compile + run)", unit="seq", file=sys.stderr) as bar:
            out = jax.jit(model.run, static_argnums=1)(params, cfg, x, init)
            jax.block_until_ready(out)
            bar.update(1)
    arrays = out.to_numpy()
    arrays["fps"] = np.float32(cfg.fps)
    arrays["head"] = np.array(cfg.head)
    block = _plausibility(arrays, cfg.fps, init)
    np.savez(args.out, **arrays)
    n_bad = int(arrays["invalid_frame"].sum())
    print(f"wrote {args.out}: {T} frames, {len(arrays)} keys" + (f", {n_bad} frames with held samples" if n_bad else ""))
    if block["n_implausible"]:
        from imuhoi_jax.evaluation.plausibility import describe

        print(f"imuhoi infer: warning: {describe(block)}", file=sys.stderr)
    return 0


def _plausibility(arrays, fps, init) -> dict:
    """Add the plausibility of the predicted body to ``arrays`` (docs/metrics.md "Plausibility"):
    ``implausible_frame`` (T,) bool (any check), ``implausible_<check>`` (T,) bool per check and
    ``plausibility``, the block as a JSON string (``json.loads(str(npz["plausibility"]))``).
    The standing height comes from S0's body (init.offsets). -> the block."""
    import json

    import numpy as np

    from imuhoi_jax.evaluation import plausibility as P

    flags, block = P.check(arrays["root"], arrays["joints"], fps, np.asarray(init.offsets))
    for k, f in flags.items():
        arrays[P.FLAG_PREFIX + k] = f
    arrays["plausibility"] = np.array(json.dumps(block))
    return block
