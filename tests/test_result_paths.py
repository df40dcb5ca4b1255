"""Committed results name paths relative to the repository root, never a machine's absolute paths
(issue 16); ``evaluate.display_path`` is what the writers use."""

from __future__ import annotations

import json
import re
from pathlib import Path

from imuhoi_jax.evaluation.evaluate import display_path

ROOT = Path(__file__).resolve().parents[1]
RESULT_FILES = sorted([*ROOT.glob("experiments/results/*.md"), *ROOT.glob("experiments/results/*.json"),
                       *ROOT.glob("weights/*/*.json"), *ROOT.glob("weights/*/*.md")])
# an absolute POSIX or Windows path: /x/y, ~/x, C:\x (not a URL, not a unit such as km/s³)
ABS = re.compile(r"(?:(?<![\w.:/~])/[A-Za-z0-9_.-]+/[A-Za-z0-9_.-]+|~/|\b[A-Za-z]:\\)")


def _strings(x):
    if isinstance(x, str):
        yield x
    elif isinstance(x, dict):
        for k, v in x.items():
            yield str(k)
            yield from _strings(v)
    elif isinstance(x, list):
        for v in x:
            yield from _strings(v)


def test_committed_results_have_no_absolute_paths():
    assert RESULT_FILES, "no committed results found"
    bad = []
    for f in RESULT_FILES:
        if f.suffix == ".json":
            texts = list(_strings(json.loads(f.read_text())))
        else:  # markdown: paths are written in backticks
            texts = re.findall(r"`([^`]*)`", f.read_text())
        bad += [f"{f.relative_to(ROOT)}: {t[:80]}" for t in texts if ABS.search(t) and not t.startswith("http")]
    assert not bad, "\n".join(bad)


def test_display_path(tmp_path, monkeypatch):
    (tmp_path / "runs" / "x").mkdir(parents=True)
    assert display_path(tmp_path / "runs" / "x", tmp_path) == "runs/x"
    assert display_path(tmp_path, tmp_path) == "."
    monkeypatch.chdir(tmp_path)
    assert display_path("runs/x") == "runs/x"
    assert display_path(tmp_path / "runs") == "runs"
    outside = tmp_path.parent / "elsewhere"
    assert display_path(outside) == str(outside)  # outside the root: as given
    assert ABS.search(str(outside)) and not ABS.search("km/s³") and not ABS.search("runs/synth-v1/data")
