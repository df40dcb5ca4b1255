"""`imuhoi convert omomo|behave|imhd|bvh`: real HOI datasets or BVH motion -> schema-1 sequences +
manifest.json.

See docs/datasets.md for where each dataset and body-model file comes from and what the
converters assume, and docs/real-motion.md for BVH (skeletons, rest poses, the HOI composer).
"""

HELP = "convert OMOMO / BEHAVE / IMHD2 or BVH motion into schema-1 sequences (docs/datasets.md, docs/real-motion.md)"
EXAMPLE = ("imuhoi convert behave --root data/behave --out data/behave_imuhoi --body-model models/smplh\n"
           "  imuhoi convert bvh --root mocap/ --out data/mocap_hoi --skeleton auto --objects compose")

_DEFAULT_CROP = {"omomo": "none", "behave": "all", "imhd": "all"}


def add_arguments(p):
    p.add_argument("dataset", choices=("omomo", "behave", "imhd", "bvh"), help="which dataset (bvh: "
                   "motion capture files, retargeted to SMPL-24, HOI composed on them)")
    p.add_argument("--root", required=True, help="the dataset folder (OMOMO: the folder of its .p "
                   "pickles or one pickle; BEHAVE: the 30 fps params folder; IMHD2: the folder with "
                   "ground_truth/ and imu_preprocessed/)")
    p.add_argument("--out", required=True, help="output folder for the .npz sequences and manifest.json")
    p.add_argument("--body-model", default=None,
                   help="SMPL-H (BEHAVE, IMHD2; OMOMO: SMPL-X or SMPL-H, optional) model file, or "
                   "a folder holding SMPLH_MALE.pkl / SMPLH_FEMALE.pkl / smplh/neutral/model.npz ...")
    p.add_argument("--fps", type=float, default=30.0, help="output frame rate (default 30)")
    p.add_argument("--source-fps", type=float, default=None,
                   help="the dataset's frame rate (default: OMOMO 30, BEHAVE 30, IMHD2 60)")
    p.add_argument("--up-axis", default=None, choices=("auto", "x", "-x", "y", "-y", "z", "-z"),
                   help="the source world's up axis (default: OMOMO z, BEHAVE -y (camera), IMHD2 auto)")
    p.add_argument("--floor", default=None, choices=("auto", "keep"),
                   help="put the floor at y = 0 from the lowest vertex/foot ('auto', default for "
                   "BEHAVE and IMHD2) or keep the dataset's height ('keep', default for OMOMO)")
    p.add_argument("--crop", default=None, choices=("none", "train", "all"),
                   help="cut 5-10 s windows after the split: 'train' = train+val, 'all' = every split "
                   "(default for BEHAVE, IMHD2: the paper crops for training and evaluation; the "
                   "whole test sequences are kept as split 'long'), 'none' (default for OMOMO)")
    p.add_argument("--crop-min", type=float, default=5.0, help="shortest window, s (default 5)")
    p.add_argument("--crop-max", type=float, default=10.0, help="longest window, s (default 10)")
    p.add_argument("--no-long", action="store_true", help="with a cropped test split, do not also "
                   "write the whole test sequences as split 'long'")
    p.add_argument("--val-frac", type=float, default=0.1, help="share of train moved to val (default 0.1)")
    p.add_argument("--test-frac", type=float, default=0.2,
                   help="test share where the dataset has no split (IMHD2; default 0.2)")
    p.add_argument("--seed", type=int, default=0, help="seed of the generated splits and the crops")
    p.add_argument("--objects", default=None, help="object meshes folder (default: OMOMO "
                   "<root>/captured_objects, BEHAVE <root>/objects, IMHD2 <root>/object_templates); "
                   "bvh: 'compose' (default: a catalogue object picked up where a hand goes) or 'none' "
                   "(a static object away from the body, no contact)")
    g = p.add_argument_group("bvh")
    g.add_argument("--skeleton", default="auto", help="bvh: auto | cc (Character Creator CC_Base) | cmu "
                   "(MotionBuilder-friendly CMU / Mixamo names) | bandai (Bandai Namco Research Motion "
                   "Dataset) | smpl (this project's export) | MAP.json ({SMPL joint: BVH joint or null for a "
                   "joint the rig lacks}) (default auto, from the joint names)")
    g.add_argument("--rest", default=None, help="bvh: the rest (T-pose) reference: auto (the zero pose if it "
                   "is a T-pose, else a T-pose solved from the rig; where the rig cannot be solved, the zero "
                   "pose, said on the console and in the manifest) | zero | FRAME (an index of the clip) | "
                   "REST.bvh (frame 0 of a file of the same rig) (default: cc -> the shipped CC T-pose, "
                   "every other rig -> auto). Frames where the body jumps (a bind pose, a spliced take) are "
                   "cut or split off: manifest dropped_frames, docs/real-motion.md")
    g.add_argument("--translation", default="auto", choices=("auto", "replace", "add"),
                   help="bvh: position channels are the joint's whole local translation (replace: Maya-style "
                   "rigs) or an addition to OFFSET (add) (default auto: decided per file from the joints "
                   "below the root; a file whose joints disagree is refused)")
    g.add_argument("--height", type=float, default=None, help="bvh: rescale the body to this height, m "
                   "(default: keep the file's size; units are detected: m, cm or inches)")
    g.add_argument("--noise", default="default", choices=("clean", "default", "training"),
                   help="bvh: noise of the synthesised IMUs (default: realistic test-time noise)")
    p.add_argument("--split", default=None, help="BEHAVE: split.json (default <root>/split.json)")
    p.add_argument("--synth-object-imu", action="store_true",
                   help="IMHD2: synthesise the object IMU instead of keeping the real one")
    p.add_argument("--obj-imu-gravity", default="auto", choices=("auto", "remove", "keep"),
                   help="IMHD2 real object IMU: remove gravity from its acceleration (auto: when present)")
    p.add_argument("--limit", type=int, default=None, help="convert only the first N recordings")
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def options_from_args(args):
    from imuhoi_jax.io.convert import ConvertOptions

    crop = args.crop or _DEFAULT_CROP[args.dataset]
    crop = {"none": (), "train": ("train", "val"), "all": ("train", "val", "test")}[crop]
    return ConvertOptions(
        fps=args.fps, source_fps=args.source_fps, up_axis=args.up_axis, floor=args.floor, crop=crop,
        crop_s=(args.crop_min, args.crop_max), long=not args.no_long, val_frac=args.val_frac,
        test_frac=args.test_frac, seed=args.seed, synth_object_imu=args.synth_object_imu,
        obj_imu_gravity=args.obj_imu_gravity, limit=args.limit, overwrite=args.overwrite,
        progress=not args.quiet)


def _main_bvh(args) -> int:
    import sys

    from imuhoi_jax.io.bvh_clip import BVHError
    from imuhoi_jax.io.convert import bvh

    try:
        m = bvh.convert(args.root, args.out, skeleton=args.skeleton, rest=args.rest, height=args.height,
                        translation=args.translation,
                        fps=args.fps, objects=args.objects or "compose", seed=args.seed, noise=args.noise,
                        overwrite=args.overwrite, progress=not args.quiet)
    except (BVHError, ValueError, FileNotFoundError, FileExistsError) as e:
        print(f"imuhoi convert bvh: {e}", file=sys.stderr)
        return 2
    for line in report_lines(m):
        print(line)
    worst = max(c["fk_err_max_m"] for c in m["clips"].values())
    print(f"wrote {len(m['splits']['test'])} sequences ({m['n_frames']} frames at {m['fps']:g} fps, "
          f"objects {m['objects']}; retarget FK error <= {1000 * worst:.1f} mm) and manifest.json to {args.out}")
    return 0


def report_lines(manifest) -> list[str]:
    """What `imuhoi convert bvh` says about each sequence beyond the summary: frames cut or split off
    at jumps (``dropped_frames``) and a ``--rest auto`` that fell back to the zero pose."""
    out = []
    for name, c in manifest["clips"].items():
        if c.get("rest_fallback"):
            out.append(f"{name}: --rest auto fell back to the {c['rest_fallback']}")
        if c.get("dropped_frames"):
            a, b = c["source_frames"]
            cuts = "; ".join(f"frames {f}-{last}: {why}" for f, last, why in c["dropped_frames"])
            out.append(f"{name}: frames {a}-{b} of {c['source']} kept, {c['n_frames']} frames at "
                       f"{c['fps']:g} fps; dropped {cuts}")
    return out


def main(args) -> int:
    import sys

    from imuhoi_jax.io.convert import get_converter

    if args.dataset == "bvh":
        return _main_bvh(args)
    try:
        opts = options_from_args(args)
        mod = get_converter(args.dataset)
        kw = {"body_model": args.body_model, "objects": args.objects}
        if args.dataset == "behave":
            kw["split_file"] = args.split
        m = mod.convert(args.root, args.out, opts, **kw)
    except (ValueError, FileNotFoundError, FileExistsError) as e:
        print(f"imuhoi convert {args.dataset}: {e}", file=sys.stderr)
        return 2
    counts = ", ".join(f"{k} {len(v)}" for k, v in m["splits"].items())
    print(f"wrote {len(m['sequences'])} sequences ({m['n_frames']} frames at {m['fps']:g} fps; {counts}) "
          f"and manifest.json to {args.out}")
    return 0
