"""`imuhoi examples DIR`: write the example files the docs use (package data, ``imuhoi_jax/assets/example-files``).

DIR/README.md (what each file is, its licence), DIR/xsens-dot-realtime/*.csv, DIR/xsens-dot-offline/*.csv,
DIR/xsens-mtw/*.txt (each with the SENSORS.json map the docs use), DIR/generic.csv (+ generic-SENSORS.json)
and DIR/walk.bvh. Every example in README.md and docs/ assumes `imuhoi examples examples` was run in an
empty folder. An existing file is never overwritten without ``--overwrite``.
"""

HELP = "write the example IMU exports and BVH clip that the docs use (DIR/README.md says what each is)"
EXAMPLE = "imuhoi examples examples    # then e.g. imuhoi convert bvh --root examples/walk.bvh --out walk_bvh"

# the next commands to try, printed after the files (paths relative to DIR)
NEXT = (
    "imuhoi import-imu --format xsens-dot --input {d}/xsens-dot-realtime --map {d}/xsens-dot-realtime/SENSORS.json "
    "--out walk.npz",
    "imuhoi calibrate --input walk.npz --pose npose --seconds 1 --obj-pos 0.3 0.9 0.4 --out calib.json",
    "imuhoi infer --weights imuhoi-v4-cmu --input walk.npz --calibration calib.json --out pred.npz",
    "imuhoi convert bvh --root {d}/walk.bvh --out walk_bvh",
)


def add_arguments(p):
    p.add_argument("dir", metavar="DIR", help="folder to write the files into (created if missing)")
    p.add_argument("--overwrite", action="store_true", help="replace files that already exist in DIR")


def files():
    """The shipped example files. -> [(relative path str, Traversable)], sorted by path."""
    from importlib import resources

    def walk(node, prefix):
        for c in sorted(node.iterdir(), key=lambda c: c.name):
            if c.name == "__pycache__":
                continue
            if c.is_dir():
                yield from walk(c, f"{prefix}{c.name}/")
            else:
                yield f"{prefix}{c.name}", c

    root = resources.files("imuhoi_jax").joinpath("assets/example-files")
    if not root.is_dir():
        raise OSError("the example files are missing from this install (imuhoi_jax/assets/example-files)")
    return list(walk(root, ""))


def write(directory, overwrite: bool = False) -> list:
    """Copy the example files into ``directory``. -> [written Path]. ValueError naming the first
    file that exists already (nothing is written then) unless ``overwrite``."""
    from pathlib import Path

    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise ValueError(f"{d}: exists and is not a folder")
    todo = files()
    if not overwrite:
        clash = [rel for rel, _ in todo if (d / rel).exists()]
        if clash:
            raise ValueError(f"{d / clash[0]} exists already ({len(clash)} of the {len(todo)} example files do); "
                             "pass --overwrite to replace them")  # fmt: skip
    written = []
    for rel, src in todo:
        out = d / rel
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(src.read_bytes())
        written.append(out)
    return written


def main(args) -> int:
    import os
    from pathlib import Path

    written = write(args.dir, args.overwrite)
    d = Path(args.dir)
    total = sum(p.stat().st_size for p in written)
    print(f"wrote {len(written)} example files ({total / 1000:.0f} kB) to {d} ({d / 'README.md'} says what each is):")
    folders = {}
    for p in written:
        folders.setdefault(os.path.relpath(p.parent, d), []).append(p.name)
    for folder, names in folders.items():  # the top-level files by name, each folder as a count
        print(f"  {', '.join(names)}" if folder == "." else f"  {folder}/: {len(names)} files")
    print("next, try:")
    for line in NEXT:
        print("  " + line.format(d=d.as_posix()))
    return 0
