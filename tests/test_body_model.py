"""imuhoi_jax.model.body_model against the smplx package (torch), on random model files in the real
key layout (tests/body_model_fixtures.py): .npz, python-2 chumpy .pkl, chumpy-free .pkl."""

from __future__ import annotations

import os
import pickle
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
from body_model_fixtures import FakeCh, Py2Pickler, random_model_arrays, write_random_model  # noqa: E402

from imuhoi_jax.model import body_model as bm  # noqa: E402
from imuhoi_jax.model.body import IMU_VERTICES  # noqa: E402
from imuhoi_jax.geometry import axis_angle_to_matrix  # noqa: E402

smplx = pytest.importorskip("smplx")
torch = pytest.importorskip("torch")
from smplx.joint_names import JOINT_NAMES as SMPLX_JOINT_NAMES  # noqa: E402
from smplx.joint_names import SMPLH_JOINT_NAMES  # noqa: E402
from smplx.utils import Struct  # noqa: E402

TOL_M = 1e-5  # float32 here and in smplx; observed differences are ~5e-7 m
N = 3  # batch of random frames
N_BETAS_USED = 10
SEEDS = {"smpl": 0, "smplh": 1, "smplx": 2}
_FWD = jax.jit(bm.body_model_forward)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Full-size random models; the same seed per kind in every format -> same arrays."""
    d = tmp_path_factory.mktemp("body_models")
    for sub in ("smpl_dir", "smplh_dir", "smplx_dir"):
        (d / sub).mkdir()
    out = {
        ("smpl", "npz"): d / "smpl.npz",
        ("smpl", "pkl"): d / "basicModel_neutral_lbs_10_207_0_v1.0.0.pkl",
        ("smpl", "pkl_clean"): d / "smpl_dir" / "SMPL_NEUTRAL.pkl",  # smplx's folder naming
        ("smplh", "npz"): d / "smplh_dir" / "SMPLH_MALE.npz",
        ("smplh", "pkl"): d / "SMPLH_male.pkl",
        ("smplx", "npz"): d / "smplx_dir" / "SMPLX_NEUTRAL.npz",
    }
    raw = {}
    for (kind, fmt), path in out.items():
        raw[kind] = write_random_model(path, kind, fmt, seed=SEEDS[kind])
    assert "chumpy" not in sys.modules  # writing needs no chumpy either
    return {"paths": out, "raw": raw}


def _inputs(kind, n_joints, seed=10):
    rng = np.random.default_rng(seed + n_joints)
    return (
        rng.normal(0.0, 1.0, (N, N_BETAS_USED)).astype(np.float32),
        rng.normal(0.0, 0.6, (N, n_joints, 3)).astype(np.float32),
        rng.normal(0.0, 1.0, (N, 3)).astype(np.float32),
        rng.normal(0.0, 1.0, (N, 10)).astype(np.float32),  # SMPL-X expression
    )


def _smplx_reference(kind, fmt, path, raw, betas, aa, transl, expr, flat_hand_mean=True):
    """smplx output (vertices, first J joints); smplx reads the file itself where it can."""
    T = torch.tensor
    common = dict(num_betas=N_BETAS_USED, batch_size=N)
    by_file = fmt in ("pkl_clean",) or (kind != "smpl" and fmt == "npz")
    src = dict(model_path=str(path.parent)) if by_file else dict(model_path=str(path), data_struct=Struct(**raw))
    kw = dict(betas=T(betas), global_orient=T(aa[:, 0]), body_pose=T(aa[:, 1:22 if kind != "smpl" else 24].reshape(N, -1)),
              transl=T(transl))  # fmt: skip
    if kind == "smpl":
        model = smplx.SMPL(gender="neutral", **src, **common)
    elif kind == "smplh":
        model = smplx.SMPLH(gender="male", ext="npz", use_pca=False, flat_hand_mean=flat_hand_mean, **src, **common)
        kw.update(left_hand_pose=T(aa[:, 22:37].reshape(N, -1)), right_hand_pose=T(aa[:, 37:52].reshape(N, -1)))
    else:
        model = smplx.SMPLX(gender="neutral", ext="npz", use_pca=False, flat_hand_mean=True,
                            num_expression_coeffs=10, model_path=str(path.parent), **common)
        kw.update(jaw_pose=T(aa[:, 22]), leye_pose=T(aa[:, 23]), reye_pose=T(aa[:, 24]), expression=T(expr),
                  left_hand_pose=T(aa[:, 25:40].reshape(N, -1)), right_hand_pose=T(aa[:, 40:55].reshape(N, -1)))
    with torch.no_grad():
        out = model(**kw)
    return out.vertices.numpy(), out.joints.numpy()[:, : aa.shape[1]]


@pytest.mark.parametrize(
    "kind,fmt",
    [("smpl", "npz"), ("smpl", "pkl"), ("smpl", "pkl_clean"), ("smplh", "npz"), ("smplh", "pkl"), ("smplx", "npz")],
)
def test_forward_matches_smplx(files, kind, fmt):
    path, raw = files["paths"][(kind, fmt)], files["raw"][kind]
    model = bm.load_body_model(path)
    assert model.kind == kind and model.n_joints == {"smpl": 24, "smplh": 52, "smplx": 55}[kind]
    betas, aa, transl, expr = _inputs(kind, model.n_joints)
    v_ref, j_ref = _smplx_reference(kind, fmt, path, raw, betas, aa, transl, expr)
    kw = dict(expression=expr) if kind == "smplx" else {}
    v, j = _FWD(model, betas, aa, transl, **kw)
    assert v.shape == (N, raw["v_template"].shape[0], 3) and j.shape == (N, model.n_joints, 3)
    np.testing.assert_allclose(np.asarray(v), v_ref, rtol=0, atol=TOL_M)
    np.testing.assert_allclose(np.asarray(j), j_ref, rtol=0, atol=TOL_M)
    # the test is not vacuous: the pose, shape and translation all move the mesh by far more
    assert np.abs(v_ref - raw["v_template"][None]).max() > 100 * TOL_M


def test_formats_load_the_same_arrays(files):
    """npz, python-2 chumpy pkl and clean pkl of one model give identical float32 arrays."""
    for kind, formats in (("smpl", ("npz", "pkl", "pkl_clean")), ("smplh", ("npz", "pkl"))):
        raw = files["raw"][kind]
        models = [bm.load_body_model(files["paths"][(kind, f)]) for f in formats]
        n_v, n_j = raw["v_template"].shape[0], raw["kintree_table"].shape[1]
        for m in models:
            assert m.parents == (-1,) + tuple(int(p) for p in raw["kintree_table"][0, 1:])
            np.testing.assert_array_equal(np.asarray(m.J_regressor), raw["J_regressor"].astype(np.float32))
            np.testing.assert_array_equal(np.asarray(m.v_template), raw["v_template"].astype(np.float32))
            np.testing.assert_array_equal(np.asarray(m.weights), raw["weights"].astype(np.float32))
            np.testing.assert_array_equal(np.asarray(m.shapedirs), raw["shapedirs"].astype(np.float32))
            np.testing.assert_array_equal(
                np.asarray(m.posedirs), raw["posedirs"].reshape(n_v * 3, 9 * (n_j - 1)).T.astype(np.float32))
            np.testing.assert_array_equal(np.asarray(m.faces), raw["f"].astype(np.int32))
            if kind == "smplh":
                np.testing.assert_array_equal(
                    np.asarray(m.hand_mean),
                    np.concatenate([raw["hands_meanl"], raw["hands_meanr"]]).reshape(30, 3).astype(np.float32))
    assert "chumpy" not in sys.modules  # the stand-in never imports chumpy


def test_smplh_matrix_pose_and_hand_mean(files):
    """Rotation-matrix pose == axis-angle pose; hand_mean reproduces flat_hand_mean=False."""
    path, raw = files["paths"][("smplh", "npz")], files["raw"]["smplh"]
    model = bm.load_body_model(path)
    betas, aa, transl, expr = _inputs("smplh", 52, seed=20)
    rot = np.asarray(axis_angle_to_matrix(aa))
    for pose in (aa, aa.reshape(N, -1), rot):  # (N, J, 3), (N, J * 3), (N, J, 3, 3)
        np.testing.assert_allclose(np.asarray(bm._pose_matrices(pose, 52, "m")), rot, atol=1e-6)
    # smplx with flat_hand_mean=False adds the file's hand mean to the given hand pose
    v_ref, j_ref = _smplx_reference("smplh", "npz", path, raw, betas, aa, transl, expr, flat_hand_mean=False)
    aa_mean = aa.copy()
    aa_mean[:, 22:] += np.asarray(model.hand_mean)
    v, j = _FWD(model, betas, aa_mean, transl)
    np.testing.assert_allclose(np.asarray(v), v_ref, rtol=0, atol=TOL_M)
    np.testing.assert_allclose(np.asarray(j), j_ref, rtol=0, atol=TOL_M)


def test_root_is_smplx_transl_and_pelvis_rest(files):
    """root is added to everything; the pelvis sits at J_regressor[0] @ v_shaped + root."""
    model = bm.load_body_model(files["paths"][("smpl", "npz")])
    raw = files["raw"]["smpl"]
    betas, aa, transl, _ = _inputs("smpl", 24)  # the shapes of test_forward_matches_smplx: no recompile
    v_shaped = raw["v_template"] + np.einsum("vcb,nb->nvc", raw["shapedirs"], betas.astype(np.float64))
    pelvis = np.einsum("v,nvc->nc", raw["J_regressor"][0], v_shaped)
    _, j = _FWD(model, betas, aa, transl)  # any pose: the root rotation turns about the pelvis
    np.testing.assert_allclose(np.asarray(j[:, 0]), pelvis + transl, rtol=0, atol=TOL_M)
    np.testing.assert_allclose(np.asarray(bm.rest_joints(model, betas)[:, 0]), pelvis, rtol=0, atol=TOL_M)
    zero = np.zeros_like(aa)
    v0, _ = _FWD(model, betas, zero, np.zeros_like(transl))
    v1, _ = _FWD(model, betas, zero, transl)
    np.testing.assert_allclose(np.asarray(v1 - v0), np.broadcast_to(transl[:, None], v0.shape), rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(v0), v_shaped, rtol=0, atol=TOL_M)  # zero pose = shaped template


def test_jit_no_retrace_and_vmap_grad(tmp_path):
    path = tmp_path / "small.npz"
    write_random_model(path, "smpl", "npz", seed=3, n_vertices=300)
    model = bm.load_body_model(path)
    traces = [0]

    def f(m, betas, pose, root):
        traces[0] += 1
        return bm.body_model_forward(m, betas, pose, root)

    jf = jax.jit(f)
    rng = np.random.default_rng(0)
    args = lambda: (rng.normal(size=(4, 10)).astype(np.float32), rng.normal(0, 0.5, (4, 24, 3)).astype(np.float32),
                    rng.normal(size=(4, 3)).astype(np.float32))  # fmt: skip
    b, p, r = args()
    v_batched, _ = jf(model, b, p, r)
    jf(model, *args())
    jf(bm.load_body_model(path), *args())  # a re-loaded model has the same treedef
    assert traces[0] == 1

    v_vmapped, _ = jax.jit(jax.vmap(bm.body_model_forward, in_axes=(None, 0, 0, 0)))(model, b, p, r)
    np.testing.assert_allclose(np.asarray(v_vmapped), np.asarray(v_batched), atol=1e-6)

    # vertices are affine in betas for a fixed pose, so a central difference is exact up to rounding
    w = jnp.asarray(rng.normal(size=(300, 3)), jnp.float32)
    loss = jax.jit(jax.value_and_grad(lambda beta: jnp.sum(bm.body_model_forward(model, beta, p[0], r[0])[0] * w)))
    g = loss(b[0])[1]
    h = 0.5
    fd = np.array([(loss(b[0] + h * e)[0] - loss(b[0] - h * e)[0]) / (2 * h) for e in np.eye(10, dtype=np.float32)])
    assert np.all(np.isfinite(np.asarray(g)))
    np.testing.assert_allclose(np.asarray(g), fd, rtol=1e-3, atol=1e-3)


def test_smpl24_joints_and_imu_vertices(files):
    model_h = bm.load_body_model(files["paths"][("smplh", "npz")])
    joints = np.random.default_rng(0).normal(size=(2, 52, 3)).astype(np.float32)
    expect = list(range(22)) + [SMPLH_JOINT_NAMES.index("left_middle1"), SMPLH_JOINT_NAMES.index("right_middle1")]
    np.testing.assert_array_equal(np.asarray(bm.smpl24_joints(model_h, joints)), joints[:, expect])
    assert SMPLH_JOINT_NAMES[:22] == SMPLX_JOINT_NAMES[:22]
    expect_x = list(range(22)) + [SMPLX_JOINT_NAMES.index("left_middle1"), SMPLX_JOINT_NAMES.index("right_middle1")]
    assert bm.smpl24_joint_indices("smplx") == tuple(expect_x)
    assert bm.smpl24_joint_indices("smpl") == tuple(range(24))
    with pytest.raises(ValueError, match=r"\(\.\.\., 52, 3\)"):
        bm.smpl24_joints(model_h, joints[:, :24])

    verts = np.random.default_rng(1).normal(size=(2, 6890, 3)).astype(np.float32)
    np.testing.assert_array_equal(np.asarray(bm.imu_vertex_positions(verts)), verts[:, list(IMU_VERTICES)])
    verts_x = np.zeros((10475, 3), np.float32)
    with pytest.raises(ValueError, match="SMPL-X.*vertex_ids"):
        bm.imu_vertex_positions(verts_x)
    assert bm.imu_vertex_positions(verts_x, vertex_ids=(0, 1, 2, 3, 4, 5)).shape == (6, 3)


def test_reexport_from_body():
    from imuhoi_jax.model.body import BodyModel, body_model_forward, load_body_model

    assert load_body_model is bm.load_body_model and body_model_forward is bm.body_model_forward
    assert BodyModel is bm.BodyModel


# --------------------------------------------------------------------------------------------
# Errors and pickle handling (small models: V = 300)


def _small_npz(tmp_path, name="m.npz", **changes):
    arrays = random_model_arrays("smpl", seed=4, n_vertices=300)
    for k, v in changes.items():
        if v is None:
            arrays.pop(k)
        else:
            arrays[k] = v
    path = tmp_path / name
    np.savez(path, **{k: np.asarray(v) for k, v in arrays.items()})
    return path, arrays


def test_missing_file_says_where_to_get_models(tmp_path):
    missing = tmp_path / "SMPL_NEUTRAL.pkl"
    with pytest.raises(FileNotFoundError) as e:
        bm.load_body_model(missing)
    msg = str(e.value)
    for s in (str(missing), "licensed", "smpl.is.tue.mpg.de", "mano.is.tue.mpg.de", "smpl-x.is.tue.mpg.de"):
        assert s in msg


@pytest.mark.parametrize("key", ["weights", "kintree_table", "posedirs", "J_regressor", "f"])
def test_missing_key_named(tmp_path, key):
    path, _ = _small_npz(tmp_path, **{key: None})
    with pytest.raises(ValueError, match=rf"m\.npz.*'{key}'"):
        bm.load_body_model(path)


def test_wrong_shapes_named(tmp_path):
    a = random_model_arrays("smpl", seed=4, n_vertices=300)
    cases = {
        "posedirs": a["posedirs"][:, :, :-9],
        "weights": np.concatenate([a["weights"], a["weights"][:1]], 0),  # V + 1 rows: inconsistent V
        "J_regressor": a["J_regressor"][:, :-1],
        "shapedirs": a["shapedirs"][:, :2],
        "v_template": a["v_template"][:, :2],
    }
    for key, bad in cases.items():
        path, _ = _small_npz(tmp_path, name=f"bad_{key}.npz", **{key: bad})
        with pytest.raises(ValueError, match=rf"bad_{key}\.npz.*'{key}'.*shape") as e:
            bm.load_body_model(path)
        assert "expected" in str(e.value)
    kt = np.stack([np.array([2**32 - 1] + list(range(15))), np.arange(16)])  # a MANO-like tree
    path, _ = _small_npz(tmp_path, name="mano.npz", kintree_table=kt)
    with pytest.raises(ValueError, match="'kintree_table'.*16 joints"):
        bm.load_body_model(path)
    path, _ = _small_npz(tmp_path, name="nan.npz", v_template=np.full((300, 3), np.nan))
    with pytest.raises(ValueError, match="'v_template'.*non-finite"):
        bm.load_body_model(path)


def test_bad_inputs_to_forward(tmp_path):
    path, _ = _small_npz(tmp_path)
    model = bm.load_body_model(path)
    with pytest.raises(ValueError, match="24 joints"):
        bm.body_model_forward(model, np.zeros(10), np.zeros((22, 3)), np.zeros(3))
    with pytest.raises(ValueError, match="betas.*n <= 10"):
        bm.body_model_forward(model, np.zeros(11), np.zeros((24, 3)), np.zeros(3))


def test_py2_protocol0_pickle_and_sparse_variants(tmp_path):
    """Protocol-0 python-2 pickle (the old cPickle default) and csr / coo J_regressors load."""
    path = tmp_path / "p0.pkl"
    raw = write_random_model(path, "smpl", "pkl", seed=5, n_vertices=300, protocol=0)
    assert open(path, "rb").read(4) == b"(dp0"  # text protocol, as the published SMPL files
    m = bm.load_body_model(path)
    np.testing.assert_array_equal(np.asarray(m.J_regressor), raw["J_regressor"].astype(np.float32))
    np.testing.assert_array_equal(np.asarray(m.shapedirs), raw["shapedirs"].astype(np.float32))
    assert "chumpy" not in sys.modules

    scipy_sparse = pytest.importorskip("scipy.sparse")
    jr = raw["J_regressor"].copy()
    for make in (scipy_sparse.csr_matrix, scipy_sparse.coo_matrix, scipy_sparse.csc_array):
        p = tmp_path / f"{make.__name__}.pkl"
        with open(p, "wb") as fh:
            pickle.dump(dict(raw, J_regressor=make(jr)), fh)
        np.testing.assert_array_equal(np.asarray(bm.load_body_model(p).J_regressor), jr.astype(np.float32))


class _Evil:
    def __reduce__(self):
        return (os.getcwd, ())


def test_pickle_refuses_foreign_globals_and_chumpy_expressions(tmp_path):
    raw = random_model_arrays("smpl", seed=6, n_vertices=300)
    p = tmp_path / "evil.pkl"
    with open(p, "wb") as fh:
        pickle.dump(dict(raw, extra=_Evil()), fh)
    with pytest.raises(ValueError, match=r"evil\.pkl.*getcwd"):
        bm.load_body_model(p)

    expr = FakeCh(raw["shapedirs"])
    expr.__dict__["a"] = expr.__dict__.pop("x")  # a chumpy op node: terms, no value under 'x'
    p = tmp_path / "expr.pkl"
    with open(p, "wb") as fh:
        Py2Pickler(fh, protocol=2).dump(dict(raw, shapedirs=expr))
    with pytest.raises(ValueError, match="'shapedirs'.*chumpy expression"):
        bm.load_body_model(p)

    p = tmp_path / "list.pkl"
    with open(p, "wb") as fh:
        pickle.dump([1, 2], fh)
    with pytest.raises(ValueError, match="dict"):
        bm.load_body_model(p)
    p.write_bytes(b"not a model")
    with pytest.raises(ValueError, match=r"list\.pkl"):
        bm.load_body_model(p)


def test_smplx_shape_expression_split(tmp_path):
    """smplx's split of SMPL-X shapedirs: >= 400 columns -> 300 betas + rest; else 10 + rest."""
    for n_cols, n_betas, n_expr in ((400, 300, 100), (20, 10, 10)):
        path = tmp_path / f"x{n_cols}.npz"
        raw = write_random_model(path, "smplx", "npz", seed=7, n_vertices=300, n_betas=n_cols)
        m = bm.load_body_model(path)
        assert (m.kind, m.n_joints, m.n_betas, m.n_expression) == ("smplx", 55, n_betas, n_expr)
        np.testing.assert_array_equal(np.asarray(m.expr_dirs), raw["shapedirs"][:, :, n_betas:].astype(np.float32))
