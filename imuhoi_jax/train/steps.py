"""The per-stage programs of ``train.train``, for any model family (``imuhoi_jax.model.family``):
``stage_losses``, the jitted step and validation loss of a stage (``_stage_fns``), which leaves
learn (``stage_labels_fn``: the family's subtrees, ``StageConfig.train_only``, the family's
always-frozen leaves) and loading subtrees of existing weights (``init_from``).
"""

from __future__ import annotations

import functools
import json

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax.train import distributed as D
from imuhoi_jax.io.checkpoint import load_weights
from imuhoi_jax.model import family as F
from imuhoi_jax.train.optim import make_optimizer, stage_labels
from imuhoi_jax.train.config import StageConfig, TrainConfig


def stage_losses(params, mcfg, tcfg: TrainConfig, stage: str, batch, key):
    """All loss terms of ``stage`` on one batch. mcfg: the config object of any family
    (``model.ModelConfig``, ``baselines.BaselineConfig``). key None: no augmentation.
    -> (total, dict of unweighted terms)."""
    fam = F.family_of(mcfg)
    if stage not in fam.stages(mcfg):
        raise ValueError(f"stage {stage!r} does not apply to this {fam.name} model (stages: {fam.stages(mcfg)})")
    return fam.stage_loss(params, mcfg, tcfg, stage, batch, key)


def validation_terms(params, mcfg, tcfg: TrainConfig, batch) -> dict:
    """Every stage's loss-term groups of ``mcfg``'s family on one batch, without augmentation.
    -> {group: {term: value}}."""
    return F.family_of(mcfg).validation_terms(params, mcfg, tcfg, batch)


def loss_weights(fam, tcfg: TrainConfig) -> dict:
    """{term: weight}: ``tcfg.weights`` over the family's defaults of its own terms."""
    return {**fam.extra_weights, **tcfg.weights}


def _train_only(labels, paths):
    """Labels with every leaf "frozen" except those under the "top/key/..." ``paths`` (which keep
    their stage's label). A path that names no subtree is a ValueError."""
    out = jax.tree.map(lambda _: "frozen", labels)
    for path in paths:
        keys = path.split("/")
        src, dst = labels, out
        for k in keys[:-1]:
            if not isinstance(src, dict) or k not in src:
                raise ValueError(f"StageConfig.train_only: {path!r} names no parameter subtree")
            src, dst = src[k], dst[k]
        if not isinstance(src, dict) or keys[-1] not in src:
            raise ValueError(f"StageConfig.train_only: {path!r} names no parameter subtree")
        dst[keys[-1]] = src[keys[-1]]
    return out


def _freeze(labels, paths):
    """Labels with the "top/leaf" ``paths`` frozen where the parameters have them."""
    for path in paths:
        top, leaf = path.split("/")
        if top in labels and leaf in labels[top]:
            labels[top] = {**labels[top], leaf: jax.tree.map(lambda _: "frozen", labels[top][leaf])}
    return labels


def stage_labels_fn(mcfg, sc: StageConfig, stage: str):
    """params -> the "train" / "frozen" labels of ``stage`` (``optim.make_optimizer``)."""
    fam = F.family_of(mcfg)
    trainable = fam.stage_subtrees(mcfg, stage)
    frozen = fam.frozen_leaves(mcfg)

    def labels(params):
        lab = stage_labels(params, trainable)
        if sc.train_only:
            lab = _train_only(lab, sc.train_only)
        return _freeze(lab, frozen)

    return trainable, labels


@functools.lru_cache(maxsize=16)
def _stage_fns(mcfg, tcfg_json: str, stage: str, mesh=None, val_sharded: bool = False):
    """(tx, jitted train step, validation loss ``val_fn(params, batch) -> float``) of one stage,
    cached so that a process that trains the same config twice (resume after a kill, tests)
    compiles each stage once; a family's stages share one validation program.

    mesh: None (plain jit) or the data mesh: the state is replicated, the batch sharded along the
    mesh (the validation batch too when ``val_sharded``, else replicated)."""
    import optax

    fam = F.family_of(mcfg)
    tcfg = TrainConfig.from_dict(json.loads(tcfg_json))
    sc = tcfg.stages[stage]
    trainable, labels = stage_labels_fn(mcfg, sc, stage)
    tx = make_optimizer(None, trainable, sc.lr, tcfg.weight_decay, sc.milestones, clip_norm=tcfg.clip_norm, labels=labels)

    def step(state, batch):
        key, sub = jax.random.split(jax.random.wrap_key_data(state["rng"]))
        (loss, terms), grads = jax.value_and_grad(
            lambda p: stage_losses(p, mcfg, tcfg, stage, batch, sub), has_aux=True)(state["params"])  # fmt: skip
        updates, opt_state = tx.update(grads, state["opt_state"], state["params"])
        params = optax.apply_updates(state["params"], updates)
        new = dict(state, params=params, opt_state=opt_state, step=state["step"] + 1, rng=jax.random.key_data(key))
        return new, loss, terms

    # model.compiler_options() measured slower for this step (experiments/results/bench_model.md; the
    # scratch script: git show 8a75a6e:experiments/speed/train_step_options.py), so it keeps XLA's defaults
    step_fn = _jit_sharded(step, mesh, True)
    terms_fn = _validation_program(mcfg, tcfg_json, mesh, val_sharded)
    w = loss_weights(fam, tcfg)
    groups_of_stage = fam.stage_groups(mcfg, stage)

    def val_fn(params, batch):
        groups = terms_fn(params, batch)
        return float(sum(w[k] * float(D.to_host(v)) for g in groups_of_stage for k, v in groups[g].items()))

    return tx, step_fn, val_fn


def _jit_sharded(f, mesh, batch_sharded: bool):
    """jit of ``f(params, batch)``: plain, or with replicated params and a sharded (or replicated) batch."""
    if mesh is None:
        return jax.jit(f)
    repl, data = D.replicated(mesh), D.batch_sharding(mesh)
    return jax.jit(f, in_shardings=(repl, data if batch_sharded else repl), out_shardings=repl)


@functools.lru_cache(maxsize=8)
def _validation_program(mcfg, tcfg_json: str, mesh=None, val_sharded: bool = False):
    """Jitted ``validation_terms`` of one training config, shared by the family's stages."""
    tcfg = TrainConfig.from_dict(json.loads(tcfg_json))
    return _jit_sharded(lambda p, b: validation_terms(p, mcfg, tcfg, b), mesh, val_sharded)


# ------------------------------------------------------------------------------ init_from
# leaves a warm start may lack (new fixed parameters of a switch; they keep their initial values)
WARM_START_NEW_LEAVES = ("inertial_weight", "phys_weight")


def _warm_start(target, src, where: str):
    """``src`` in the structure of ``target``: equal shapes are copied; a Linear weight (out, in)
    whose source has fewer inputs gets them as its first columns and zeros for the new ones (the
    new inputs then change nothing at step 0); a ``WARM_START_NEW_LEAVES`` leaf the source lacks
    keeps the target's value. Anything else is a ValueError naming the path."""
    if isinstance(target, dict):
        if not isinstance(src, dict):
            raise ValueError(f"{where}: expected a subtree, found an array")
        extra = sorted(set(src) - set(target))
        if extra:
            raise ValueError(f"{where}: the source has leaves this model lacks: {extra}")
        out = {}
        for k, v in target.items():
            if k not in src:
                if k not in WARM_START_NEW_LEAVES:
                    raise ValueError(f"{where}/{k}: missing in the source")
                out[k] = v
            else:
                out[k] = _warm_start(v, src[k], f"{where}/{k}")
        return out
    a = np.asarray(src)
    want = tuple(target.shape)
    if a.shape == want and a.dtype == target.dtype:
        return jnp.asarray(a)
    if a.ndim == 2 and len(want) == 2 and a.shape[0] == want[0] and a.shape[1] < want[1] and where.endswith("w"):
        return jnp.asarray(np.concatenate([a, np.zeros((want[0], want[1] - a.shape[1]), a.dtype)], 1))
    raise ValueError(f"{where}: shape {a.shape} ({a.dtype}) in the source, {want} ({target.dtype}) in this model")


def _init_from(params, init_from: dict):
    """Replace top-level subtrees of ``params`` by those of existing weights folders (of any
    family: ``checkpoint.load_weights``), warm-started where this model has more (``_warm_start``: new
    input columns zero, new switch leaves kept). A missing key or another tree / shape is a ValueError."""
    params = dict(params)
    for key, folder in sorted(init_from.items()):
        if key not in params:
            raise ValueError(f"init_from: {key!r} is not a parameter subtree of this model (keys: {sorted(params)})")
        src, _ = load_weights(folder)
        if key not in src:
            raise ValueError(f"init_from: the weights in {folder} have no {key!r} subtree (keys: {sorted(src)})")
        try:
            params[key] = _warm_start(params[key], src[key], key)
        except ValueError as e:
            raise ValueError(f"init_from: {key!r} in {folder} has another structure or shapes than this model's "
                             f"({e})") from None
    return params
