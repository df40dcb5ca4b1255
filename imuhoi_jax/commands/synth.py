"""`imuhoi synth`: generate the embedded synthetic HOI dataset (DESIGN section 4) as schema-1 files."""

from __future__ import annotations

HELP = "generate the embedded synthetic HOI dataset (schema-1 .npz files + manifest.json)"
EXAMPLE = "imuhoi synth --out data/synth --n-train 100 --n-val 20 --n-test 20 --n-long 2 --seed 0"


def add_arguments(p):
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--n-train", type=int, default=100, help="training sequences, 5-10 s each (default 100)")
    p.add_argument("--n-val", type=int, default=20, help="validation sequences, 5-10 s (default 20)")
    p.add_argument("--n-test", type=int, default=20, help="test sequences, 5-10 s (default 20)")
    p.add_argument("--n-long", type=int, default=2, help="long sequences, 60-120 s, split 'long' (default 2)")
    p.add_argument("--seed", type=int, default=0, help="master seed; same seed, same files (default 0)")
    p.add_argument("--noise", choices=("clean", "default", "robustness"), default="default",
                   help="IMU noise of the val/test/long splits: clean = exact readings, default = "
                   "sensor noise, bias, tilt noise, heading drift, miscalibration; robustness = "
                   "default plus dropped and NaN samples, read with load_sequence(..., allow_nan=True) (default: default)")
    p.add_argument("--train-noise", choices=("clean", "training", "default"), default="clean",
                   help="IMU noise baked into the train split (default clean: training augments on the fly)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30)")
    p.add_argument("--grasp-random", type=float, default=0.0, metavar="SHARE",
                   help="share of sequences with randomised grasps: the object IMU strapped on in a random "
                   "orientation, one-hand grasps anywhere on the object (SynthConfig.grasp_random; the "
                   "*-grasp test sets use 1; default 0)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset in --out")


def main(args) -> int:
    import sys
    import time
    from pathlib import Path

    from imuhoi_jax.motion import dataset, imu
    from imuhoi_jax.motion.synth import SynthConfig

    def preset(name):
        return None if name == "clean" else imu.NoiseConfig.preset(name)

    t0 = time.perf_counter()
    try:
        cfg = SynthConfig(grasp_random=args.grasp_random)
        m = dataset.build_dataset(args.out, args.n_train, args.n_val, args.n_test, args.n_long, args.seed,
                                  synth_config=cfg, noise=preset(args.noise),
                                  train_noise=preset(args.train_noise), fps=args.fps, progress=True,
                                  overwrite=args.overwrite)
    except (FileExistsError, ValueError) as e:
        print(f"imuhoi synth: {e}", file=sys.stderr)
        return 2
    dt = time.perf_counter() - t0
    counts = ", ".join(f"{len(v)} {k}" for k, v in m["splits"].items())
    print(f"wrote {sum(len(v) for v in m['splits'].values())} sequences ({counts}; {m['n_frames']} frames "
          f"at {m['fps']:g} fps) to {Path(args.out).resolve()} in {dt:.1f} s")
    print(f"manifest: {Path(args.out).resolve() / 'manifest.json'} (sha256 {m['sha256'][:16]}...)")
    return 0
