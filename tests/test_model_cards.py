"""Model cards (issue 32 item 5, DESIGN 13): every weights folder has a ``README.md`` in the Hugging
Face layout whose front matter parses and names the folder's license, datasets, metrics and tags;
its figures are the folder's ``metrics.json`` (and the physics report's) values; ``imuhoi weights
NAME`` prints it; ``experiments/model_cards.py --check`` says the cards are what it writes.

The front matter is read with the small block-YAML reader below (PyYAML is not a dependency of the
package; where it is installed, the reader is checked against it)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from imuhoi_jax import cli
from imuhoi_jax.io import shipped

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = sorted(p for p in (ROOT / "weights").iterdir() if (p / "config.json").is_file())
LICENSES = {"MIT License": "mit", "Attribution-NonCommercial 4.0 International": "cc-by-nc-4.0"}
# a card table's column -> the metrics key it shows
COLUMN_KEYS = {"Obj Err (cm)": "obj_err_cm", "HOI Err (cm)": "hoi_err_cm", "Pos Err (cm)": "pos_err_cm",
               "Ang Err (deg)": "ang_err_deg", "Trans Err (cm)": "trans_err_cm", "Trans Err 1 s (cm)": "trans_err_1s_cm",
               "Path ratio": "path_ratio", "Jitter (km/s³)": "jitter_km_s3", "Contact F1 L": "contact_f1_left",
               "Contact F1 R": "contact_f1_right", "Wrong hand": "contact_wrong_hand"}  # fmt: skip
PROTOCOLS = {"with root": "with_root", "GT root": "without_root"}


# ---- a reader for the block YAML of a front matter (mappings, lists, scalars; no flow style)


def _scalar(t: str):
    t = t.strip()
    if len(t) >= 2 and t[0] == t[-1] and t[0] in "'\"":
        return t[1:-1]
    for conv in (int, float):
        try:
            return conv(t)
        except ValueError:
            pass
    return {"true": True, "false": False, "null": None, "~": None}.get(t, t)


def _lines(text: str) -> list[tuple[int, str]]:
    """(indent, text) per line; ``- key: v`` becomes ``-`` and, two deeper, ``key: v``."""
    out = []
    for raw in text.splitlines():
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        ind, t = len(raw) - len(raw.lstrip(" ")), raw.strip()
        while t.startswith("- ") and re.match(r"- [^:]+:( |$)", t):
            out.append((ind, "-"))
            ind, t = ind + 2, t[2:].strip()
        out.append((ind, t))
    return out


def _block(lines, i: int, ind: int):
    if lines[i][1] == "-" or lines[i][1].startswith("- "):
        items = []
        while i < len(lines) and lines[i][0] == ind and (lines[i][1] == "-" or lines[i][1].startswith("- ")):
            if lines[i][1] == "-":
                item, i = _block(lines, i + 1, lines[i + 1][0])
            else:
                item, i = _scalar(lines[i][1][2:]), i + 1
            items.append(item)
        return items, i
    out = {}
    while i < len(lines) and lines[i][0] == ind and not lines[i][1].startswith("-"):
        key, _, val = lines[i][1].partition(":")
        i += 1
        if val.strip():
            out[key.strip()] = _scalar(val)
        elif i < len(lines) and (lines[i][0] > ind or (lines[i][0] == ind and lines[i][1].startswith("-"))):
            out[key.strip()], i = _block(lines, i, lines[i][0])
        else:
            out[key.strip()] = None
    return out, i


def front_matter(card: str) -> dict:
    """The YAML between the card's first two ``---`` lines, as Python data."""
    m = re.match(r"---\n(.*?)\n---\n", card, re.S)
    assert m, "the card does not start with a --- front matter block"
    lines = _lines(m.group(1))
    data, end = _block(lines, 0, 0)
    assert end == len(lines), f"unread front matter from line {lines[end]}"
    return data


def test_reader_on_a_known_document():
    doc = "a: 1\nb:\n- x\n- 2.5\nc:\n- name: n\n  inner:\n    k: v\n  list:\n  - 3\nd: 'q: r'\n"
    assert front_matter(f"---\n{doc}---\n") == {"a": 1, "b": ["x", 2.5], "c": [{"name": "n", "inner": {"k": "v"},
                                                                             "list": [3]}], "d": "q: r"}  # fmt: skip


# ---- the cards


def _card(folder: Path) -> str:
    f = folder / "README.md"
    assert f.is_file(), f"{folder.name} has no model card (README.md; experiments/model_cards.py writes it)"
    return f.read_text(encoding="utf-8")


@pytest.mark.parametrize("folder", FOLDERS, ids=lambda p: p.name)
def test_every_weights_folder_has_a_card_with_license_datasets_metrics_tags(folder):
    fm = front_matter(_card(folder))
    first = (folder / "LICENSE").read_text().splitlines()[0].strip()
    assert fm["license"] == LICENSES[first]
    credits = (folder / "CREDITS.md").read_text()
    ds = fm["datasets"]
    assert isinstance(ds, list) and ds
    assert ("cmu-mocap" in ds) == ("mocap.cs.cmu.edu" in credits)
    assert ("bandai-namco-research-motiondataset-2" in ds) == ("Bandai" in credits)
    assert fm["license"] != "mit" or "bandai-namco-research-motiondataset-2" not in ds  # NC data, NC weights
    assert isinstance(fm["metrics"], list) and "obj_err_cm" in fm["metrics"]
    assert isinstance(fm["tags"], list) and {"imu", "human-object-interaction"} <= set(fm["tags"])
    assert fm["model-index"][0]["name"] == folder.name
    card = _card(folder)
    for section in ("## Intended use", "## Training data", "## Training recipe", "## Evaluation", "## Limitations",
                    "## Citation"):  # fmt: skip
        assert f"\n{section}\n" in card, section
    assert "IMU-HOI: A Symbiotic Framework" in card.replace("{", "").replace("}", "")
    assert "imuhoi train --config experiments/configs/" in card and "experiments/ship_weights.py --run" in card


def test_reader_agrees_with_pyyaml():
    yaml = pytest.importorskip("yaml")
    for folder in FOLDERS:
        card = _card(folder)
        assert front_matter(card) == yaml.safe_load(card.split("---\n")[1]), folder.name


def _sets(folder: Path) -> dict[str, dict]:
    """data folder -> the eval JSON measured on it: metrics.json's sets and the physics report's."""
    m = json.loads((folder / "metrics.json").read_text())
    out = {}
    for res in (m, m.get("real_test"), m.get("real_test_b")):
        if res:
            d = res["data"]
            out[d if d.startswith("runs/") else f"runs/{d}"] = res
    for f in sorted((ROOT / "experiments" / "results" / "physics_report" / folder.name).glob("*.json")):
        out.setdefault(f"runs/{f.stem}", json.loads(f.read_text()))
    return out


@pytest.mark.parametrize("folder", FOLDERS, ids=lambda p: p.name)
def test_model_index_figures_are_the_measured_ones(folder):
    sets = _sets(folder)
    results = front_matter(_card(folder))["model-index"][0]["results"]
    seen = set()
    for r in results:
        res = sets[r["dataset"]["type"]]
        for mt in r["metrics"]:
            true = res["protocols"][mt["config"]]["fusion"][mt["type"]]
            assert abs(mt["value"] - true) <= 0.005 + 1e-9, (r["dataset"]["type"], mt)
            seen.add((r["dataset"]["type"], mt["config"], mt["type"]))
    m = json.loads((folder / "metrics.json").read_text())
    for res in (m, m.get("real_test"), m.get("real_test_b")):  # every standard set's headline is there
        if res:
            d = res["data"] if res["data"].startswith("runs/") else f"runs/{res['data']}"
            assert {(d, "with_root", "obj_err_cm"), (d, "without_root", "obj_err_cm"), (d, "with_root", "pos_err_cm")} <= seen


def _tables(card: str):
    """Every markdown table of the card -> (header cells, [row cells])."""
    tables, cur = [], None
    for ln in card.splitlines():
        if ln.startswith("|"):
            cells = [c.strip() for c in ln.strip().strip("|").split("|")]
            if cur is None:
                cur = (cells, [])
                tables.append(cur)
            elif not set("".join(cells)) <= set("-"):
                cur[1].append(cells)
        else:
            cur = None
    return tables


def _expect(v, cell: str):
    if v is None:
        assert cell == "–"
    else:
        decimals = len(cell.split(".")[1]) if "." in cell else 0
        assert decimals >= 2 and cell == f"{v:.{decimals}f}", (v, cell)


@pytest.mark.parametrize("folder", FOLDERS, ids=lambda p: p.name)
def test_evaluation_tables_show_the_measured_figures(folder):
    """Every fusion-table row (set, protocol) and every per-content row of real test B against the
    eval JSONs, cell by cell."""
    sets = _sets(folder)
    m = json.loads((folder / "metrics.json").read_text())
    n_rows = 0
    for header, rows in _tables(_card(folder)):
        if header[:3] == ["Set", "Sequences / frames", "Root"]:
            for row in rows:
                data = re.search(r"`(runs/[^`]+)`", row[0]).group(1)
                res = m["long"] if "split `long`" in row[0] else sets[data]
                assert row[1] == f"{res['n_sequences']} / {res['n_frames']}"
                f = res["protocols"][PROTOCOLS[row[2]]]["fusion"]
                for col, cell in zip(header[3:], row[3:]):
                    _expect(f.get(COLUMN_KEYS[col]), cell)
                n_rows += 1
        elif header[0] == "Content":
            by = m["real_test_b"]["by_content"]
            assert [r[0] for r in rows] == sorted(by)
            for row in rows:
                for col, cell in zip(header[2:], row[2:]):
                    _expect(by[row[0]].get(COLUMN_KEYS[col]), cell)
    n_sets = sum(1 for k in (None, "real_test", "real_test_b") if k is None or m.get(k))
    assert n_rows >= 2 * n_sets + bool(m.get("long"))  # both protocols of every standard set, and the long ones


def test_cards_are_what_the_script_writes():
    from experiments import model_cards

    assert model_cards.main(["--check"]) == 0, "run .venv/bin/python experiments/model_cards.py"


# ---- imuhoi weights NAME


def test_weights_name_prints_the_card(capsys):
    names = shipped.names()
    assert names
    for name in names:
        assert cli.main(["weights", name]) == 0
        assert capsys.readouterr().out == (shipped.root() / name / "README.md").read_text(encoding="utf-8")


def test_weights_unknown_name_is_one_line_listing_the_shipped(capsys):
    assert cli.main(["weights", "imuhoi-v9"]) == 2
    cap = capsys.readouterr()
    err = cap.err.strip()
    assert cap.out == "" and "\n" not in err and "imuhoi-v9" in err
    assert all(n in err for n in shipped.names()), err


def test_weights_folder_without_a_card_says_so(tmp_path, capsys):
    (tmp_path / "config.json").write_text("{}")
    assert cli.main(["weights", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "README.md" in err and str(tmp_path) in err


def test_wheel_globs_carry_the_cards_of_the_shipped_folders():
    """pyproject's package data ``*/*`` takes each folder's README.md; the excluded folders (not in the
    wheel) are excluded whole, so a card is in the wheel exactly when its weights are."""
    import fnmatch
    import tomllib

    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    include = tool["package-data"]["imuhoi_jax._weights"]
    exclude = tool.get("exclude-package-data", {}).get("imuhoi_jax._weights", [])
    for folder in FOLDERS:
        inc = any(fnmatch.fnmatch(f"{folder.name}/README.md", g) for g in include)
        exc = any(fnmatch.fnmatch(f"{folder.name}/README.md", g) for g in exclude)
        params_exc = any(fnmatch.fnmatch(f"{folder.name}/config.json", g) for g in exclude)
        assert inc and exc == params_exc, folder.name
