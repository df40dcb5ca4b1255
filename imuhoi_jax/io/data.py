"""Sequence files (schema 1, DESIGN section 2): the `Sequence` pytree, strict loading and saving.

One sequence = one ``.npz`` file. Every array is checked on the way in and on the way out: shape,
dtype castability, finiteness, orthonormal rotations (max |RᵀR - I| < 1e-3, det > 0) and a
common frame count T. A bad file is a ``ValueError`` naming the file, the key, what was expected
and what was found, e.g. ``seq.npz: key 'imu_acc' has shape (100, 5, 3), expected (T, 6, 3)``.

A dataset is a folder of such files plus ``manifest.json`` (see ``load_manifest`` and
docs/data-format.md).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import warnings
import zipfile
from pathlib import Path

import numpy as np
from flax import struct

SCHEMA = 1
ROT_TOL = 1e-3  # max |RᵀR - I| entry accepted for a rotation matrix

# key -> (shape template with "T" for the frame axis, kind). kind: "float" (stored float32),
# "rot" (float32 rotation matrices), "bool".
REQUIRED_KEYS = {
    "imu_acc": (("T", 6, 3), "float"),
    "imu_ori": (("T", 6, 3, 3), "rot"),
    "obj_imu_acc": (("T", 3), "float"),
    "obj_imu_ori": (("T", 3, 3), "rot"),
}
OPTIONAL_KEYS = {
    "pose": (("T", 24, 3, 3), "rot"),
    "root": (("T", 3), "float"),
    "joints": (("T", 24, 3), "float"),
    "offsets": ((24, 3), "float"),
    "obj_pos": (("T", 3), "float"),
    "obj_rot": (("T", 3, 3), "rot"),
    "contact": (("T", 2), "bool"),
    "foot_contact": (("T", 2), "bool"),
    "obj_moving": (("T",), "bool"),
    "obj_ref_offset": ((3,), "float"),
}
ARRAY_KEYS = {**REQUIRED_KEYS, **OPTIONAL_KEYS}
# Largest plausible magnitude per float key (rotations are bounded by their own check): finite
# values beyond these are corrupt or in the wrong units, never a recording (1e4 m/s² is ~1000 g,
# past any IMU's range; 1e4 m is 10 km; a bone or mounting offset of 10 m is no body).
MAX_ABS = {"imu_acc": 1e4, "obj_imu_acc": 1e4, "root": 1e4, "joints": 1e4, "obj_pos": 1e4,
           "offsets": 10.0, "obj_ref_offset": 10.0}
MAX_FPS = 10000.0
IMU_KEYS = tuple(REQUIRED_KEYS)  # the only arrays that may hold NaN with allow_nan=True
GT_KEYS = tuple(OPTIONAL_KEYS)
META_KEYS = ("name", "dataset", "object", "subject", "activity")
SCALAR_KEYS = ("schema", "fps")
ALL_KEYS = SCALAR_KEYS + tuple(ARRAY_KEYS) + META_KEYS

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed zip timestamps: same arrays -> byte-identical file


@struct.dataclass
class Sequence:
    """One recording: 6 body IMUs + 1 object IMU, optional ground truth (DESIGN section 2).

    Array fields (pytree nodes; numpy float32 / bool after validation, T frames):
      imu_acc (T, 6, 3) body IMU free acceleration, world frame, gravity removed, m/s²;
      imu_ori (T, 6, 3, 3) body IMU orientation, sensor-to-world;
      obj_imu_acc (T, 3), obj_imu_ori (T, 3, 3) the object IMU, same conventions.
    Optional ground truth (None when absent): pose (T, 24, 3, 3) local rotations, root (T, 3),
      joints (T, 24, 3) world, offsets (24, 3), obj_pos (T, 3), obj_rot (T, 3, 3),
      contact (T, 2) bool [left, right], foot_contact (T, 2) bool, obj_moving (T,) bool,
      obj_ref_offset (3,): obj_pos = IMU mounting point + obj_rot @ obj_ref_offset (zero if absent).
    Static fields: fps (float) and the str metadata name, dataset, object, subject, activity.
    """

    imu_acc: np.ndarray
    imu_ori: np.ndarray
    obj_imu_acc: np.ndarray
    obj_imu_ori: np.ndarray
    fps: float = struct.field(pytree_node=False, default=30.0)
    pose: np.ndarray | None = None
    root: np.ndarray | None = None
    joints: np.ndarray | None = None
    offsets: np.ndarray | None = None
    obj_pos: np.ndarray | None = None
    obj_rot: np.ndarray | None = None
    contact: np.ndarray | None = None
    foot_contact: np.ndarray | None = None
    obj_moving: np.ndarray | None = None
    obj_ref_offset: np.ndarray | None = None
    name: str = struct.field(pytree_node=False, default="")
    dataset: str = struct.field(pytree_node=False, default="")
    object: str = struct.field(pytree_node=False, default="")
    subject: str = struct.field(pytree_node=False, default="")
    activity: str = struct.field(pytree_node=False, default="")

    @property
    def n_frames(self) -> int:
        return int(np.shape(self.imu_acc)[0])

    @property
    def duration_s(self) -> float:
        return self.n_frames / float(self.fps)

    @property
    def has_ground_truth(self) -> bool:
        """True when pose, root, joints, offsets, obj_pos, obj_rot and contact are all present."""
        need = ("pose", "root", "joints", "offsets", "obj_pos", "obj_rot", "contact")
        return all(getattr(self, k) is not None for k in need)

    def arrays(self) -> dict:
        """The present array fields as a dict {key: array} (None fields left out)."""
        return {k: getattr(self, k) for k in ARRAY_KEYS if getattr(self, k) is not None}

    def metadata(self) -> dict:
        return {k: getattr(self, k) for k in META_KEYS}

    def slice(self, start: int, stop: int) -> "Sequence":
        """Frames [start, stop) of every per-frame array (offsets and obj_ref_offset kept)."""
        upd = {}
        for k, (shape, _) in ARRAY_KEYS.items():
            v = getattr(self, k)
            if v is not None and shape[0] == "T":
                upd[k] = v[start:stop]
        return self.replace(**upd)


# ----------------------------------------------------------------------------------- validation


def _fmt_shape(template, T):
    if T is None:
        return "(" + ", ".join(str(s) for s in template) + ("," if len(template) == 1 else "") + ")"
    parts = [f"T={T}" if s == "T" else str(s) for s in template]
    return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"


def _err(src, key, msg):
    return ValueError(f"{src}: key '{key}' {msg}")


def _cast(src, key, value, kind):
    a = np.asarray(value)
    if a.dtype == object or not (np.issubdtype(a.dtype, np.number) or a.dtype == np.bool_):
        target = "bool" if kind == "bool" else "float32"
        raise _err(src, key, f"has dtype {a.dtype}, expected a numeric array castable to {target}")
    if kind == "bool":
        if a.dtype == np.bool_:
            return a
        if np.iscomplexobj(a) or not np.all((a == 0) | (a == 1)):
            bad = a[~((a == 0) | (a == 1))].ravel()[:3]
            raise _err(src, key, f"has dtype {a.dtype} with values {bad.tolist()}, expected bool (0/1)")
        return a.astype(np.bool_)
    if np.iscomplexobj(a):
        raise _err(src, key, f"has dtype {a.dtype}, expected a real array castable to float32")
    if a.dtype == np.bool_:
        raise _err(src, key, "has dtype bool, expected a float array")
    with np.errstate(over="ignore", invalid="ignore"):
        return a.astype(np.float32)


def _check_finite(src, key, a, allow_nan):
    bad = ~np.isfinite(a)
    if allow_nan:
        bad &= ~np.isnan(a)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        what = "non-finite (Inf or beyond float32 range)" if allow_nan else "non-finite (NaN/Inf)"
        raise _err(src, key, f"has {int(bad.sum())} {what} values, first at index {idx}; "
                   "expected finite values")


def _check_range(src, key, a):
    lim = MAX_ABS.get(key)
    if lim is None:
        return
    with np.errstate(invalid="ignore"):
        bad = np.abs(a) > lim  # NaN (allow_nan) compares False
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise _err(src, key, f"has {int(bad.sum())} values beyond ±{lim:g}, first {float(a[idx]):.6g} at index "
                   f"{idx}; expected SI units (m, m/s²) within the plausible range")


def _check_rotations(src, key, R):
    R64 = R.astype(np.float64)
    ok = np.all(np.isfinite(R64), axis=(-1, -2))  # NaN samples (allow_nan) are skipped
    R64 = np.where(ok[..., None, None], R64, np.eye(3))
    gram = np.einsum("...ji,...jk->...ik", R64, R64) - np.eye(3)
    err = np.max(np.abs(gram), axis=(-1, -2))
    det = np.einsum("...i,...i->...", R64[..., :, 0], np.cross(R64[..., :, 1], R64[..., :, 2]))
    bad = (err >= ROT_TOL) | (det <= 0)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise _err(src, key, f"is not a rotation at index {idx}: max |RᵀR - I| = {err[idx]:.3g}, "
                   f"det = {det[idx]:.3g}; expected orthonormal with det +1 "
                   f"(|RᵀR - I| < {ROT_TOL:g})")


def _check_str(src, key, value):
    if isinstance(value, str):
        return value
    a = np.asarray(value)
    if a.shape == () and a.dtype.kind in "US":
        v = a[()]
        return v.decode() if isinstance(v, bytes) else str(v)
    raise _err(src, key, f"has dtype {a.dtype} and shape {a.shape}, expected a string")


def sequence_from_arrays(arrays: dict, source: str = "<arrays>", allow_nan: bool = False) -> Sequence:
    """Validate a dict of arrays (the keys of a schema-1 file) and build a ``Sequence``.

    ``schema`` may be omitted here (it is checked if present); ``fps`` and the four IMU arrays are
    required; ground-truth keys and str metadata are optional. Unknown keys give a warning and are
    dropped. ``allow_nan`` keeps NaN samples (not Inf) in the four IMU arrays, for robustness tests;
    ground truth must always be finite. ``source`` names the origin in error messages.
    """
    if not isinstance(arrays, dict):
        arrays = dict(arrays)
    unknown = sorted(set(arrays) - set(ALL_KEYS))
    if unknown:
        warnings.warn(f"{source}: ignoring unknown keys {unknown}", stacklevel=2)
    if "schema" in arrays:
        s = np.asarray(arrays["schema"])
        ok = s.shape == () and np.issubdtype(s.dtype, np.number) and float(s) == SCHEMA
        if not ok:
            found = s.tolist() if s.dtype.kind in "iufbUS" else repr(s)
            raise _err(source, "schema", f"is {found!r}, expected {SCHEMA} (this version of "
                       "imuhoi_jax reads schema 1 files)")
    if "fps" not in arrays:
        raise ValueError(f"{source}: missing required key 'fps' (frames per second, a float scalar)")
    fps = np.asarray(arrays["fps"])
    fps_ok = (fps.shape == () and np.issubdtype(fps.dtype, np.number) and not np.iscomplexobj(fps)
              and np.isfinite(fps) and 0 < float(fps) <= MAX_FPS)
    if not fps_ok:
        raise _err(source, "fps", f"is {fps.tolist() if fps.dtype.kind in 'iuf' else repr(fps)} "
                   f"(shape {fps.shape}), expected a positive finite scalar <= {MAX_FPS:g}")
    for k in REQUIRED_KEYS:
        if k not in arrays or arrays[k] is None:
            shape, _ = REQUIRED_KEYS[k]
            raise ValueError(f"{source}: missing required key '{k}' (expected shape {_fmt_shape(shape, None)})")

    T = None
    fields = {}
    for k, (template, kind) in ARRAY_KEYS.items():
        if k not in arrays or arrays[k] is None:
            continue
        a = _cast(source, k, arrays[k], kind)
        shape_ok = a.ndim == len(template) and all(
            s == "T" or s == d for s, d in zip(template, a.shape)
        )
        if not shape_ok:
            raise _err(source, k, f"has shape {tuple(a.shape)}, expected {_fmt_shape(template, None)}")
        if template[0] == "T":
            if T is None:
                T, t_key = a.shape[0], k
                if T < 1:
                    raise _err(source, k, "has 0 frames, expected T >= 1")
            elif a.shape[0] != T:
                raise _err(source, k, f"has shape {tuple(a.shape)}, expected {_fmt_shape(template, T)} "
                           f"(T = {T} frames from key '{t_key}')")
        if kind != "bool":
            _check_finite(source, k, a, allow_nan and k in IMU_KEYS)
            _check_range(source, k, a)
        if kind == "rot":
            _check_rotations(source, k, a)
        fields[k] = a
    meta = {k: _check_str(source, k, arrays[k]) for k in META_KEYS if k in arrays and arrays[k] is not None}
    return Sequence(fps=float(fps), **fields, **meta)


def validate_sequence(seq: Sequence, source: str | None = None, allow_nan: bool = False) -> Sequence:
    """Check every field of ``seq`` (as ``load_sequence`` does) -> validated copy (float32 / bool numpy).

    Raises ValueError naming ``source`` (default: the sequence name) and the bad key.
    """
    if not isinstance(seq, Sequence):
        raise TypeError(f"validate_sequence expects a Sequence, got {type(seq).__name__}")
    src = source or (f"sequence '{seq.name}'" if seq.name else "<sequence>")
    d = {k: getattr(seq, k) for k in ARRAY_KEYS}
    d = {k: np.asarray(v) for k, v in d.items() if v is not None}
    d["fps"] = seq.fps
    d.update(seq.metadata())
    return sequence_from_arrays(d, source=src, allow_nan=allow_nan)


# ----------------------------------------------------------------------------------- file i/o


def sequence_to_arrays(seq: Sequence) -> dict:
    """The dict written to a schema-1 file: schema, fps, present arrays, metadata (str)."""
    out = {"schema": np.asarray(SCHEMA, np.int64), "fps": np.asarray(seq.fps, np.float64)}
    for k, (_, kind) in ARRAY_KEYS.items():
        v = getattr(seq, k)
        if v is not None:
            out[k] = np.asarray(v, np.bool_ if kind == "bool" else np.float32)
    for k in META_KEYS:
        out[k] = np.asarray(getattr(seq, k), dtype=np.str_)
    return out


def _mkstemp(directory, prefix: str, suffix: str = ".tmp"):
    """``tempfile.mkstemp`` with the mode a plain ``open`` would give (0666 less the umask, e.g.
    0644), not mkstemp's 0600: the file replaces the output, which the group may need to read."""
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=directory)
    umask = os.umask(0)
    os.umask(umask)
    os.fchmod(fd, 0o666 & ~umask)
    return fd, tmp


def write_npz(path, arrays: dict, compress: bool = True) -> None:
    """Write ``arrays`` as an .npz readable by ``np.load``, atomically (tmp file + os.replace) and
    byte-reproducibly (fixed zip timestamps, keys in the given order)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _mkstemp(path.parent, f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as f:
            ctype = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
            with zipfile.ZipFile(f, "w", compression=ctype, compresslevel=1 if compress else None) as zf:
                for k, v in arrays.items():
                    info = zipfile.ZipInfo(f"{k}.npy", date_time=_ZIP_DATE)
                    info.compress_type = ctype
                    buf = io.BytesIO()
                    np.lib.format.write_array(buf, np.asarray(v), allow_pickle=False)
                    zf.writestr(info, buf.getvalue())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_sequence(seq: Sequence, path, allow_nan: bool = False, validate: bool = True) -> None:
    """Validate ``seq`` and write it to ``path`` (.npz, schema 1), atomically.

    The file is byte-identical for identical contents. ``allow_nan`` as in ``load_sequence``;
    ``validate=False`` skips the checks for a sequence that ``sequence_from_arrays`` /
    ``validate_sequence`` just returned.
    """
    if validate:
        seq = validate_sequence(seq, source=str(path), allow_nan=allow_nan)
    write_npz(path, sequence_to_arrays(seq))


def load_sequence(path, allow_nan: bool = False) -> Sequence:
    """Read and validate a schema-1 ``.npz`` file -> ``Sequence`` (numpy float32 / bool arrays).

    allow_nan: keep NaN samples in the IMU arrays (imu_acc, imu_ori, obj_imu_acc, obj_imu_ori),
    e.g. dropped packets in robustness tests; Inf and NaN in ground truth are still errors.
    Raises ValueError naming the file and key on any bad content; FileNotFoundError if missing.
    """
    src = str(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"{src}: no such sequence file")
    try:
        npz = np.load(path, allow_pickle=False)
    except Exception as e:  # not a zip / not an npz
        raise ValueError(f"{src}: not a readable .npz file ({e})") from None
    if not isinstance(npz, np.lib.npyio.NpzFile):
        raise ValueError(f"{src}: not an .npz archive (a single .npy array?)")
    arrays = {}
    with npz:
        for k in npz.files:
            try:
                arrays[k] = npz[k]
            except ValueError as e:
                if "pickle" in str(e):
                    raise _err(src, k, f"cannot be read without pickle ({e}); expected a plain array") from None
                raise _err(src, k, f"cannot be read ({e}); the file is corrupt") from None
            except Exception as e:  # a damaged archive: bad CRC, truncated deflate stream, bad header
                raise _err(src, k, f"cannot be read ({type(e).__name__}: {e}); the file is corrupt") from None
    if "schema" not in arrays:
        raise ValueError(f"{src}: missing required key 'schema' (expected the integer {SCHEMA})")
    return sequence_from_arrays(arrays, source=src, allow_nan=allow_nan)


# ----------------------------------------------------------------------------------- datasets


def list_sequences(directory) -> list[Path]:
    """Sorted ``.npz`` files directly inside ``directory``."""
    d = Path(directory)
    if not d.is_dir():
        raise FileNotFoundError(f"{d}: not a directory")
    return sorted(p for p in d.iterdir() if p.suffix == ".npz" and p.is_file() and not p.name.startswith("."))


MANIFEST = "manifest.json"
_MANIFEST_REQUIRED = ("name", "source", "created_by", "fps", "splits")


def dataset_hash(directory, names) -> str:
    """sha256 over the files ``<name>.npz`` in sorted name order: for each, the UTF-8 file name,
    a NUL byte, the file's bytes. -> hex digest."""
    h = hashlib.sha256()
    for n in sorted(names):
        fn = f"{n}.npz"
        h.update(fn.encode() + b"\0")
        with open(Path(directory) / fn, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def manifest_names(manifest: dict) -> list[str]:
    """Every sequence name listed in any split, each once, sorted."""
    return sorted({n for names in manifest["splits"].values() for n in names})


def write_manifest(directory, manifest: dict) -> Path:
    """Validate ``manifest`` and write ``directory/manifest.json`` atomically. -> the path."""
    directory = Path(directory)
    _validate_manifest(manifest, str(directory / MANIFEST), directory, check_files=True)
    path = directory / MANIFEST
    fd, tmp = _mkstemp(directory, ".manifest.")
    with os.fdopen(fd, "w") as f:
        json.dump(manifest, f, indent=2, sort_keys=False)
        f.write("\n")
    os.replace(tmp, path)
    return path


def _validate_manifest(m, src, directory, check_files):
    if not isinstance(m, dict):
        raise ValueError(f"{src}: expected a JSON object, found {type(m).__name__}")
    if "created-by" in m and "created_by" not in m:
        m["created_by"] = m.pop("created-by")
    for k in _MANIFEST_REQUIRED:
        if k not in m:
            raise ValueError(f"{src}: missing required field '{k}'")
    for k in ("name", "source", "created_by"):
        if not isinstance(m[k], str):
            raise ValueError(f"{src}: field '{k}' is {type(m[k]).__name__} {m[k]!r:.60}, expected a string")
    fps = m["fps"]
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (0 < fps <= MAX_FPS):
        raise ValueError(f"{src}: field 'fps' is {fps!r:.60}, expected a positive number <= {MAX_FPS:g}")
    splits = m["splits"]
    if not isinstance(splits, dict):
        raise ValueError(f"{src}: field 'splits' is {type(splits).__name__}, expected an object "
                         "{split: [sequence names]}")
    for s in ("train", "val", "test"):
        if s not in splits:
            raise ValueError(f"{src}: field 'splits' lacks split '{s}' (expected train, val, test)")
    owner = {}
    for s, names in splits.items():
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise ValueError(f"{src}: split '{s}' is not a list of sequence names")
        for n in names:
            if n in owner:
                raise ValueError(f"{src}: sequence '{n}' is listed in split '{owner[n]}' and in '{s}'; "
                                 "splits must be disjoint")
            owner[n] = s
            if check_files and not (Path(directory) / f"{n}.npz").is_file():
                raise ValueError(f"{src}: split '{s}' lists '{n}' but {Path(directory) / (n + '.npz')} "
                                 "does not exist")
    return m


def read_json_source(path_or_value, what: str, value_name: str | None = None):
    """A JSON document given as a file path or as the already-parsed value (a dict).
    -> (value, the name to use in messages: the path, or ``value_name`` / ``what`` for a dict).
    ValueError naming the file when it is missing or not valid JSON."""
    if isinstance(path_or_value, dict):
        return path_or_value, value_name or what
    p = Path(path_or_value)
    if not p.is_file():
        raise ValueError(f"{p}: no such {what} file")
    try:
        return json.loads(p.read_text(encoding="utf-8")), str(p)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{p}: not valid JSON ({e})") from None


def load_manifest(directory, verify_hash: bool = False) -> dict:
    """Read and validate ``directory/manifest.json`` -> dict.

    Checks the required fields (name, source, created_by [or created-by], fps, splits with at
    least train/val/test), that every listed ``<name>.npz`` exists and that splits are disjoint.
    ``verify_hash`` recomputes ``dataset_hash`` and compares it with the ``sha256`` field.
    """
    directory = Path(directory)
    path = directory / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no manifest.json in dataset folder {directory}")
    try:
        with open(path, encoding="utf-8") as f:
            m = json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from None
    m = _validate_manifest(m, str(path), directory, check_files=True)
    if verify_hash:
        if not isinstance(m.get("sha256"), str):
            raise ValueError(f"{path}: verify_hash asked but the manifest has no 'sha256' string field")
        h = dataset_hash(directory, manifest_names(m))
        if h != m["sha256"]:
            raise ValueError(f"{path}: field 'sha256' is {m['sha256']}, but the files hash to {h}")
    return m
