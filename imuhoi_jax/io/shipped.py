"""The shipped weights: package data, found with ``importlib.resources`` (DESIGN 11, 12).

The weights live in the repository's top-level ``weights/<name>/`` folders; ``pyproject.toml``
maps the package ``imuhoi_jax._weights`` onto that folder, so a wheel carries each of them as
``imuhoi_jax/_weights/<name>/`` and an editable install finds them in the checkout. Every such
folder holds ``config.json``, ``params/`` (orbax), ``params.sha256.json``, ``metrics.json`` and
``LICENSE`` + ``CREDITS.md`` (its training data; weights trained on non-commercial data carry that
data's license). Names sort so that the newest is last; ``imuhoi demo`` uses it.

``--weights`` (every command) and :func:`imuhoi_jax.io.checkpoint.load_weights` take a folder or a
shipped name (:func:`resolve`: an existing path wins). This module imports no JAX.
"""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

PACKAGE = "imuhoi_jax._weights"


class CheckpointError(RuntimeError):
    """A checkpoint or weights folder that cannot be used as asked (``imuhoi_jax.io.checkpoint``
    re-exports it; defined here so that this module needs nothing of checkpoint's)."""


# the first line of a LICENSE file -> its SPDX identifier (anything else is shown as written)
_SPDX = {
    "mit license": "MIT",
    "attribution-noncommercial 4.0 international": "CC-BY-NC-4.0",
    "creative commons attribution-noncommercial 4.0 international": "CC-BY-NC-4.0",
    "creative commons attribution-noncommercial 4.0 international public license": "CC-BY-NC-4.0",
    "attribution 4.0 international": "CC-BY-4.0",
    "apache license": "Apache-2.0",
}


def root() -> Path | None:
    """The folder that holds the shipped ``<name>/`` weights folders, or None when there is none.

    The location of the package ``imuhoi_jax._weights`` (``importlib.util.find_spec``, the folder
    ``importlib.resources`` gives: a wheel's ``site-packages/imuhoi_jax/_weights``, an editable
    install's ``weights/``); without any install (a checkout on
    ``PYTHONPATH``) the checkout's ``weights/`` beside the package."""
    # the package's spec, not an import of it: importing would run weights/__init__.py and leave a
    # __pycache__/ among the weights folders
    try:
        spec = importlib.util.find_spec(PACKAGE)
    except ModuleNotFoundError:
        spec = None
    for loc in (spec.submodule_search_locations or []) if spec is not None else []:
        p = Path(os.fspath(loc))
        if not p.is_dir():  # not on a file system (a zipped install): orbax needs real files
            raise RuntimeError(f"{PACKAGE} is not installed as files ({loc!r}); install the wheel unzipped")
        return p
    checkout = Path(__file__).resolve().parents[2] / "weights"
    return checkout if (checkout / "__init__.py").is_file() else None


def names() -> list[str]:
    """The shipped weights' names, sorted: the newest is last."""
    r = root()
    if r is None:
        return []
    return sorted(p.name for p in r.iterdir() if p.is_dir() and (p / "config.json").is_file())


def newest() -> str:
    """The name of the newest shipped weights (the last in sort order): ``imuhoi demo``'s default."""
    n = names()
    if not n:
        raise CheckpointError(f"no shipped weights found (looked for {PACKAGE} with importlib.resources and in "
                              "the checkout's weights/); pass --weights FOLDER")  # fmt: skip
    return n[-1]


# licenses that let anyone use the weights for anything, commercial work included
FREE_LICENSES = ("MIT", "Apache-2.0", "CC-BY-4.0")


def default() -> str:
    """The weights every command runs without ``--weights`` (``imuhoi demo``): the newest shipped
    weights with a ``FREE_LICENSES`` license, so that an install never hands non-commercial weights
    to a user who did not ask for them; the newest of all when none is free."""
    n = names()
    free = [x for x in n if license_of(root() / x) in FREE_LICENSES]
    return free[-1] if free else newest()


def announce_license(folder) -> None:
    """Print ``license_line`` to stderr when the weights' license is not a free one (every command
    that loads them: non-commercial weights never run unannounced)."""
    import sys

    lic = license_of(folder)
    if lic not in FREE_LICENSES and lic != "unknown":
        print(f"note: {license_line(folder)}", file=sys.stderr)


def path(name: str) -> Path:
    """The folder of the shipped weights ``name`` (CheckpointError naming the shipped ones if unknown)."""
    if name in names():
        return root() / name
    raise CheckpointError(f"{name}: no shipped weights of that name ({_listing()})")


def resolve(spec) -> Path:
    """A ``--weights`` value -> its folder: an existing path as it is, else a shipped name.

    Raises CheckpointError (one line, listing the shipped names) when it is neither."""
    p = Path(os.fspath(spec)).expanduser()
    if p.exists():
        return p
    s = os.fspath(spec)
    if s in names():
        return root() / s
    raise CheckpointError(f"{s}: no such weights folder and no shipped weights of that name ({_listing()})")


def _listing() -> str:
    n = names()
    return f"shipped: {', '.join(n)}; `imuhoi weights` describes them" if n else "no weights are shipped with this install"


def license_of(folder) -> str:
    """The license of a weights folder: the SPDX id of its ``LICENSE`` (the file's first line when
    not a known one), else a ``License:`` line of its ``CREDITS.md``, else ``"unknown"``."""
    d = Path(folder)
    lic = d / "LICENSE"
    if lic.is_file():
        first = next((ln.strip() for ln in lic.read_text(errors="replace").splitlines() if ln.strip()), "")
        key = first.lower().rstrip(".").lstrip("# ").strip()
        return _SPDX.get(key, first or "unknown")
    credits = d / "CREDITS.md"
    if credits.is_file():
        for ln in credits.read_text(errors="replace").splitlines():
            if ln.lower().startswith("license:"):
                return ln.split(":", 1)[1].strip().split(" (")[0].rstrip(".") or "unknown"
    return "unknown"


def training_data(folder) -> str:
    """What a weights folder was trained on: the ``Training data:`` paragraph of its ``CREDITS.md``,
    else the name and size of the training set in ``dataset.json``, else ``"unknown"``."""
    d = Path(folder)
    credits = d / "CREDITS.md"
    if credits.is_file():
        para, on = [], False
        for ln in credits.read_text(errors="replace").splitlines():
            if ln.lower().startswith("training data:"):
                on, ln = True, ln.split(":", 1)[1]
            elif on and not ln.strip():
                break
            if on:
                para.append(ln.strip())
        if para:
            return " ".join(" ".join(para).split())
    ds = d / "dataset.json"
    if ds.is_file():
        try:
            t = json.loads(ds.read_text()).get("training", {})
            return f"{t.get('name', '?')} (seed {t.get('seed', '?')}, {t.get('n_sequences', {}).get('train', '?')} training sequences)"
        except (ValueError, AttributeError):
            pass
    return "unknown"


def headline(folder) -> list[dict]:
    """The headline figures of a weights folder's ``metrics.json``: per test set (synthetic, and real
    motion when evaluated), the fusion head with the model's own root: Obj / HOI / Pos / Ang / Trans Err."""
    m = Path(folder) / "metrics.json"
    if not m.is_file():
        return []
    try:
        res = json.loads(m.read_text())
    except ValueError:
        return []
    rows = []
    for label, r in (("synthetic test", res), ("real-motion test", res.get("real_test")),
                     ("real-motion test B", res.get("real_test_b"))):
        f = ((r or {}).get("protocols", {}).get("with_root", {}) or {}).get("fusion")
        if not f:
            continue
        rows.append({"test_set": label, "n_sequences": r.get("n_sequences"), "n_frames": r.get("n_frames"),
                     **{k: f.get(k) for k in ("obj_err_cm", "hoi_err_cm", "pos_err_cm", "ang_err_deg", "trans_err_cm")}})  # fmt: skip
    return rows


def describe(folder) -> dict:
    """Name, folder, license, credit file, training data and headline figures of a weights folder."""
    d = Path(folder)
    credits = d / "CREDITS.md"
    return {"name": d.name, "path": str(d), "license": license_of(d),
            "license_file": str(d / "LICENSE") if (d / "LICENSE").is_file() else None,
            "credits": str(credits) if credits.is_file() else None,
            "training_data": training_data(d), "metrics": headline(d)}  # fmt: skip


def license_line(folder) -> str:
    """One line for a command that runs these weights: name, license, credit file."""
    info = describe(folder)
    credit = info["credits"] or "no CREDITS.md"
    return f"weights {info['name']}: license {info['license']}, training data and credits: {credit}"
