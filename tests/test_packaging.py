"""Installed the way Python users install (issue 24): shipped weights as package data, ``--weights
NAME``, ``imuhoi weights``, ``imuhoi --version``, the persistent compilation cache.

The wheel itself (built, installed into a fresh virtual environment outside the checkout, and run
there) is checked by CI (``.ci/run``), not here: it takes minutes.
"""

from __future__ import annotations

import importlib.metadata
import importlib.resources
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import jax
import numpy as np
import pytest

from imuhoi_jax import cli, jitcache
from imuhoi_jax.motion import dataset
from imuhoi_jax.model import inputs, pipeline as model
from imuhoi_jax.io import shipped
from imuhoi_jax.io.checkpoint import CheckpointError, load_weights

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(hand_vel_hidden=8, hand_vel_layers=1, obj_vel_hidden=8, obj_vel_layers=1, contact_hidden=8,
            global_hidden=8, poser_hidden=8, poser_layers=1, foot_hidden=8, foot_layers=1, trunk_hidden=8,
            trunk_layers=1, fk_hidden=8, fk_layers=1, gate_hidden=8)  # fmt: skip


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_every_package_folder_is_listed_in_pyproject():
    """The package list is explicit (for the weights mapping): a new subpackage must be added."""
    listed = set(_pyproject()["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "imuhoi_jax").rglob("__init__.py")
             if "__pycache__" not in p.parts}  # fmt: skip
    assert found - listed == set()
    assert _pyproject()["tool"]["setuptools"]["package-dir"] == {"imuhoi_jax._weights": "weights"}


def test_package_data_globs_take_every_example_file():
    """`imuhoi examples` reads imuhoi_jax/assets/example-files from the installed package: the
    package-data globs must match every file there (a deeper folder would be left out of the wheel)."""
    assets = ROOT / "imuhoi_jax" / "assets"
    globs = _pyproject()["tool"]["setuptools"]["package-data"]["imuhoi_jax.assets"]
    matched = {p for g in globs for p in assets.glob(g) if p.is_file()}
    files = {p for p in (assets / "example-files").rglob("*") if p.is_file() and "__pycache__" not in p.parts}
    assert len(files) >= 10 and files - matched == set()


def test_license_is_an_spdx_string_with_license_files():
    p = _pyproject()
    assert p["project"]["license"] == "MIT"
    assert "LICENSE" in p["project"]["license-files"]
    assert any(req.startswith("setuptools>=") and int(req.split(">=")[1].split(".")[0]) >= 77
               for req in p["build-system"]["requires"])  # fmt: skip
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")


def test_shipped_weights_resolve_through_importlib_resources():
    """In this (editable) install, imuhoi_jax._weights is the checkout's weights/ folder; shipped.root()
    finds it without importing the package (no __pycache__/ among the weights folders)."""
    assert shipped.root().resolve() == (ROOT / "weights").resolve()
    assert not (ROOT / "weights" / "__pycache__").exists()
    dont_write = sys.dont_write_bytecode
    sys.dont_write_bytecode = True
    try:
        res = Path(os.fspath(importlib.resources.files(shipped.PACKAGE)))
    finally:
        sys.dont_write_bytecode = dont_write
    assert shipped.root().resolve() == res.resolve()
    on_disk = sorted(p.name for p in (ROOT / "weights").iterdir() if (p / "config.json").is_file())
    assert shipped.names() == on_disk and {"imuhoi-synth-v1", "imuhoi-v2-real"} <= set(on_disk)
    assert shipped.newest() == on_disk[-1]
    for name in on_disk:
        assert shipped.resolve(name).resolve() == (ROOT / "weights" / name).resolve()
        # DESIGN 12: every weights folder has its LICENSE and a CREDITS.md naming its training data
        assert (res / name / "LICENSE").is_file() and (res / name / "CREDITS.md").is_file()
        assert "Training data:" in (res / name / "CREDITS.md").read_text()
    assert "mocap.cs.cmu.edu" in (res / "imuhoi-v2-real" / "CREDITS.md").read_text()


def test_resolve_prefers_an_existing_folder_and_names_the_shipped_on_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "imuhoi-v2-real").mkdir()  # a folder of that name in the working directory wins
    assert shipped.resolve("imuhoi-v2-real") == Path("imuhoi-v2-real")
    with pytest.raises(CheckpointError) as e:
        shipped.resolve("imuhoi-v9")
    msg = str(e.value)
    assert "imuhoi-v9" in msg and all(n in msg for n in shipped.names()) and "\n" not in msg


def test_load_weights_takes_a_shipped_name():
    params, cfg = load_weights("imuhoi-synth-v1")
    params2, cfg2 = load_weights(ROOT / "weights" / "imuhoi-synth-v1")
    assert cfg == cfg2
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(params2)))


def test_cli_unknown_weights_name_is_one_line_listing_the_shipped(tmp_path, capfd):
    from imuhoi_jax.io import data

    data.save_sequence(dataset.make_sequence(0, 1.0), tmp_path / "x.npz")
    rc = cli.main(["infer", "--weights", "no-such-weights", "--input", str(tmp_path / "x.npz"),
                   "--out", str(tmp_path / "p.npz")])  # fmt: skip
    err = capfd.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "no-such-weights" in err
    assert all(n in err for n in shipped.names()), err


def test_version_is_the_installed_distribution_version(capsys):
    """Three sources agree with ``imuhoi --version``: the version written in the package's source
    (read as text, the attribute pyproject.toml names), the module's ``__version__`` and the
    installed distribution's metadata (stale after a version bump without a reinstall)."""
    import re

    from packaging.version import Version

    import imuhoi_jax

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" in meta["project"]["dynamic"]
    assert meta["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "imuhoi_jax.__version__"}
    text = (ROOT / "imuhoi_jax" / "__init__.py").read_text()
    (written,) = re.findall(r'^__version__ = "([^"]+)"$', text, re.M)
    assert str(Version(written)) == written  # PEP 440, normalised
    assert imuhoi_jax.__version__ == written
    assert importlib.metadata.version("imuhoi-jax") == written
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"imuhoi {written}"


def _fake_root(tmp_path, monkeypatch):
    """A shipped-weights folder with a CC BY-NC licensed entry and one without any license file."""
    r = tmp_path / "shipped"
    nc = r / "imuhoi-v3-nc"
    nc.mkdir(parents=True)
    (nc / "config.json").write_text("{}")
    (nc / "LICENSE").write_text("Attribution-NonCommercial 4.0 International\n\n...")
    (nc / "CREDITS.md").write_text("# v3\n\nTraining data: Bandai-Namco-Research-Motiondataset\n(CC BY-NC 4.0).\n\nmore\n")
    m = {"n_sequences": 3, "n_frames": 90, "protocols": {"with_root": {"fusion": {"obj_err_cm": 12.345}}}}
    (nc / "metrics.json").write_text(json.dumps(m))
    bare = r / "imuhoi-a0"
    bare.mkdir()
    (bare / "config.json").write_text("{}")
    monkeypatch.setattr(shipped, "root", lambda: r)
    return r


def test_weights_command_reads_licenses_and_figures_from_disk(tmp_path, monkeypatch, capsys):
    _fake_root(tmp_path, monkeypatch)
    assert cli.main(["weights"]) == 0
    out = capsys.readouterr().out
    assert "imuhoi-v3-nc  (default)" in out  # sorts last and no free weights beside it: the newest
    assert "license:        CC-BY-NC-4.0" in out and "license:        unknown" in out
    assert "Bandai-Namco-Research-Motiondataset (CC BY-NC 4.0)." in out and "more" not in out
    assert "Obj Err 12.35 cm" in out
    assert cli.main(["weights", "--json"]) == 0
    j = json.loads(capsys.readouterr().out)
    assert j["newest"] == "imuhoi-v3-nc" and [w["name"] for w in j["weights"]] == ["imuhoi-a0", "imuhoi-v3-nc"]
    assert j["default"] == "imuhoi-v3-nc"
    assert shipped.license_line(tmp_path / "shipped" / "imuhoi-v3-nc").startswith("weights imuhoi-v3-nc: license CC-BY-NC-4.0")


def test_default_is_the_newest_freely_usable_and_nc_weights_announce_their_license(tmp_path, monkeypatch, capsys):
    r = _fake_root(tmp_path, monkeypatch)
    mit = r / "imuhoi-v2-mit"
    mit.mkdir()
    (mit / "config.json").write_text("{}")
    (mit / "LICENSE").write_text("MIT License\n\nCopyright ...")
    assert shipped.newest() == "imuhoi-v3-nc" and shipped.default() == "imuhoi-v2-mit"
    assert cli.main(["weights"]) == 0
    assert "imuhoi-v2-mit  (default)" in capsys.readouterr().out
    shipped.announce_license(r / "imuhoi-v3-nc")
    assert "license CC-BY-NC-4.0" in capsys.readouterr().err
    shipped.announce_license(mit)
    shipped.announce_license(r / "imuhoi-a0")  # no LICENSE: a training run's folder, nothing to say
    assert capsys.readouterr().err == ""


def test_weights_command_on_the_shipped_folders(capsys):
    assert cli.main(["weights"]) == 0
    out = capsys.readouterr().out
    expected = {"MIT License": "MIT", "Attribution-NonCommercial 4.0 International": "CC-BY-NC-4.0"}
    licenses = []
    for name in shipped.names():
        first = (ROOT / "weights" / name / "LICENSE").read_text().splitlines()[0]
        assert first in expected and f"{name}" in out
        licenses.append(expected[first])
        m = json.loads((ROOT / "weights" / name / "metrics.json").read_text())
        assert f"Obj Err {m['protocols']['with_root']['fusion']['obj_err_cm']:.2f} cm" in out
        if "Bandai" in (ROOT / "weights" / name / "CREDITS.md").read_text():  # trained on CC BY-NC motion
            assert expected[first] == "CC-BY-NC-4.0", name
    for lic in set(licenses):
        assert out.count(f"license:        {lic}") == licenses.count(lic)


def test_default_cache_dir_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    d = jitcache.default_dir()
    assert d.parent == tmp_path / "imuhoi-jax" / "jax-cache"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert jitcache.default_dir().parent == Path.home() / ".cache" / "imuhoi-jax" / "jax-cache"
    for v, off in (("1", True), ("yes", True), ("0", False), ("", False)):
        monkeypatch.setenv(jitcache.ENV_OFF, v)
        assert jitcache.disabled_by_env() is off


def test_demo_predictions_padded_to_one_length_equal_the_unpadded_run():
    """The demo runs both animated sequences through one program, inputs padded to one length:
    the model is causal, so frame t of the padded run equals the plain run."""
    from imuhoi_jax.commands.demo import _predict

    cfg = model.ModelConfig(**TINY)
    params = model.init_params(jax.random.PRNGKey(0), cfg)
    seq = dataset.make_sequence(0, 2.0)
    init = inputs.init_from_ground_truth(seq)
    run = jax.jit(model.run, static_argnums=1)
    plain = run(params, cfg, inputs.prepare_inputs(seq, cfg, init), init).to_numpy()
    padded = _predict(run, params, cfg, seq, seq.n_frames + 37)
    assert set(plain) == set(padded)
    for k in plain:
        np.testing.assert_allclose(padded[k], plain[k], rtol=1e-5, atol=1e-5, err_msg=k)


def _infer(tmp_path, seq_path, out, cache_home, extra_env=None):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_COMPILATION_CACHE", "JAX_PERSISTENT_CACHE"))}
    env.update(JAX_PLATFORMS="cpu", XDG_CACHE_HOME=str(cache_home), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
               PYTHONPATH=str(ROOT))  # fmt: skip
    env.pop(jitcache.ENV_OFF, None)
    env.pop("PYTHONWARNINGS", None)  # tests/conftest.py hides jax's cache-read warnings; this test reads them
    env.update(extra_env or {})
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps(TINY))
    r = subprocess.run([sys.executable, "-m", "imuhoi_jax.cli", "infer", "--config", str(cfg), "--input", str(seq_path),
                        "--out", str(out)], env=env, capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr
    return r.stderr, dict(np.load(out))


def test_corrupt_and_foreign_cache_entries_never_break_a_run(tmp_path):
    """`imuhoi infer` with the default cache (a fresh XDG_CACHE_HOME): a run fills it; garbage files,
    a truncated entry and an entry overwritten with random bytes: the next run still succeeds, with
    the same numbers as a run without any cache, and the broken entries are replaced."""
    seq = dataset.make_sequence(1, 2.0)
    from imuhoi_jax.io import data

    sp = tmp_path / "seq.npz"
    data.save_sequence(seq, sp)
    home = tmp_path / "cache"
    _, first = _infer(tmp_path, sp, tmp_path / "p1.npz", home)
    cdirs = list((home / "imuhoi-jax" / "jax-cache").iterdir())
    assert len(cdirs) == 1
    entries = sorted(p for p in cdirs[0].iterdir() if p.is_file() and not p.name.endswith("-atime"))
    assert len(entries) >= 2, entries
    entries[0].write_bytes(entries[0].read_bytes()[: len(entries[0].read_bytes()) // 2])  # truncated
    entries[1].write_bytes(np.random.default_rng(0).bytes(entries[1].stat().st_size))  # garbage, same size
    (cdirs[0] / "jit_run-0000deadbeef").write_bytes(b"not an executable")  # foreign files
    (cdirs[0] / "notes.txt").write_text("hello")
    broken = {p: p.read_bytes() for p in entries[:2]}
    err, second = _infer(tmp_path, sp, tmp_path / "p2.npz", home)
    _, none = _infer(tmp_path, sp, tmp_path / "p3.npz", tmp_path / "unused", {jitcache.ENV_OFF: "1"})
    assert not (tmp_path / "unused").exists()  # off means nothing written
    assert "Error reading persistent compilation cache entry" in err
    for k in none:
        np.testing.assert_array_equal(second[k], none[k], err_msg=k)
        np.testing.assert_array_equal(first[k], none[k], err_msg=k)
    assert all(p.read_bytes() != b for p, b in broken.items())  # recompiled and written afresh
