"""`imuhoi weights`: the weights shipped with this install (package data, ``imuhoi_jax.shipped``).

For each: its name (what ``--weights NAME`` takes in every command), folder, license (read from its
``LICENSE``), training data (its ``CREDITS.md``) and headline figures (its ``metrics.json``: the
fusion head, the model's own root, on the test sets it was selected and scored on). The default,
what ``imuhoi demo`` runs, is the newest freely usable one (``shipped.default``).
"""

HELP = "list the shipped weights: name, training data, license, headline figures (--weights NAME takes these)"
EXAMPLE = "imuhoi weights            # or: imuhoi weights --json"


def add_arguments(p):
    p.add_argument("--json", action="store_true", dest="as_json", help="print the list as JSON instead")


def _figures(m: dict) -> str:
    def f(k, unit):
        v = m.get(k)
        return f"{v:.2f} {unit}" if isinstance(v, (int, float)) else "-"

    return (f"Obj Err {f('obj_err_cm', 'cm')}, HOI Err {f('hoi_err_cm', 'cm')}, Pos Err {f('pos_err_cm', 'cm')}, "
            f"Ang Err {f('ang_err_deg', 'deg')}, Trans Err {f('trans_err_cm', 'cm')}")  # fmt: skip


def main(args) -> int:
    import json
    import textwrap

    from imuhoi_jax import shipped

    names = shipped.names()
    default = shipped.default() if names else None
    infos = [shipped.describe(shipped.path(n)) for n in names]
    if args.as_json:
        print(json.dumps({"root": str(shipped.root()) if names else None, "newest": names[-1] if names else None,
                          "default": default, "weights": infos}, indent=2))  # fmt: skip
        return 0
    if not names:
        print("no weights are shipped with this install (imuhoi_jax._weights is missing); pass --weights FOLDER")
        return 0
    print(f"{len(names)} shipped weights in {shipped.root()} (newest last; `imuhoi demo` runs {default}, "
          "the newest freely usable one):")
    for info in infos:
        print(f"\n{info['name']}" + ("  (default)" if info["name"] == default else ""))
        print(f"  license:        {info['license']}" + (f" ({info['license_file']})" if info["license_file"] else ""))
        print(textwrap.fill(info["training_data"], 100, initial_indent="  training data:  ",
                            subsequent_indent=" " * 18))  # fmt: skip
        print(f"  credits:        {info['credits'] or 'no CREDITS.md'}")
        for m in info["metrics"]:
            print(f"  {m['test_set']} ({m['n_sequences']} sequences, {m['n_frames']} frames; fusion, with root): "
                  f"{_figures(m)}")  # fmt: skip
    print("\nuse one with --weights NAME, e.g. `imuhoi infer --weights " + names[-1] + " --input SEQ.npz --out PRED.npz`")
    return 0
