"""`imuhoi weights [NAME]`: the weights shipped with this install (package data, ``imuhoi_jax.io.shipped``).

``imuhoi weights NAME`` prints the model card of the weights ``NAME`` (a shipped name or a weights
folder): its ``README.md``, Hugging Face layout (YAML front matter with license, datasets, metrics,
tags; intended use, training data and recipe, evaluation tables, limitations, citation), written
by ``experiments/model_cards.py`` from the folder's own files.

Without NAME, the list. For each: its name (what ``--weights NAME`` takes in every command), folder,
license (read from its ``LICENSE``), training data (its ``CREDITS.md``) and headline figures (its
``metrics.json``: the fusion head, the model's own root, on the test sets it was selected and
scored on). The default, what ``imuhoi demo`` runs, is the newest freely usable one
(``shipped.default``).
"""

HELP = ("list the shipped weights: name, training data, license, headline figures (--weights NAME takes these); "
        "with NAME, print that model card")
EXAMPLE = "imuhoi weights            # or: imuhoi weights --json; imuhoi weights imuhoi-v4-cmu (its model card)"
CARD = "README.md"


def add_arguments(p):
    p.add_argument("name", nargs="?", default=None, metavar="NAME",
                   help="a shipped weights name (or a weights folder): print its model card (README.md)")
    p.add_argument("--json", action="store_true", dest="as_json",
                   help="print the list (with NAME: that weights' description and card path) as JSON instead")


def card_path(spec):
    """The model card of a shipped name or weights folder -> its path (CheckpointError, one line
    naming the shipped weights, for an unknown name; naming the folder when it has no card)."""
    from imuhoi_jax.io import shipped
    from imuhoi_jax.io.checkpoint import CheckpointError

    folder = shipped.resolve(spec)
    card = folder / CARD
    if not card.is_file():
        raise CheckpointError(f"{spec}: no model card ({card} is missing); `imuhoi weights` lists the shipped weights")
    return card


def _print_card(spec, as_json: bool) -> int:
    import json

    from imuhoi_jax.io import shipped

    card = card_path(spec)
    if as_json:
        print(json.dumps({**shipped.describe(card.parent), "model_card": str(card)}, indent=2))
    else:
        print(card.read_text(encoding="utf-8"), end="")
    return 0


def _figures(m: dict) -> str:
    def f(k, unit):
        v = m.get(k)
        return f"{v:.2f} {unit}" if isinstance(v, (int, float)) else "-"

    return (f"Obj Err {f('obj_err_cm', 'cm')}, HOI Err {f('hoi_err_cm', 'cm')}, Pos Err {f('pos_err_cm', 'cm')}, "
            f"Ang Err {f('ang_err_deg', 'deg')}, Trans Err {f('trans_err_cm', 'cm')}")  # fmt: skip


def main(args) -> int:
    import json
    import textwrap

    from imuhoi_jax.io import shipped

    if args.name is not None:
        return _print_card(args.name, args.as_json)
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
    print("\nuse one with --weights NAME, e.g. `imuhoi infer --weights " + names[-1] + " --input SEQ.npz --out PRED.npz`;"
          " `imuhoi weights NAME` prints its model card")
    return 0
