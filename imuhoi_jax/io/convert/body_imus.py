"""Body models for the converters: which SMPL-family file a dataset needs (``model_help``,
``resolve_body_model_file``), loading each once (``ModelCache``), and posing it over a recording
for the skeleton, the joints and the body-IMU mesh vertices (``model_motion``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from imuhoi_jax.model import body
from imuhoi_jax.io.convert.axes import rotvec_to_matrix
from imuhoi_jax.io.convert.records import SmplParams


_MODEL_NAMES = {
    "smplh": ("SMPLH_{G}.npz", "SMPLH_{G}.pkl", "smplh/{g}/model.npz", "smplh/SMPLH_{G}.pkl",
              "smplh/SMPLH_{G}.npz", "{g}/model.npz", "SMPLH_{g}.pkl", "SMPLH_{g}.npz",
              "smplh_{g}.npz", "smplh_{g}.pkl"),
    "smplx": ("SMPLX_{G}.npz", "SMPLX_{G}.pkl", "smplx/SMPLX_{G}.npz", "smplx/SMPLX_{G}.pkl",
              "smplx/{g}/model.npz"),
    "smpl": ("SMPL_{G}.pkl", "SMPL_{G}.npz", "smpl/SMPL_{G}.pkl", "basicModel_{g1}_lbs_10_207_0_v1.0.0.pkl"),
}


def model_help(dataset: str, kind: str, gender) -> str:
    """The sentence saying which body-model file(s) a dataset needs and where to get them.

    gender: 'male' | 'female' | 'neutral' or a tuple of them."""
    genders = (gender,) if isinstance(gender, str) else tuple(gender)
    site = {"smplh": "https://mano.is.tue.mpg.de (Downloads: 'Extended SMPL+H model')",
            "smplx": "https://smpl-x.is.tue.mpg.de", "smpl": "https://smpl.is.tue.mpg.de"}[kind]
    pretty = {"smplh": "SMPL-H", "smplx": "SMPL-X", "smpl": "SMPL"}[kind]
    names = {"smplh": lambda g: f"SMPLH_{g.upper()}.pkl (or smplh/{g}/model.npz)",
             "smplx": lambda g: f"SMPLX_{g.upper()}.npz", "smpl": lambda g: f"SMPL_{g.upper()}.pkl"}[kind]
    files = " and ".join(names(g) for g in genders)
    return (f"{dataset} needs the {pretty} body model ({'/'.join(genders)}) to compute joints and IMU "
            f"vertices: pass --body-model with the file {files} or a folder holding "
            f"{'them' if len(genders) > 1 else 'it'}; the files are licensed, download them from {site}.")


def resolve_body_model_file(path, kind: str, gender: str, dataset: str) -> str:
    """``--body-model`` (a file, or a folder searched for the usual file names) -> a model file.

    A file is used for every gender. In a folder the gendered file is looked up (SMPL-H:
    ``SMPLH_{GENDER}.npz|pkl``, ``smplh/{gender}/model.npz``, ...), falling back to the neutral one.
    FileNotFoundError naming the file needed and where it comes from.
    """
    p = Path(path)
    if p.is_file():
        return str(p)
    if not p.exists():
        raise FileNotFoundError(f"--body-model {p}: no such file or folder. " + model_help(dataset, kind, gender))
    genders = [gender] + (["neutral"] if gender != "neutral" else [])
    tried = []
    for g in genders:
        for pat in _MODEL_NAMES[kind]:
            rel = pat.format(G=g.upper(), g=g, g1={"male": "m", "female": "f"}.get(g, "neutral"))
            tried.append(rel)
            if (p / rel).is_file():
                return str(p / rel)
    raise FileNotFoundError(f"--body-model {p}: found none of {tried[:6]}... in this folder. "
                            + model_help(dataset, kind, gender))


class ModelCache:
    """Loads each body-model file once. ``get(gender, kind, dataset)`` -> BodyModel."""

    def __init__(self, path):
        self.path = path
        self._models = {}

    def file_for(self, gender: str, kind: str, dataset: str) -> str:
        return resolve_body_model_file(self.path, kind, gender, dataset)

    def get(self, gender: str, kinds: tuple, dataset: str):
        from imuhoi_jax.model import body_model

        f, first_err = None, None
        for kind in kinds:  # a folder: the first kind with a file for this gender
            try:
                f = self.file_for(gender, kind, dataset)
                break
            except FileNotFoundError as e:
                first_err = first_err or e
        if f is None:
            raise first_err
        if f not in self._models:
            self._models[f] = body_model.load_body_model(f)
        m = self._models[f]
        if m.kind not in kinds:
            raise ValueError(
                f"{f}: a {m.kind.upper()} model, but {dataset} stores {'/'.join(k.upper() for k in kinds)} "
                f"parameters. " + model_help(dataset, kinds[0], gender))
        return m

    def forward_fn(self, model):
        """-> (jitted chunk forward, has SMPL-topology IMU vertices); see `_chunk_forward`."""
        from imuhoi_jax.model import body_model

        key = (model.kind, model.n_vertices)
        if key not in _FORWARD_CACHE:
            _FORWARD_CACHE[key] = _chunk_forward(model.n_vertices == body_model.SMPL_N_VERTICES)
        jf, has_imu = _FORWARD_CACHE[key]
        # ``path`` is static pytree metadata: drop it so that all files of one layout (male /
        # female, every conversion in a process) share one compiled function
        return (lambda m, *a: jf(m.replace(path=""), *a)), has_imu


_FORWARD_CACHE: dict = {}


def _chunk_forward(has_imu: bool):
    """jit of (model, betas (B,), pose (c, J, 3), trans (c, 3), up_row (3,)) ->
    (SMPL-24 joints (c, 24, 3), IMU vertices (c, 6, 3) (zeros without SMPL topology),
    lowest vertex height up_row · v (c,))."""
    import jax
    import jax.numpy as jnp

    from imuhoi_jax.model import body_model

    def f(m, betas, pose, trans, up_row):
        v, j = body_model.body_model_forward(m, betas, pose, trans)
        j24 = body_model.smpl24_joints(m, j)
        iv = body_model.imu_vertex_positions(v) if has_imu else jnp.zeros(v.shape[:-2] + (6, 3))
        return j24, iv, jnp.min(v @ up_row, axis=-1)

    return jax.jit(f), has_imu


def fit_betas(betas, n: int, name: str) -> tuple:
    """Pad with zeros / truncate ``betas`` to n values. -> (betas (n,), note or None)."""
    b = np.asarray(betas, np.float64).reshape(-1)
    if b.size == n:
        return b, None
    if b.size < n:
        return np.concatenate([b, np.zeros(n - b.size)]), None
    note = f"{name}: {b.size} shape coefficients, the body model has {n}; the extra ones are dropped"
    return b[:n], note


def model_motion(cache: ModelCache, smpl: SmplParams, C, dataset: str, name: str, chunk: int = 128) -> dict:
    """Pose a SMPL-family model over a recording, in the source frame, then rotate by C.

    -> {"offsets" (24, 3) rest offsets (row 0 = (0, rest pelvis height above the lowest rest
    vertex, 0)), "pose" (T, 24, 3, 3) local
    rotations in the Y-up world (SMPL joints 0-21 from the model's, 22/23 identity), "root" (T, 3),
    "joints" (T, 24, 3) the model's SMPL-24 joints (rotated), "imu_pos" (T, 6, 3) or None,
    "min_height" (T,) lowest vertex height, "model_file", "notes"}.
    """
    from imuhoi_jax.model import body_model

    model = cache.get(smpl.gender, smpl.kinds, dataset)
    fwd, has_imu = cache.forward_fn(model)
    notes = []
    betas, note = fit_betas(smpl.betas, model.n_betas, name)
    if note:
        notes.append(note)
    pose = np.asarray(smpl.pose, np.float64)
    T, J = pose.shape[:2]
    if J == 22 and model.n_joints > 22:  # body joints only (OMOMO): the rest stay at rest
        pose = np.concatenate([pose, np.zeros((T, model.n_joints - 22, 3))], 1)
        J = model.n_joints
    if J != model.n_joints:
        raise ValueError(f"{name}: pose has {J} joints, the {model.kind} model {model.path} has {model.n_joints}")
    trans = np.asarray(smpl.trans, np.float64)
    C = np.asarray(C, np.float64)
    b32 = betas.astype(np.float32)
    # rest joints: the model's joint regression from the shaped template (what
    # body_model_forward returns for the identity pose at zero translation)
    v_shaped = np.asarray(model.v_template, np.float64) + np.asarray(model.shapedirs, np.float64) @ betas
    rest = (np.asarray(model.J_regressor, np.float64) @ v_shaped)[list(body_model.smpl24_joint_indices(model.kind))]
    parents = np.array(body.SMPL_PARENTS[1:])
    offsets = np.concatenate([rest[:1], rest[1:] - rest[parents]], 0)
    offsets[0] = (0.0, rest[0, 1] - v_shaped[:, 1].min(), 0.0)  # rest pelvis above the soles
    j24, ivs, mins = [], [], []
    for s in range(0, T, chunk):
        e = min(T, s + chunk)
        p = np.zeros((chunk, J, 3), np.float32)
        t = np.zeros((chunk, 3), np.float32)
        p[: e - s], t[: e - s] = pose[s:e], trans[s:e]
        a, b, c = fwd(model, b32, p, t, C[1].astype(np.float32))
        j24.append(np.asarray(a, np.float64)[: e - s])
        ivs.append(np.asarray(b, np.float64)[: e - s])
        mins.append(np.asarray(c, np.float64)[: e - s])
    j24 = np.concatenate(j24, 0) @ C.T
    imu_pos = np.concatenate(ivs, 0) @ C.T if has_imu else None
    if not has_imu:
        notes.append(f"{name}: {model.kind} mesh ({model.n_vertices} vertices) has no SMPL-topology "
                     "IMU vertices; body IMUs placed at joints")
    local = np.tile(np.eye(3), (T, 24, 1, 1))
    local[:, :22] = rotvec_to_matrix(pose[:, :22])
    local[:, 0] = C @ local[:, 0]
    return {"offsets": offsets, "pose": local, "root": j24[:, 0], "joints": j24, "imu_pos": imu_pos,
            "min_height": np.concatenate(mins, 0), "model_file": model.path, "notes": notes}
