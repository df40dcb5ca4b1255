"""Property tests (hypothesis) of the schema-1 loader: damaged or wrong input is a clean
``ValueError`` naming the file (and the key), never another exception and never a silent
acceptance (issue 16).

The reference is a small valid sequence (T = 5) and its file; each property derives bad input
from it: truncated or corrupted file bytes, a key with another dtype or shape, NaN / Inf or
huge values, and damaged manifests. Example counts are small (the suite runs on 2 cores).
"""

from __future__ import annotations

import itertools
import json
import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from imuhoi_jax.io import data  # noqa: E402

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
T = 5
_DIR = Path(tempfile.mkdtemp(prefix="imuhoi_props_"))
_counter = itertools.count()


def _rot(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2).astype(np.float32)


def _valid_arrays() -> dict:
    rng = np.random.default_rng(0)
    return {
        "schema": np.int64(1), "fps": np.float64(30.0),
        "imu_acc": rng.normal(size=(T, 6, 3)).astype(np.float32), "imu_ori": _rot(rng, T * 6).reshape(T, 6, 3, 3),
        "obj_imu_acc": rng.normal(size=(T, 3)).astype(np.float32), "obj_imu_ori": _rot(rng, T),
        "pose": _rot(rng, T * 24).reshape(T, 24, 3, 3), "root": rng.normal(size=(T, 3)).astype(np.float32),
        "joints": rng.normal(size=(T, 24, 3)).astype(np.float32),
        "offsets": (0.1 * rng.normal(size=(24, 3))).astype(np.float32),
        "obj_pos": rng.normal(size=(T, 3)).astype(np.float32), "obj_rot": _rot(rng, T),
        "contact": rng.random((T, 2)) < 0.5, "foot_contact": rng.random((T, 2)) < 0.5,
        "obj_moving": rng.random(T) < 0.5, "obj_ref_offset": np.float32([0.01, 0.02, 0.0]),
        "name": np.str_("p"), "dataset": np.str_("props"), "object": np.str_("box"),
        "subject": np.str_("s"), "activity": np.str_("walk"),
    }  # fmt: skip


VALID = _valid_arrays()
FLOAT_KEYS = [k for k, (_, kind) in data.ARRAY_KEYS.items() if kind != "bool"]
BOOL_KEYS = [k for k, (_, kind) in data.ARRAY_KEYS.items() if kind == "bool"]


@pytest.fixture(scope="module", autouse=True)
def _cleanup():
    yield
    shutil.rmtree(_DIR, ignore_errors=True)


def _new_path(suffix=".npz") -> Path:
    return _DIR / f"f{next(_counter)}{suffix}"


def _write(arrays) -> Path:
    p = _new_path()
    data.write_npz(p, arrays)
    return p


VALID_BYTES = _write(VALID).read_bytes()


def _expect_clean_error(fn, *names):
    """fn() raises ValueError whose message names every string in ``names``."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unknown-key warnings of corrupted names
        with pytest.raises(ValueError) as ei:
            fn()
    for n in names:
        assert n in str(ei.value), (n, str(ei.value))
    return str(ei.value)


def test_reference_loads():
    seq = data.load_sequence(_write(VALID))
    for k in data.ARRAY_KEYS:
        np.testing.assert_array_equal(getattr(seq, k), VALID[k])


@SETTINGS
@given(cut=st.integers(0, len(VALID_BYTES) - 1))
def test_truncated_file_is_a_clean_error(cut):
    p = _new_path()
    p.write_bytes(VALID_BYTES[:cut])
    _expect_clean_error(lambda: data.load_sequence(p), str(p))


@SETTINGS
@given(pos=st.integers(0, len(VALID_BYTES) - 1), xor=st.integers(1, 255))
def test_corrupted_byte_is_an_error_or_the_same_sequence(pos, xor):
    """One flipped byte: a clean error, or (a byte zip / npy never read, e.g. a header timestamp)
    exactly the reference sequence; never different data."""
    b = bytearray(VALID_BYTES)
    b[pos] ^= xor
    p = _new_path()
    p.write_bytes(bytes(b))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            seq = data.load_sequence(p)
    except ValueError as e:
        assert str(p) in str(e)
        return
    for k in data.ARRAY_KEYS:
        np.testing.assert_array_equal(getattr(seq, k), VALID[k])
    assert seq.fps == 30.0 and seq.metadata() == {k: str(VALID[k]) for k in data.META_KEYS}


DTYPES = st.sampled_from(["float64", "float16", "int8", "int32", "int64", "uint8", "bool", "complex64", "U3"])


@SETTINGS
@given(key=st.sampled_from(FLOAT_KEYS + BOOL_KEYS), dtype=DTYPES)
def test_other_dtypes_are_cast_exactly_or_rejected(key, dtype):
    kind = data.ARRAY_KEYS[key][1]
    orig = VALID[key]
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bad = orig.astype(dtype)
    arrays = {**VALID, key: bad}
    p = _write(arrays)
    castable = (dtype[0] in "fiu" and kind != "bool") or (
        kind == "bool" and (dtype == "bool" or (dtype[0] in "fiu" and np.all((bad == 0) | (bad == 1)))))
    if not castable:
        _expect_clean_error(lambda: data.load_sequence(p), str(p), f"'{key}'")
        return
    try:
        seq = data.load_sequence(p)
    except ValueError as e:  # a cast that changes values may break a rotation / finiteness
        assert str(p) in str(e) and f"'{key}'" in str(e)
        assert kind == "rot" or not np.all(np.isfinite(bad.astype(np.float64)))
        return
    want = bad.astype(np.bool_ if kind == "bool" else np.float32)
    np.testing.assert_array_equal(getattr(seq, key), want)


@st.composite
def _bad_shape(draw):
    key = draw(st.sampled_from(list(data.ARRAY_KEYS)))
    shape = list(VALID[key].shape)
    op = draw(st.sampled_from(["drop", "add", "change"]))
    if op == "drop":
        shape.pop(draw(st.integers(0, len(shape) - 1)))
    elif op == "add":
        shape.insert(draw(st.integers(0, len(shape))), draw(st.integers(1, 3)))
    else:
        i = draw(st.integers(0, len(shape) - 1))
        shape[i] = draw(st.integers(0, 30).filter(lambda n: n != shape[i]))
    return key, tuple(shape)


@SETTINGS
@given(case=_bad_shape())
def test_wrong_shapes_are_rejected(case):
    key, shape = case
    kind = data.ARRAY_KEYS[key][1]
    rng = np.random.default_rng(1)
    if kind == "bool":
        a = rng.random(shape) < 0.5
    elif kind == "rot" and len(shape) >= 2 and shape[-2:] == (3, 3):
        a = _rot(rng, int(np.prod(shape[:-2]))).reshape(shape)  # still rotations: only the shape is wrong
    else:
        a = rng.normal(size=shape).astype(np.float32)
    p = _write({**VALID, key: a})
    msg = _expect_clean_error(lambda: data.load_sequence(p), str(p))
    assert "key '" in msg and ("shape" in msg or "0 frames" in msg)


@SETTINGS
@given(key=st.sampled_from(FLOAT_KEYS), value=st.sampled_from([np.nan, np.inf, -np.inf]),
       index=st.integers(0, 10**6), allow_nan=st.booleans())
def test_nan_inf_rejected_except_nan_in_imus_with_allow_nan(key, value, index, allow_nan):
    a = VALID[key].astype(np.float32).copy()
    flat = a.reshape(-1)
    flat[index % flat.size] = value
    p = _write({**VALID, key: a})
    if allow_nan and np.isnan(value) and key in data.IMU_KEYS:
        seq = data.load_sequence(p, allow_nan=True)
        got = getattr(seq, key).reshape(-1)
        assert np.isnan(got[index % flat.size]) and np.isnan(got).sum() == 1
        return
    _expect_clean_error(lambda: data.load_sequence(p, allow_nan=allow_nan), str(p), f"'{key}'", "non-finite")


@SETTINGS
@given(key=st.sampled_from(sorted(data.MAX_ABS)), mag=st.floats(1.01, 1e38), sign=st.sampled_from([1.0, -1.0]),
       index=st.integers(0, 10**6), f64=st.booleans())
def test_huge_values_are_rejected(key, mag, sign, index, f64):
    """Finite values past the plausible range (in float64: past float32's too) are an error."""
    a = VALID[key].astype(np.float64 if f64 else np.float32).copy()
    flat = a.reshape(-1)
    with np.errstate(over="ignore"):  # float32: may round to Inf, which is rejected too
        flat[index % flat.size] = sign * mag * data.MAX_ABS[key] * (1e3 if f64 else 1.0)
    p = _write({**VALID, key: a})
    _expect_clean_error(lambda: data.load_sequence(p), str(p), f"'{key}'")


@SETTINGS
@given(fps=st.one_of(st.floats(allow_nan=True, allow_infinity=True).filter(lambda x: not 0 < x <= data.MAX_FPS),
                     st.sampled_from([True, "30", [30.0], 1j])))
def test_bad_fps_rejected(fps):
    _expect_clean_error(lambda: data.sequence_from_arrays({**VALID, "fps": fps}, source="src.npz"), "src.npz", "'fps'")


@SETTINGS
@given(key=st.sampled_from(FLOAT_KEYS + BOOL_KEYS), value=st.sampled_from([None, "text", object(), [[1, "a"]], {"a": 1}]))
def test_in_memory_junk_rejected(key, value):
    arrays = {**VALID, key: value}
    if value is None and key not in data.REQUIRED_KEYS:  # None = absent, for optional keys
        assert getattr(data.sequence_from_arrays(arrays), key) is None
        return
    _expect_clean_error(lambda: data.sequence_from_arrays(arrays, source="mem"), "mem", f"'{key}'")


# ------------------------------------------------------------------------------------- manifest
def _dataset_dir():
    d = _new_path(suffix="")
    d.mkdir()
    for n in ("a", "b", "c"):
        data.write_npz(d / f"{n}.npz", VALID)
    return d


MANIFEST = {"name": "props", "source": "test", "created_by": "test", "fps": 30.0,
            "splits": {"train": ["a"], "val": ["b"], "test": ["c"]}}


@st.composite
def _bad_manifest(draw):
    m = json.loads(json.dumps(MANIFEST))
    field = draw(st.sampled_from(["name", "source", "created_by", "fps", "splits", "split_list", "overlap",
                                  "missing_file", "drop"]))  # fmt: skip
    junk = draw(st.sampled_from([None, 0, True, -1.0, "x", [], {}, [1], float("inf"), float("nan")]))
    if field in ("name", "source", "created_by"):
        if isinstance(junk, str):
            junk = 3
        m[field] = junk
    elif field == "fps":
        m["fps"] = junk if not (isinstance(junk, (int, float)) and not isinstance(junk, bool) and 0 < junk <= 1e4) else -1
    elif field == "splits":
        m["splits"] = junk if not isinstance(junk, dict) else {"train": ["a"]}
    elif field == "split_list":
        m["splits"]["val"] = junk if not (isinstance(junk, list) and all(isinstance(x, str) for x in junk)) else [1]
    elif field == "overlap":
        m["splits"]["test"] = ["c", "a"]
    elif field == "missing_file":
        m["splits"]["test"] = ["c", "zz"]
    else:
        del m[draw(st.sampled_from(["name", "source", "created_by", "fps", "splits"]))]
    return m


@SETTINGS
@given(m=_bad_manifest())
def test_bad_manifest_is_a_clean_error(m):
    d = _dataset_dir()
    (d / data.MANIFEST).write_text(json.dumps(m))
    _expect_clean_error(lambda: data.load_manifest(d), str(d / data.MANIFEST))


@settings(max_examples=25, deadline=None)
@given(cut_frac=st.floats(0.0, 0.999))
def test_truncated_manifest_is_a_clean_error(cut_frac):
    d = _dataset_dir()
    raw = json.dumps(MANIFEST, ensure_ascii=False).replace("props", "pröps").encode()
    (d / data.MANIFEST).write_bytes(raw[: int(cut_frac * len(raw))])
    _expect_clean_error(lambda: data.load_manifest(d), str(d / data.MANIFEST))


def test_reference_manifest_loads():
    d = _dataset_dir()
    (d / data.MANIFEST).write_text(json.dumps(MANIFEST))
    assert data.load_manifest(d)["splits"]["test"] == ["c"]
