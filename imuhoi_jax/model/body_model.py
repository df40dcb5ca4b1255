"""SMPL / SMPL-H / SMPL-X body models: load the user's model file, pose it in JAX.

The model files are licensed and never shipped (DESIGN section 9); :func:`load_body_model` reads
the user's copy in either of its published forms:

- ``.npz`` (SMPL-H ``model.npz`` from the MANO/AMASS page, ``SMPLX_*.npz``): read with
  ``allow_pickle=False``; only the keys below are touched.
- ``.pkl`` (SMPL ``basicModel_*.pkl`` / ``SMPL_*.pkl``, ``SMPLH_*.pkl``, ``SMPLX_*.pkl``):
  python-2 pickles holding ``chumpy.ch.Ch`` arrays and a ``scipy.sparse`` ``J_regressor``. They
  are read *without* chumpy or scipy: a restricted unpickler maps chumpy classes to a stand-in
  that keeps the array chumpy stores under ``x`` in its state dict, maps scipy sparse matrices
  (csc / csr / coo, any scipy version's module path) to a stand-in that densifies itself from
  ``data`` / ``indices`` / ``indptr`` (or ``row`` / ``col`` / ``coords``), decodes python-2
  strings as latin-1, and refuses any other global than numpy's array constructors and a few
  builtins (a model file needs nothing else, and a pickle can otherwise run code).

Keys read: ``v_template (V, 3)``, ``shapedirs (V, 3, B)``, ``posedirs (V, 3, 9 (J - 1))``,
``J_regressor (J, V)`` (dense or sparse), ``kintree_table (2, J)`` (row 0 = parents),
``weights (V, J)``, ``f (F, 3)``; SMPL-H / SMPL-X also ``hands_meanl`` / ``hands_meanr`` (45,)
when present. The kind follows from J: 24 SMPL, 52 SMPL-H, 55 SMPL-X. For SMPL-X, ``shapedirs``
also carries the expression basis, split as the ``smplx`` package does: betas ``[:300]`` and
expressions ``[300:]`` when it has >= 400 columns, else betas ``[:10]`` and expressions ``[10:]``.

Posing (:func:`body_model_forward`) is the SMPL function (Loper et al. 2015): shape blend shapes,
joint regression from the shaped template, pose blend shapes, forward kinematics over the
file's kinematic tree, linear blend skinning, then the translation ``root`` (= smplx's
``transl``) added to every vertex and joint.
"""

from __future__ import annotations

import _compat_pickle
import os
import pickle
import zipfile

import jax.numpy as jnp
import numpy as np
from flax import struct
from jax import lax

from imuhoi_jax.geometry import axis_angle_to_matrix

__all__ = [
    "BodyModel",
    "load_body_model",
    "body_model_forward",
    "rest_joints",
    "smpl24_joint_indices",
    "smpl24_joints",
    "imu_vertex_positions",
    "KIND_BY_JOINTS",
    "SMPL_N_VERTICES",
    "SMPLX_N_VERTICES",
    "IMU_VERTICES",
]

KIND_BY_JOINTS = {24: "smpl", 52: "smplh", 55: "smplx"}
SMPL_N_VERTICES = 6890  # SMPL and SMPL-H share this topology (and IMU_VERTICES)
SMPLX_N_VERTICES = 10475
# the SMPL-topology vertex each body IMU sits on, in body.IMU_NAMES order (DESIGN section 1);
# re-exported as body.IMU_VERTICES
IMU_VERTICES = (3021, 1176, 4662, 411, 1961, 5424)

# SMPL joints 22/23 (left_hand / right_hand) have no counterpart in SMPL-H / SMPL-X; we take the
# base of the middle finger (``left_middle1`` / ``right_middle1`` in smplx's joint-name lists),
# the child of the wrist that lies nearest the SMPL hand joint (mid-palm to knuckles).
_SMPL24_FROM = {
    "smpl": tuple(range(24)),
    "smplh": tuple(range(22)) + (25, 40),  # SMPLH_JOINT_NAMES: 22 + 3, 22 + 15 + 3
    "smplx": tuple(range(22)) + (28, 43),  # SMPL-X: 22 body, jaw, 2 eyes, then 2 x 15 hand joints
}

_DOWNLOAD_HINT = (
    "SMPL-family model files are licensed and are not shipped with imuhoi-jax: register and "
    "download them yourself from https://smpl.is.tue.mpg.de (SMPL), https://mano.is.tue.mpg.de "
    "(SMPL-H, 'Extended SMPL+H model') or https://smpl-x.is.tue.mpg.de (SMPL-X), then pass the "
    "path of the .pkl or .npz file (e.g. SMPL_NEUTRAL.pkl, SMPLH_MALE.pkl, smplh/male/model.npz, "
    "SMPLX_NEUTRAL.npz)."
)


@struct.dataclass
class BodyModel:
    """A loaded SMPL-family model (float32 jnp arrays; V vertices, J joints, B betas).

    v_template: (V, 3) rest-pose template, m.
    shapedirs: (V, 3, B) shape blend-shape basis.
    posedirs: (9 (J - 1), V * 3) pose blend-shape basis, laid out for ``pose_feature @ posedirs``
        (the file's (V, 3, P) array reshaped to (V * 3, P) and transposed, as smplx does); the
        pose feature is ``(R[1:] - I)`` flattened joint-major, row-major within each 3x3.
    J_regressor: (J, V) dense joint regressor.
    weights: (V, J) skinning weights.
    faces: (F, 3) int32 triangle vertex ids (an array field: numpy arrays are not hashable, so
        they cannot be static metadata of a jitted pytree).
    expr_dirs: (V, 3, E) SMPL-X expression basis; E = 0 for SMPL / SMPL-H.
    hand_mean: (H, 3) axis-angle mean hand pose (``hands_meanl`` then ``hands_meanr``; H = 30 for
        SMPL-H / SMPL-X, 0 for SMPL). :func:`body_model_forward` takes the full hand rotations
        (smplx's ``flat_hand_mean=True``); add this to reproduce ``flat_hand_mean=False`` inputs.
    parents: (J,) tuple, parents[0] = -1, parents[j] < j (static).
    kind: "smpl" | "smplh" | "smplx" (static).
    path: the file it was read from, for messages (static; part of the jit cache key).
    """

    v_template: jnp.ndarray
    shapedirs: jnp.ndarray
    posedirs: jnp.ndarray
    J_regressor: jnp.ndarray
    weights: jnp.ndarray
    faces: jnp.ndarray
    expr_dirs: jnp.ndarray
    hand_mean: jnp.ndarray
    parents: tuple = struct.field(pytree_node=False)
    kind: str = struct.field(pytree_node=False)
    path: str = struct.field(pytree_node=False, default="")

    @property
    def n_joints(self) -> int:
        return len(self.parents)

    @property
    def n_vertices(self) -> int:
        return self.v_template.shape[0]

    @property
    def n_betas(self) -> int:
        return self.shapedirs.shape[-1]

    @property
    def n_expression(self) -> int:
        return self.expr_dirs.shape[-1]


# --------------------------------------------------------------------------------------------
# Reading the file


class _ChumpyStandIn:
    """Takes the place of any ``chumpy`` class while unpickling; keeps the pickled state.

    chumpy's ``Ch.__getstate__`` returns the instance ``__dict__`` minus its weak-reference
    caches; a plain ``Ch`` array keeps its value there under ``x``.
    """

    chumpy_class = "chumpy.ch.Ch"

    def __setstate__(self, state):
        self.state = state if isinstance(state, dict) else {"x": state}


class _SparseStandIn:
    """Takes the place of a ``scipy.sparse`` matrix while unpickling; densifies its state."""

    sparse_format = "csc"

    def __setstate__(self, state):
        self.state = state

    def toarray(self) -> np.ndarray:
        s = self.state
        shape = s.get("_shape", s.get("shape"))
        data = np.asarray(s["data"], np.float64)
        if self.sparse_format == "coo":
            if "coords" in s:
                row, col = (np.asarray(c, np.int64) for c in s["coords"])
            else:
                row, col = np.asarray(s["row"], np.int64), np.asarray(s["col"], np.int64)
        else:
            indices = np.asarray(s["indices"], np.int64)
            indptr = np.asarray(s["indptr"], np.int64)
            major = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
            row, col = (indices, major) if self.sparse_format == "csc" else (major, indices)
        if shape is None:
            shape = (int(row.max()) + 1, int(col.max()) + 1)
        dense = np.zeros(tuple(int(n) for n in shape), np.float64)
        np.add.at(dense, (row, col), data)  # duplicates add up, as in scipy
        return dense


_SPARSE_FORMATS = {
    f"{fmt}_{cls}": fmt for fmt in ("csc", "csr", "coo") for cls in ("matrix", "array")
}
_ALLOWED_GLOBALS = {
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("numpy._core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "scalar"),
    ("numpy._core.numeric", "_frombuffer"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"),
    ("copyreg", "_reconstructor"), ("copyreg", "__newobj__"), ("_codecs", "encode"),
    ("collections", "OrderedDict"),
    *(("builtins", n) for n in ("object", "set", "frozenset", "list", "dict", "tuple", "int",
                                "float", "complex", "bool", "str", "bytes", "bytearray", "slice")),
}  # fmt: skip


class _RefusedGlobal(ValueError):
    pass


class _ModelUnpickler(pickle.Unpickler):
    def __init__(self, file, path):
        super().__init__(file, encoding="latin1")
        self._path = path

    def find_class(self, module, name):
        mod = _compat_pickle.IMPORT_MAPPING.get(module, module)  # python-2 names
        if (module, name) in _compat_pickle.NAME_MAPPING:
            mod, name = _compat_pickle.NAME_MAPPING[(module, name)]
        if mod == "chumpy" or mod.startswith("chumpy."):
            return type(name, (_ChumpyStandIn,), {"chumpy_class": f"{mod}.{name}"})
        if mod.startswith("scipy.sparse"):
            if name not in _SPARSE_FORMATS:
                raise _RefusedGlobal(
                    f"{self._path}: the pickle holds a scipy.sparse object of class {mod}.{name}; "
                    f"only {sorted(_SPARSE_FORMATS)} are read"
                )
            return type(name, (_SparseStandIn,), {"sparse_format": _SPARSE_FORMATS[name]})
        if (mod, name) not in _ALLOWED_GLOBALS:
            raise _RefusedGlobal(
                f"{self._path}: the pickle refers to {module}.{name}, which a body-model file does "
                "not contain (only numpy arrays, chumpy arrays and scipy sparse matrices are read; "
                "nothing else is imported or run)"
            )
        if mod.startswith("numpy.core") and hasattr(np, "_core"):  # numpy >= 2 moved numpy.core
            mod = "numpy._core" + mod[len("numpy.core"):]
        return super().find_class(mod, name)


def _read_file(path: str) -> dict:
    """path -> {key: raw value} (npz arrays are read lazily through the NpzFile)."""
    with open(path, "rb") as fh:
        magic = fh.read(4)
    if path.lower().endswith(".npz") or magic.startswith(b"PK"):
        try:
            return np.load(path, allow_pickle=False)
        except (zipfile.BadZipFile, OSError, ValueError) as e:
            raise ValueError(f"{path}: not a readable .npz body-model file ({e})") from e
    try:
        with open(path, "rb") as fh:
            data = _ModelUnpickler(fh, path).load()
    except _RefusedGlobal:
        raise
    except Exception as e:  # truncated / not a pickle
        raise ValueError(f"{path}: not a readable .pkl body-model file ({type(e).__name__}: {e})") from e
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a pickled dict of model arrays, found {type(data).__name__}")
    return {k.decode("latin1") if isinstance(k, bytes) else k: v for k, v in data.items()}


def _array(data, key: str, path: str, ndim: int, *, integer: bool = False) -> np.ndarray:
    if key not in data:
        raise ValueError(f"{path}: body-model file lacks key {key!r} (a SMPL-family model needs "
                         "v_template, shapedirs, posedirs, J_regressor, kintree_table, weights, f)")
    try:
        value = data[key]
    except ValueError as e:  # an object array in an npz
        raise ValueError(f"{path}: key {key!r} cannot be read without pickle ({e})") from e
    if isinstance(value, _ChumpyStandIn):
        if "x" not in value.state:
            raise ValueError(
                f"{path}: key {key!r} holds a chumpy expression ({value.chumpy_class}), not a "
                "plain chumpy array; re-export the file with chumpy installed (np.array(value))"
            )
        value = value.state["x"]
    if hasattr(value, "toarray"):  # scipy sparse (stand-in, or a real one)
        try:
            value = value.toarray()
        except Exception as e:
            raise ValueError(f"{path}: key {key!r} holds a malformed sparse matrix ({type(e).__name__}: "
                             f"{e})") from e
    arr = np.asarray(value)
    if arr.dtype.kind not in ("iu" if integer else "biuf"):
        raise ValueError(f"{path}: key {key!r} has dtype {arr.dtype}, expected "
                         f"{'integer' if integer else 'numeric'} values")
    if arr.ndim != ndim:
        raise ValueError(f"{path}: key {key!r} has shape {arr.shape}, expected {ndim} dimensions")
    if not integer and not np.all(np.isfinite(arr)):
        raise ValueError(f"{path}: key {key!r} contains non-finite values")
    return arr


def _expect_shape(arr, expected, key, path, why):
    if arr.shape != tuple(expected):
        raise ValueError(f"{path}: key {key!r} has shape {arr.shape}, expected {tuple(expected)} ({why})")


def load_body_model(path) -> BodyModel:
    """Read a SMPL / SMPL-H / SMPL-X model file (.npz or .pkl, no chumpy needed) -> BodyModel.

    Raises FileNotFoundError (saying where to get the files) when ``path`` does not exist, and
    ValueError naming the file and the key for a missing, malformed or inconsistent key.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"body-model file {path!r} not found. {_DOWNLOAD_HINT}")
    if os.path.isdir(path):
        raise ValueError(f"{path} is a directory; pass the model file itself. {_DOWNLOAD_HINT}")
    data = _read_file(path)
    try:
        return _build(data, path)
    finally:
        if hasattr(data, "close"):  # NpzFile
            data.close()


def _build(data, path: str) -> BodyModel:
    kintree = _array(data, "kintree_table", path, 2, integer=True)
    if kintree.shape[0] != 2:
        raise ValueError(f"{path}: key 'kintree_table' has shape {kintree.shape}, expected (2, J)")
    n_j = kintree.shape[1]
    if n_j not in KIND_BY_JOINTS:
        raise ValueError(
            f"{path}: key 'kintree_table' describes {n_j} joints; a body model has 24 (SMPL), "
            "52 (SMPL-H) or 55 (SMPL-X) (MANO hands and FLAME heads are not body models)"
        )
    kind = KIND_BY_JOINTS[n_j]
    parents = (-1,) + tuple(int(p) for p in kintree[0, 1:])
    for j, p in enumerate(parents[1:], 1):
        if not 0 <= p < j:
            raise ValueError(f"{path}: key 'kintree_table' gives joint {j} the parent {p}; "
                             "expected a parent index in [0, j)")

    v_template = _array(data, "v_template", path, 2)
    n_v = v_template.shape[0]
    _expect_shape(v_template, (n_v, 3), "v_template", path, "V vertices x 3")
    why = f"V = {n_v} vertices from 'v_template', J = {n_j} joints from 'kintree_table'"
    shapedirs = _array(data, "shapedirs", path, 3)
    if shapedirs.shape[:2] != (n_v, 3) or shapedirs.shape[2] < 1:
        raise ValueError(f"{path}: key 'shapedirs' has shape {shapedirs.shape}, expected "
                         f"({n_v}, 3, B >= 1) ({why})")
    posedirs = _array(data, "posedirs", path, 3)
    _expect_shape(posedirs, (n_v, 3, 9 * (n_j - 1)), "posedirs", path, why)
    j_regressor = _array(data, "J_regressor", path, 2)
    _expect_shape(j_regressor, (n_j, n_v), "J_regressor", path, why)
    weights = _array(data, "weights", path, 2)
    _expect_shape(weights, (n_v, n_j), "weights", path, why)
    faces = _array(data, "f", path, 2, integer=True)
    if faces.shape[1:] != (3,) or faces.size == 0 or faces.min() < 0 or faces.max() >= n_v:
        raise ValueError(f"{path}: key 'f' must be (F, 3) vertex ids in [0, {n_v}), found shape "
                         f"{faces.shape}" + (f", ids {faces.min()}..{faces.max()}" if faces.size else ""))

    n_b = shapedirs.shape[2]
    if kind == "smplx":  # same split as smplx.SMPLX
        split = 300 if n_b >= 400 else min(10, n_b)
        shapedirs, expr_dirs = shapedirs[:, :, :split], shapedirs[:, :, split:]
    else:
        expr_dirs = np.zeros((n_v, 3, 0))
    if kind == "smpl":
        hand_mean = np.zeros((0, 3))
    else:
        means = []
        for key in ("hands_meanl", "hands_meanr"):
            if key in data:
                m = _array(data, key, path, 1)
                _expect_shape(m, (45,), key, path, "15 hand joints x 3 axis-angle")
            else:
                m = np.zeros(45)
            means.append(m.reshape(15, 3))
        hand_mean = np.concatenate(means, 0)

    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    return BodyModel(
        v_template=f32(v_template),
        shapedirs=f32(shapedirs),
        posedirs=f32(posedirs.reshape(n_v * 3, -1).T),
        J_regressor=f32(j_regressor),
        weights=f32(weights),
        faces=jnp.asarray(faces, jnp.int32),
        expr_dirs=f32(expr_dirs),
        hand_mean=f32(hand_mean),
        parents=parents,
        kind=kind,
        path=path,
    )


# --------------------------------------------------------------------------------------------
# Posing


def _pose_matrices(pose, n_j: int, path: str):
    """Local rotations as (..., J, 3, 3) matrices, (..., J, 3) or (..., J * 3) axis-angle."""
    pose = jnp.asarray(pose, jnp.float32)
    if pose.ndim >= 3 and pose.shape[-3:] == (n_j, 3, 3):
        return pose
    if pose.ndim >= 2 and pose.shape[-2:] == (n_j, 3):
        return axis_angle_to_matrix(pose)
    if pose.ndim >= 1 and pose.shape[-1] == 3 * n_j:
        return axis_angle_to_matrix(pose.reshape(pose.shape[:-1] + (n_j, 3)))
    raise ValueError(
        f"pose has shape {pose.shape}; the model {path!r} has {n_j} joints, so expected "
        f"(..., {n_j}, 3, 3) rotation matrices or (..., {n_j}, 3) / (..., {3 * n_j}) axis-angle"
    )


def _rigid_chain(rot, j_rest, parents):
    """Forward kinematics. rot: (..., J, 3, 3) local; j_rest: (..., J, 3) rest joint positions.

    -> (global_rot (..., J, 3, 3), posed joints (..., J, 3)) relative to the model origin.
    A ``lax.scan`` over the joints in file order (parents[j] < j) with the per-joint results in
    the carry: XLA compiles one step instead of J unrolled ones (several times faster to compile
    for 52-55 joints, and no slower on CPU).
    """
    par = np.array(parents)
    par[0] = 0
    rel = j_rest - j_rest[..., par, :]  # bone vectors at rest; row 0 unused
    rot_j = jnp.moveaxis(rot, -3, 0)  # (J, ..., 3, 3)
    rel_j = jnp.moveaxis(rel, -2, 0)
    g_rot0 = jnp.zeros_like(rot_j).at[0].set(rot_j[0])
    g_t0 = jnp.zeros_like(rel_j).at[0].set(j_rest[..., 0, :])

    def step(carry, x):
        g_rot, g_t = carry
        j, p, r, bone = x
        rp = g_rot[p]
        g_rot = g_rot.at[j].set(rp @ r)
        g_t = g_t.at[j].set(g_t[p] + jnp.einsum("...ab,...b->...a", rp, bone))
        return (g_rot, g_t), None

    xs = (jnp.arange(1, len(parents)), jnp.asarray(par[1:]), rot_j[1:], rel_j[1:])
    (g_rot, g_t), _ = lax.scan(step, (g_rot0, g_t0), xs)
    return jnp.moveaxis(g_rot, 0, -3), jnp.moveaxis(g_t, 0, -2)


def _pad_last(x, n):
    """Zero-pad the last axis of x to length n."""
    return jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, n - x.shape[-1])])


def _shaped(model: BodyModel, betas):
    betas = jnp.asarray(betas, jnp.float32)
    if betas.ndim < 1 or betas.shape[-1] > model.n_betas:
        raise ValueError(f"betas has shape {betas.shape}; the model {model.path!r} has "
                         f"{model.n_betas} shape coefficients, expected (..., n) with n <= {model.n_betas}")
    betas = _pad_last(betas, model.n_betas)
    return model.v_template + jnp.einsum("...b,vcb->...vc", betas, model.shapedirs)


def rest_joints(model: BodyModel, betas):
    """Rest-pose joints of a body shape (no translation). betas: (..., n) -> (..., J, 3).

    Row 0 is the pelvis: the offset between smplx's ``transl`` and the pelvis position.
    """
    return jnp.einsum("jv,...vc->...jc", model.J_regressor, _shaped(model, betas))


def body_model_forward(model: BodyModel, betas, pose, root, expression=None):
    """Pose the model: SMPL's blend shapes, FK and linear blend skinning, then translate.

    betas: (..., n) with n <= model.n_betas (zero-padded to n_betas).
    pose: local joint rotations over all model joints, (..., J, 3, 3) matrices, or axis-angle
        (..., J, 3) or (..., J * 3) (converted with geometry.axis_angle_to_matrix); joint order
        and parents as in the file (SMPL-H / SMPL-X: full hand rotations, i.e. smplx's
        ``flat_hand_mean=True, use_pca=False``).
    root: (..., 3) translation added to every vertex and joint after skinning: smplx's
        ``transl``, *not* the pelvis position. Whatever the pose, the pelvis joint lands at
        ``J_regressor[0] @ v_shaped + root`` (v_shaped = template + shape blend shapes; the root
        rotation turns the body about its rest pelvis); to put the pelvis at p, pass
        ``root = p - rest_joints(model, betas)[..., 0, :]``.
    expression: (..., m) SMPL-X expression coefficients, m <= model.n_expression (None = zeros).
    Leading axes of betas, pose and root broadcast. jit / vmap / grad friendly. The skinning
    transforms take 36 V bytes per frame (250 kB for SMPL): chunk very long sequences.
    -> (vertices (..., V, 3), joints (..., J, 3)) in m, float32.
    """
    n_j = model.n_joints
    root = jnp.asarray(root, jnp.float32)
    if root.ndim < 1 or root.shape[-1] != 3:
        raise ValueError(f"root has shape {root.shape}, expected (..., 3)")
    v_shaped = _shaped(model, betas)  # shape blend shapes
    rot = _pose_matrices(pose, n_j, model.path)
    batch = jnp.broadcast_shapes(v_shaped.shape[:-2], rot.shape[:-3], root.shape[:-1])
    if expression is not None:
        expression = jnp.asarray(expression, jnp.float32)
        n_e = model.n_expression
        if expression.ndim < 1 or expression.shape[-1] > n_e:
            raise ValueError(f"expression has shape {expression.shape}; the model {model.path!r} "
                             f"has {n_e} expression coefficients, expected (..., m) with m <= {n_e}")
        expression = _pad_last(expression, n_e)
        v_shaped = v_shaped + jnp.einsum("...e,vce->...vc", expression, model.expr_dirs)
        batch = jnp.broadcast_shapes(batch, expression.shape[:-1])
    v_shaped = jnp.broadcast_to(v_shaped, batch + v_shaped.shape[-2:])
    j_rest = jnp.einsum("jv,...vc->...jc", model.J_regressor, v_shaped)  # from the shaped template
    rot = jnp.broadcast_to(rot, batch + rot.shape[-3:])

    # pose blend shapes from (R_j - I) of all non-root joints
    feature = (rot[..., 1:, :, :] - jnp.eye(3, dtype=jnp.float32)).reshape(batch + (9 * (n_j - 1),))
    v_posed = v_shaped + (feature @ model.posedirs).reshape(batch + (model.n_vertices, 3))

    # FK, then skin with the transforms relative to the rest pose: x -> G (x - j_rest) + j_posed
    g_rot, joints = _rigid_chain(rot, j_rest, model.parents)
    a_t = joints - jnp.einsum("...jab,...jb->...ja", g_rot, j_rest)
    m_rot = jnp.einsum("vj,...jab->...vab", model.weights, g_rot)
    m_t = jnp.einsum("vj,...ja->...va", model.weights, a_t)
    vertices = jnp.einsum("...vab,...vb->...va", m_rot, v_posed) + m_t
    return vertices + root[..., None, :], joints + root[..., None, :]


# --------------------------------------------------------------------------------------------
# Joint and vertex selections


def smpl24_joint_indices(kind: str) -> tuple:
    """Indices into a model's joints that give the 24 SMPL joints (body.JOINT_NAMES order).

    SMPL: 0..23. SMPL-H / SMPL-X: joints 0..21 are the SMPL body joints; SMPL's left_hand /
    right_hand (22, 23) are taken as left_middle1 / right_middle1 (SMPL-H 25 / 40, SMPL-X 28 / 43),
    the base of the middle finger, which SMPL's hand joint approximates.
    """
    if kind not in _SMPL24_FROM:
        raise ValueError(f"unknown body-model kind {kind!r}; expected one of {sorted(_SMPL24_FROM)}")
    return _SMPL24_FROM[kind]


def smpl24_joints(model: BodyModel, joints):
    """joints: (..., model.n_joints, 3) from body_model_forward -> (..., 24, 3) SMPL joints."""
    joints = jnp.asarray(joints)
    if joints.ndim < 2 or joints.shape[-2:] != (model.n_joints, 3):
        raise ValueError(f"joints has shape {joints.shape}, expected (..., {model.n_joints}, 3) "
                         f"for the {model.kind} model {model.path!r}")
    return joints[..., np.array(smpl24_joint_indices(model.kind)), :]


def imu_vertex_positions(vertices, vertex_ids=None):
    """Body-IMU positions from a posed mesh. vertices: (..., V, 3) -> (..., 6, 3).

    vertex_ids: 6 vertex ids in body.IMU_NAMES order; default body.IMU_VERTICES, which are SMPL
    topology ids (V = 6890, shared by SMPL-H). SMPL-X meshes (10475 vertices) need an explicit
    map, e.g. through the SMPL-X -> SMPL correspondence published with SMPL-X.
    """
    vertices = jnp.asarray(vertices)
    if vertices.ndim < 2 or vertices.shape[-1] != 3:
        raise ValueError(f"vertices has shape {vertices.shape}, expected (..., V, 3)")
    n_v = vertices.shape[-2]
    if vertex_ids is None:
        if n_v != SMPL_N_VERTICES:
            raise ValueError(
                f"body.IMU_VERTICES are SMPL-topology vertex ids (SMPL / SMPL-H meshes, "
                f"{SMPL_N_VERTICES} vertices); this mesh has {n_v} vertices"
                + (" (SMPL-X)" if n_v == SMPLX_N_VERTICES else "")
                + ": pass vertex_ids=(6 ids in body.IMU_NAMES order) for this topology"
            )
        vertex_ids = IMU_VERTICES
    ids = np.asarray(vertex_ids)
    if ids.shape != (6,) or ids.dtype.kind not in "iu" or ids.min() < 0 or ids.max() >= n_v:
        raise ValueError(f"vertex_ids must be 6 integer ids in [0, {n_v}), got {vertex_ids!r}")
    return vertices[..., ids, :]
