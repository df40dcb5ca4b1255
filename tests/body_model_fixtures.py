"""Random SMPL / SMPL-H / SMPL-X model files in the real key layout, for tests.

The licensed model files cannot be shipped, so tests write stand-ins with the same keys, shapes
and dtypes (float64 arrays, uint32 faces, int64 kintree_table whose root parent is 2**32 - 1)
and a plausible geometry: rest joints from ``body.default_offsets`` (plus finger chains and jaw /
eyes), vertices scattered around their joints, a sparse non-negative ``J_regressor`` whose rows
sum to 1, skinning ``weights`` whose rows sum to 1 over a vertex's joint, its parent and one
other joint.

Formats (``fmt``):
- ``"npz"``: ``np.savez`` of plain arrays (as the SMPL-H / SMPL-X ``.npz`` downloads).
- ``"pkl"``: a python-2-style pickle, byte-for-byte in the form the published SMPL ``.pkl`` files
  take: protocol 2 (or 0), py2 ``str`` opcodes for byte strings and dict keys, python-2 module
  names (``copy_reg``, ``__builtin__``, ``numpy.core.multiarray``, ``scipy.sparse.csc``),
  ``chumpy.ch.Ch`` objects whose state is chumpy's ``Ch.__getstate__`` dict (value under ``x``)
  and a ``scipy.sparse.csc.csc_matrix`` ``J_regressor``. Written by a pure-Python pickler that
  names these classes itself, so neither chumpy nor (old) scipy is needed to write it, and
  loading it proves the reader needs neither.
- ``"pkl_clean"``: a python-3 pickle of numpy arrays and a real ``scipy.sparse.csc_matrix``, the
  chumpy-free form smplx's ``clean_ch.py`` produces; smplx itself can load it (needs scipy).
"""

from __future__ import annotations

import _compat_pickle
import codecs
import pickle
import struct as _struct

import numpy as np

from imuhoi_jax.model.body import SMPL_PARENTS, default_offsets

N_VERTICES = {"smpl": 6890, "smplh": 6890, "smplx": 10475}
N_BETAS = {"smpl": 10, "smplh": 16, "smplx": 20}  # smplx: 10 shape + 10 expression (old layout)
_FINGERS = ("index", "middle", "pinky", "ring", "thumb")  # smplx joint-name order


def model_parents(kind: str) -> tuple:
    """Parent table of the real model: SMPL 24, SMPL-H 52, SMPL-X 55 joints."""
    if kind == "smpl":
        return SMPL_PARENTS
    body = SMPL_PARENTS[:22]
    face = (15, 15, 15) if kind == "smplx" else ()  # jaw, left_eye, right_eye
    hands = []
    for wrist in (20, 21):
        for f in range(5):
            base = len(body) + len(face) + len(hands)
            hands += [wrist, base, base + 1]
    return body + face + tuple(hands)


def _rest_joints(kind: str) -> np.ndarray:
    o = default_offsets(1.7).astype(np.float64)
    p = np.zeros((24, 3))
    for j in range(24):
        p[j] = o[0] if j == 0 else p[SMPL_PARENTS[j]] + o[j]
    p += np.array([0.0, -0.22, 0.03]) - p[0]  # pelvis near the SMPL template's
    if kind == "smpl":
        return p
    joints = list(p[:22])
    if kind == "smplx":
        joints += [p[15] + (0.0, -0.02, 0.03), p[15] + (0.03, 0.05, 0.09), p[15] + (-0.03, 0.05, 0.09)]
    for wrist, sx in ((20, 1.0), (21, -1.0)):
        for f, name in enumerate(_FINGERS):
            base = (sx * 0.03, -0.01, 0.04) if name == "thumb" else (sx * 0.09, 0.0, 0.025 - 0.02 * f)
            q = p[wrist] + base
            for _ in range(3):
                joints.append(q.copy())
                q = q + (sx * 0.03, 0.0, 0.0)
    return np.array(joints)


def random_model_arrays(kind: str = "smpl", seed: int = 0, n_vertices: int | None = None,
                        n_betas: int | None = None) -> dict:
    """The arrays of a random model in the real key layout (float64; see module doc)."""
    if kind not in N_VERTICES:
        raise ValueError(f"kind must be one of {sorted(N_VERTICES)}, got {kind!r}")
    rng = np.random.default_rng(seed)
    n_v = N_VERTICES[kind] if n_vertices is None else int(n_vertices)
    n_b = N_BETAS[kind] if n_betas is None else int(n_betas)
    parents = model_parents(kind)
    n_j = len(parents)
    rest = _rest_joints(kind)
    owner = rng.permutation(np.arange(n_v) % n_j)  # every joint owns >= floor(V / J) vertices
    v_template = rest[owner] + rng.normal(0.0, 0.03, (n_v, 3))

    j_regressor = np.zeros((n_j, n_v))
    for j in range(n_j):
        ids = np.flatnonzero(owner == j)
        ids = rng.choice(ids, size=min(8, len(ids)), replace=False)
        j_regressor[j, ids] = rng.dirichlet(np.ones(len(ids)))

    weights = np.zeros((n_v, n_j))
    par = np.array([0] + list(parents[1:]))
    cols = np.stack([owner, par[owner], rng.integers(0, n_j, n_v)], 1)
    np.add.at(weights, (np.arange(n_v)[:, None], cols), rng.dirichlet([6.0, 2.0, 1.0], n_v))

    kintree = np.stack([np.array([2**32 - 1] + list(parents[1:]), np.int64), np.arange(n_j)])
    faces = rng.integers(0, n_v, (2 * n_v, 3)).astype(np.uint32)
    out = {
        "v_template": v_template,
        "shapedirs": rng.normal(0.0, 0.01, (n_v, 3, n_b)),
        "posedirs": rng.normal(0.0, 0.003, (n_v, 3, 9 * (n_j - 1))),
        "J_regressor": j_regressor,
        "kintree_table": kintree,
        "weights": weights,
        "f": faces,
        "J": j_regressor @ v_template,
        "bs_style": "lbs",
        "bs_type": "lrotmin",
    }
    if kind != "smpl":
        for side in "lr":
            out[f"hands_components{side}"] = rng.normal(0.0, 0.3, (45, 45))
            out[f"hands_mean{side}"] = rng.normal(0.0, 0.2, 45)
    if kind == "smplx":
        out["lmk_faces_idx"] = rng.integers(0, len(faces), 51).astype(np.int64)
        out["lmk_bary_coords"] = rng.dirichlet(np.ones(3), 51)
    return out


# --------------------------------------------------------------------------------------------
# python-2-style pickle


class FakeCh:
    """Pickles like chumpy.ch.Ch: its state is __dict__ minus the weak-reference caches."""

    def __init__(self, x):
        self.x = np.asarray(x, np.float64)
        self._dirty_vars = set()
        self._itr = None
        self._parents = {}
        self._cache = {"r": None, "drs": {}}
        self._depends_on_deps = {}
        self._make_dense = False
        self._make_sparse = False

    def __getstate__(self):  # chumpy's Ch.__getstate__
        state = dict(self.__dict__)
        del state["_parents"]
        del state["_cache"]
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)

    def __array__(self, dtype=None, copy=None):
        return self.x if dtype is None else self.x.astype(dtype)

    @property
    def shape(self):
        return self.x.shape

    def __getitem__(self, item):
        return self.x[item]


FakeCh.__module__, FakeCh.__qualname__, FakeCh.__name__ = "chumpy.ch", "Ch", "Ch"


class FakeCscMatrix:
    """Pickles like an old scipy.sparse.csc.csc_matrix (state: _shape, maxprint, indices, ...)."""

    def __init__(self, dense):
        dense = np.asarray(dense, np.float64)
        rows, cols = np.nonzero(dense.T)  # column-major order: (col, row) pairs
        self._shape = dense.shape
        self.maxprint = 50
        self.indices = cols.astype(np.int32)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=dense.shape[1]))]).astype(np.int32)
        self.data = dense.T[rows, cols]


FakeCscMatrix.__module__ = "scipy.sparse.csc"
FakeCscMatrix.__qualname__ = FakeCscMatrix.__name__ = "csc_matrix"
_PY2_MODULES = {"numpy._core.multiarray": "numpy.core.multiarray", "numpy._core.numeric": "numpy.core.numeric"}


class Py2Pickler(pickle._Pickler):
    """Pure-Python pickler writing what python 2's cPickle wrote: py2 str opcodes, py2 names."""

    dispatch = dict(pickle._Pickler.dispatch)

    def save_global(self, obj, name=None):
        name = name or getattr(obj, "__qualname__", obj.__name__)
        module = _PY2_MODULES.get(obj.__module__, obj.__module__)
        if (module, name) in _compat_pickle.REVERSE_NAME_MAPPING:
            module, name = _compat_pickle.REVERSE_NAME_MAPPING[(module, name)]
        module = _compat_pickle.REVERSE_IMPORT_MAPPING.get(module, module)
        self.write(pickle.GLOBAL + f"{module}\n{name}\n".encode("ascii"))
        self.memoize(obj)

    def _save_py2_str(self, obj: bytes, memo_obj):
        if self.proto == 0:
            self.write(pickle.STRING + b"'" + codecs.escape_encode(obj)[0] + b"'\n")
        elif len(obj) < 256:
            self.write(pickle.SHORT_BINSTRING + bytes([len(obj)]) + obj)
        else:
            self.write(pickle.BINSTRING + _struct.pack("<i", len(obj)) + obj)
        self.memoize(memo_obj)

    def save_bytes(self, obj):
        self._save_py2_str(obj, obj)

    def save_str(self, obj):
        if obj.isascii():  # python 2 str; loads back as str with encoding="latin1"
            self._save_py2_str(obj.encode("ascii"), obj)
        else:
            pickle._Pickler.save_str(self, obj)

    dispatch[bytes] = save_bytes
    dispatch[str] = save_str


_CHUMPY_KEYS = ("v_template", "shapedirs", "weights", "J")  # the keys real SMPL pkls hold as Ch


def write_random_model(path, kind: str = "smpl", fmt: str = "npz", seed: int = 0,
                       n_vertices: int | None = None, n_betas: int | None = None,
                       protocol: int = 2) -> dict:
    """Write a random model file at ``path``; -> the (float64, dense) arrays written.

    kind: "smpl" (24 joints) | "smplh" (52) | "smplx" (55); fmt: "npz" | "pkl" (python-2 chumpy
    pickle, ``protocol`` 2 or 0) | "pkl_clean" (python-3 pickle, numpy + scipy.sparse).
    n_vertices defaults to the real count (6890 SMPL / SMPL-H, 10475 SMPL-X), which smplx's
    extra-joint vertex ids require; n_betas to 10 / 16 / 20.
    """
    arrays = random_model_arrays(kind, seed, n_vertices, n_betas)
    if fmt == "npz":
        np.savez(path, **{k: np.asarray(v) for k, v in arrays.items()})
    elif fmt == "pkl":
        data = {k: FakeCh(v) if k in _CHUMPY_KEYS else v for k, v in arrays.items()}
        data["J_regressor"] = FakeCscMatrix(arrays["J_regressor"])
        with open(path, "wb") as fh:
            Py2Pickler(fh, protocol=protocol).dump(data)
    elif fmt == "pkl_clean":
        import scipy.sparse

        data = dict(arrays, J_regressor=scipy.sparse.csc_matrix(arrays["J_regressor"]))
        with open(path, "wb") as fh:
            pickle.dump(data, fh)
    else:
        raise ValueError(f"fmt must be 'npz', 'pkl' or 'pkl_clean', got {fmt!r}")
    return arrays
