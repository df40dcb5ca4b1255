"""`imuhoi examples DIR` (issue 31 item 4): the example files the docs use ship as package data.

The written files must equal the package data (and, for the vendor exports, the tests' own
fixtures byte for byte), the importers must read each of them with the map written beside it,
and `convert bvh` must convert walk.bvh. The generic CSV is checked against the DOT fixture it was
rewritten from: both imports give the same sequence.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from imuhoi_jax import cli
from imuhoi_jax.io import data, sensors

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "imuhoi_jax" / "assets" / "example-files"
FIX = ROOT / "tests" / "fixtures"
# the exports of tests/fixtures/imu_exports, under the names of the conventions file (issue 31)
EXPORTS = {"xsens-dot-realtime": "xsens-dot-realtime", "xsens-dot-offline": "xsens-dot-offline",
           "xsens-mtw": "xsens-mtw-opensense"}  # fmt: skip
# shipped whole (5.9 s, the wearer moves: `imuhoi infer` reports implausible frames on it), where the
# fixture keeps its first 1.5 s
WHOLE = ("xsens-dot-realtime",)
SHARED = ROOT.parent / "shared"


def _tree(d: Path) -> dict:
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    d = tmp_path_factory.mktemp("ex") / "examples"
    assert cli.main(["examples", str(d)]) == 0
    return d


def test_written_files_are_the_package_data_and_the_fixtures(written, capsys):
    got = _tree(written)
    assert got == _tree(ASSETS)
    for dst, src in EXPORTS.items():  # the vendor exports: the fixtures' bytes, every file of each folder
        fix = {f"{dst}/{k}": v for k, v in _tree(FIX / "imu_exports" / src).items()}
        assert fix and {k for k in got if k.startswith(dst + "/")} - set(fix) == {f"{dst}/SENSORS.json"}
        for k, v in fix.items():  # the DOT real-time example is the whole recording the fixture starts
            assert got[k] == v or (dst in WHOLE and got[k].startswith(v) and len(got[k]) > len(v)), k
    for dst in WHOLE:  # the whole recording as the vendor's app wrote it (where ../shared is here)
        full = SHARED / "imu-exports" / EXPORTS[dst]
        if full.is_dir():
            assert {k: v for k, v in got.items() if k.startswith(dst + "/") and k.endswith(".csv")} == \
                {f"{dst}/{k}": v for k, v in _tree(full).items()}
    assert got["LICENSE-source-repo.txt"] == (FIX / "imu_exports" / "LICENSE-source-repo.txt").read_bytes()
    readme = got["README.md"].decode()
    assert "mocap.cs.cmu.edu. The database was created with funding from NSF EIA-0196217." in readme
    assert "SportKight" in readme and "OpenSense" in readme
    assert {"generic.csv", "walk.bvh", "README.md"} <= set(got)


def test_walk_bvh_is_the_cmu_cut_shortened(written):
    """Bytes unchanged apart from the cut: the header, Frame Time and the first N frame lines."""
    full = (FIX / "bvh" / "cmu_005_15_cut.bvh").read_text().splitlines()
    cut = (written / "walk.bvh").read_text().splitlines()
    i = full.index("Frames: 80")
    n = int(cut[i].split(":")[1])
    assert 0 < n < 80 and cut[:i] == full[:i] and cut[i + 1 :] == full[i + 1 : i + 2 + n]


def test_second_run_refuses_to_overwrite_and_overwrite_restores(written, capfd):
    (written / "walk.bvh").write_text("edited")
    rc = cli.main(["examples", str(written)])
    err = capfd.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "exists already" in err and "--overwrite" in err
    assert (written / "walk.bvh").read_text() == "edited"  # nothing written
    assert cli.main(["examples", str(written), "--overwrite"]) == 0
    out = capfd.readouterr().out
    assert (written / "walk.bvh").read_bytes() == (ASSETS / "walk.bvh").read_bytes()
    assert f"wrote {len(_tree(ASSETS))} example files" in out
    assert f"imuhoi convert bvh --root {written.as_posix()}/walk.bvh" in out  # the next commands name DIR


def test_a_file_in_place_of_the_folder_is_one_line(tmp_path, capfd):
    (tmp_path / "f").write_text("x")
    assert cli.main(["examples", str(tmp_path / "f")]) == 2
    err = capfd.readouterr().err.strip()
    assert "\n" not in err and "not a folder" in err


# (format, input, map, frames): 5.8 s of synced DOT at 60 Hz (a sensor with a 0.73 s gap); 2 s of offline DOT (align start); 2 s of MTw
IMPORTS = [("xsens-dot", "xsens-dot-realtime", "xsens-dot-realtime/SENSORS.json", 176),
           ("xsens-dot", "xsens-dot-offline", "xsens-dot-offline/SENSORS.json", 60),
           ("xsens-mt", "xsens-mtw", "xsens-mtw/SENSORS.json", 60),
           ("csv", "generic.csv", "generic-SENSORS.json", 44)]  # fmt: skip


@pytest.mark.parametrize("fmt,inp,smap,frames", IMPORTS, ids=[i[1] for i in IMPORTS])
def test_import_imu_reads_each_example(written, tmp_path, capfd, fmt, inp, smap, frames):
    out = tmp_path / "seq.npz"
    rc = cli.main(["import-imu", "--format", fmt, "--input", str(written / inp), "--map", str(written / smap),
                   "--out", str(out)])  # fmt: skip
    assert rc == 0, capfd.readouterr().err
    seq = data.load_sequence(out)
    assert seq.n_frames == frames and np.isfinite(seq.imu_ori).all() and np.isfinite(seq.imu_acc).all()
    assert set(json.loads((written / smap).read_text())) == set(sensors.SENSOR_SLOTS)


@pytest.mark.filterwarnings("ignore:one file feeds several slots")
def test_generic_csv_is_the_dot_fixture_rewritten(written):
    m = json.loads((written / "xsens-dot-realtime" / "SENSORS.json").read_text())
    dot, rd = sensors.import_imu("xsens-dot", FIX / "imu_exports" / "xsens-dot-realtime", m)  # the first 1.5 s
    gen, rg = sensors.import_imu("csv", written / "generic.csv", json.loads((written / "generic-SENSORS.json").read_text()))
    for f in ("imu_ori", "imu_acc", "obj_imu_ori", "obj_imu_acc"):
        np.testing.assert_allclose(getattr(gen, f), getattr(dot, f), atol=1e-6, err_msg=f)
    assert [r["held_ranges"] for r in rg["sensors"].values()] == [r["held_ranges"] for r in rd["sensors"].values()]


def test_convert_bvh_converts_walk_bvh(written, tmp_path, capfd):
    out = tmp_path / "walk_bvh"
    assert cli.main(["convert", "bvh", "--root", str(written / "walk.bvh"), "--out", str(out)]) == 0, capfd.readouterr().err
    man = data.load_manifest(out)
    seqs = [data.load_sequence(p) for p in sorted(out.glob("*.npz"))]
    n_src = int((written / "walk.bvh").read_text().split("Frames:")[1].split()[0])
    assert len(seqs) == 1 and man["fps"] == 30
    assert 0 < seqs[0].n_frames <= n_src // 2  # 60 fps -> 30 fps (a cut bind-pose frame may shorten it)
