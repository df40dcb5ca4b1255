"""Schema-1 sequence files: round trip, strict validation (one test per kind of bad file), manifests."""

import json
import os

import jax
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imuhoi_jax.io import data

T = 20


def _rots(n, seed):
    return Rotation.random(n, random_state=seed).as_matrix().astype(np.float32)


def _arrays(T=T, seed=0, gt=True):
    rng = np.random.default_rng(seed)
    d = {
        "schema": np.int64(1),
        "fps": np.float64(30.0),
        "imu_acc": rng.standard_normal((T, 6, 3)).astype(np.float32),
        "imu_ori": _rots(T * 6, seed).reshape(T, 6, 3, 3),
        "obj_imu_acc": rng.standard_normal((T, 3)).astype(np.float32),
        "obj_imu_ori": _rots(T, seed + 1),
        "name": "seq_a", "dataset": "unit", "object": "box", "subject": "s1", "activity": "carry",
    }
    if gt:
        d.update(
            pose=_rots(T * 24, seed + 2).reshape(T, 24, 3, 3),
            root=rng.standard_normal((T, 3)).astype(np.float32),
            joints=rng.standard_normal((T, 24, 3)).astype(np.float32),
            offsets=rng.standard_normal((24, 3)).astype(np.float32),
            obj_pos=rng.standard_normal((T, 3)).astype(np.float32),
            obj_rot=_rots(T, seed + 3),
            contact=rng.random((T, 2)) < 0.5,
            foot_contact=rng.random((T, 2)) < 0.5,
            obj_moving=rng.random(T) < 0.5,
            obj_ref_offset=np.array([0.0, 0.1, 0.0], np.float32),
        )
    return d


def _write(tmp_path, d, name="seq.npz"):
    p = tmp_path / name
    np.savez(p, **d)
    return p


def test_round_trip_exact(tmp_path):
    d = _arrays()
    seq = data.sequence_from_arrays(d)
    p = tmp_path / "a.npz"
    data.save_sequence(seq, p)
    assert [f for f in os.listdir(tmp_path)] == ["a.npz"]  # atomic write leaves no temp file
    back = data.load_sequence(p)
    for k in data.ARRAY_KEYS:
        a, b = np.asarray(d[k]), getattr(back, k)
        assert b.dtype == (np.bool_ if a.dtype == np.bool_ else np.float32), k
        assert a.tobytes() == b.tobytes(), k
    assert back.fps == 30.0 and back.metadata() == {k: d[k] for k in data.META_KEYS}
    raw = np.load(p)
    assert int(raw["schema"]) == 1 and raw["schema"].shape == ()
    assert back.n_frames == T and back.has_ground_truth
    # same content -> byte-identical file
    data.save_sequence(back, tmp_path / "b.npz")
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()


def test_imu_only_and_castable_dtypes(tmp_path):
    d = _arrays(gt=False)
    d["imu_acc"] = d["imu_acc"].astype(np.float64)
    d["schema"] = np.int32(1)
    p = _write(tmp_path, d)
    seq = data.load_sequence(p)
    assert seq.pose is None and not seq.has_ground_truth and seq.imu_acc.dtype == np.float32
    d2 = _arrays()
    d2["contact"] = d2["contact"].astype(np.int8)  # 0/1 integers cast to bool
    d2["root"] = np.zeros((T, 3), np.int64)
    seq2 = data.load_sequence(_write(tmp_path, d2, "b.npz"))
    assert seq2.contact.dtype == np.bool_ and np.array_equal(seq2.contact, d2["contact"] == 1)
    assert seq2.root.dtype == np.float32


def test_sequence_is_an_immutable_pytree():
    seq = data.sequence_from_arrays(_arrays())
    leaves = jax.tree_util.tree_leaves(seq)
    assert len(leaves) == len(data.ARRAY_KEYS)  # metadata and fps are static
    seq_ho = data.sequence_from_arrays(_arrays(gt=False))
    assert len(jax.tree_util.tree_leaves(seq_ho)) == 4
    doubled = jax.tree_util.tree_map(lambda x: x, seq)
    assert doubled.name == "seq_a" and doubled.fps == 30.0
    with pytest.raises(Exception):
        seq.name = "other"
    part = seq.slice(5, 12)
    assert part.n_frames == 7 and np.array_equal(part.pose, seq.pose[5:12])
    assert np.array_equal(part.offsets, seq.offsets)


BAD_CASES = {
    "wrong_shape": (lambda d: d.update(imu_acc=np.zeros((T, 5, 3), np.float32)),
                    ["'imu_acc'", "(20, 5, 3)", "(T, 6, 3)"]),
    "wrong_ndim": (lambda d: d.update(offsets=np.zeros((24,), np.float32)), ["'offsets'", "(24,)", "(24, 3)"]),
    "nan": (lambda d: d["obj_pos"].__setitem__((3, 1), np.nan), ["'obj_pos'", "NaN", "(3, 1)"]),
    "inf_imu": (lambda d: d["imu_acc"].__setitem__((0, 0, 0), np.inf), ["'imu_acc'", "non-finite"]),
    "not_orthonormal": (lambda d: d["imu_ori"].__setitem__((4, 2), d["imu_ori"][4, 2] * 1.01),
                        ["'imu_ori'", "(4, 2)", "RᵀR - I"]),
    "reflection": (lambda d: d["obj_rot"].__setitem__(7, -d["obj_rot"][7]), ["'obj_rot'", "(7,)", "det"]),
    "missing_required": (lambda d: d.pop("obj_imu_ori"), ["'obj_imu_ori'", "missing", "(T, 3, 3)"]),
    "missing_schema": (lambda d: d.pop("schema"), ["'schema'", "missing"]),
    "unknown_schema": (lambda d: d.update(schema=np.int64(2)), ["'schema'", "2", "expected 1"]),
    "inconsistent_T": (lambda d: d.update(pose=d["pose"][:-1]), ["'pose'", "(19, 24, 3, 3)", "T=20", "'imu_acc'"]),
    "string_dtype": (lambda d: d.update(root=np.array([["a"] * 3] * T)), ["'root'", "dtype", "float32"]),
    "bad_bool": (lambda d: d.update(contact=np.full((T, 2), 2)), ["'contact'", "bool"]),
    "bad_fps": (lambda d: d.update(fps=np.float64(-1)), ["'fps'", "positive"]),
    "metadata_not_str": (lambda d: d.update(name=np.arange(3)), ["'name'", "string"]),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_file_raises_naming_file_and_key(tmp_path, case):
    d = _arrays()
    mutate, needles = BAD_CASES[case]
    mutate(d)
    p = _write(tmp_path, d, f"{case}.npz")
    with pytest.raises(ValueError) as ei:
        data.load_sequence(p)
    msg = str(ei.value)
    assert msg.startswith(str(p)), msg
    for n in needles:
        assert n in msg, (n, msg)


def test_allow_nan_keeps_imu_nans_only(tmp_path):
    d = _arrays()
    d["imu_acc"][3, 2] = np.nan
    d["imu_ori"][5, 1] = np.nan
    p = _write(tmp_path, d)
    with pytest.raises(ValueError, match="'imu_acc'.*NaN"):
        data.load_sequence(p)
    seq = data.load_sequence(p, allow_nan=True)
    assert np.isnan(seq.imu_acc[3, 2]).all() and np.isnan(seq.imu_ori[5, 1]).all()
    assert np.isfinite(seq.imu_acc[4]).all()
    d["root"][0, 0] = np.nan  # ground truth must stay finite
    with pytest.raises(ValueError, match="'root'"):
        data.load_sequence(_write(tmp_path, d, "b.npz"), allow_nan=True)
    d = _arrays()
    d["imu_acc"][0, 0, 0] = np.inf  # Inf is never a dropped sample
    with pytest.raises(ValueError, match="'imu_acc'"):
        data.load_sequence(_write(tmp_path, d, "c.npz"), allow_nan=True)
    d = _arrays()
    d["imu_ori"][2, 0] *= 2  # a non-NaN bad rotation is still caught next to NaN samples
    d["imu_ori"][3, 0] = np.nan
    with pytest.raises(ValueError, match=r"'imu_ori'.*\(2, 0\)"):
        data.load_sequence(_write(tmp_path, d, "d.npz"), allow_nan=True)


def test_not_an_npz_and_unknown_keys(tmp_path):
    p = tmp_path / "junk.npz"
    p.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="junk.npz"):
        data.load_sequence(p)
    with pytest.raises(FileNotFoundError):
        data.load_sequence(tmp_path / "missing.npz")
    d = _arrays()
    d["extra_thing"] = np.zeros(3)
    with pytest.warns(UserWarning, match="extra_thing"):
        data.load_sequence(_write(tmp_path, d, "x.npz"))


def test_validate_and_save_reject_bad_sequences(tmp_path):
    seq = data.sequence_from_arrays(_arrays())
    bad = seq.replace(obj_imu_acc=np.zeros((T, 4), np.float32), name="mine")
    with pytest.raises(ValueError, match="sequence 'mine': key 'obj_imu_acc' has shape"):
        data.validate_sequence(bad)
    with pytest.raises(ValueError, match="out.npz: key 'obj_imu_acc'"):
        data.save_sequence(bad, tmp_path / "out.npz")
    assert not os.listdir(tmp_path)
    ok = data.validate_sequence(seq.replace(root=seq.root.astype(np.float64)))
    assert ok.root.dtype == np.float32


def _dataset(tmp_path):
    names = {"train": ["train_0000", "train_0001"], "val": ["val_0000"], "test": ["test_0000"], "long": []}
    for i, n in enumerate(sum(names.values(), [])):
        data.save_sequence(data.sequence_from_arrays({**_arrays(seed=i), "name": n}), tmp_path / f"{n}.npz")
    m = {"schema": 1, "name": "unit", "source": "test", "created_by": "test_data", "fps": 30.0,
         "splits": names, "sha256": data.dataset_hash(tmp_path, sum(names.values(), []))}
    return m


def test_manifest_validation(tmp_path):
    m = _dataset(tmp_path)
    data.write_manifest(tmp_path, m)
    back = data.load_manifest(tmp_path, verify_hash=True)
    assert back["splits"] == m["splits"]
    assert [p.name for p in data.list_sequences(tmp_path)] == sorted(f"{n}.npz" for n in data.manifest_names(m))

    def broken(mut, match):
        mm = json.loads(json.dumps(m))
        mut(mm)
        (tmp_path / "manifest.json").write_text(json.dumps(mm))
        with pytest.raises(ValueError, match=match):
            data.load_manifest(tmp_path, verify_hash=True)

    broken(lambda mm: mm.pop("fps"), "'fps'")
    broken(lambda mm: mm["splits"].pop("val"), "'val'")
    broken(lambda mm: mm["splits"]["test"].append("train_0000"), "train_0000.*disjoint")
    broken(lambda mm: mm["splits"]["val"].append("val_0009"), "val_0009.npz")
    broken(lambda mm: mm.update(sha256="0" * 64), "sha256")
    # the dashed spelling of DESIGN section 2 is accepted
    mm = json.loads(json.dumps(m))
    mm["created-by"] = mm.pop("created_by")
    (tmp_path / "manifest.json").write_text(json.dumps(mm))
    assert data.load_manifest(tmp_path)["created_by"] == "test_data"
    # a changed file changes the hash
    (tmp_path / "manifest.json").write_text(json.dumps(m))
    data.save_sequence(data.sequence_from_arrays(_arrays(seed=9)), tmp_path / "val_0000.npz")
    with pytest.raises(ValueError, match="hash to"):
        data.load_manifest(tmp_path, verify_hash=True)


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600)])
def test_outputs_get_the_mode_a_plain_open_gives(tmp_path, umask, mode):
    """Sequences and manifests are written through a temporary file, as readable as any other
    output under the user's umask (a converted dataset on a shared server: 0644 under 0022)."""
    old = os.umask(umask)
    try:
        data.save_sequence(data.sequence_from_arrays(_arrays(seed=1)), tmp_path / "a.npz")
        probe = tmp_path / "probe.txt"
        probe.write_text("x")  # what a plain open gives under this umask
        m = _dataset(tmp_path / "set")
        data.write_manifest(tmp_path / "set", m)
    finally:
        os.umask(old)
    for p in (tmp_path / "a.npz", probe, tmp_path / "set" / "manifest.json"):
        assert p.stat().st_mode & 0o777 == mode, p.name
