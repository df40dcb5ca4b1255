"""One interface for every model family: what training, weights loading and evaluation ask a model.

A family is a :class:`ModelFamily`, a frozen record of plain functions, defined by a module-level
``FAMILY`` object: IMU-HOI in ``imuhoi_jax.model.imuhoi_family``, the baselines (the "*" models and the
plug-in study) in ``imuhoi_jax.model.baselines.pipeline``. ``FAMILIES`` names each by its entry point
(``"module:attribute"``), imported only when asked for, so that the training loop and evaluation
import no family's code (docs/baselines.md: how to add one).

A family's name is also the key of its own entry in a saved config (``config.json`` of a weights
folder, ``TrainConfig``): ``{"model": {...}}`` is IMU-HOI, ``{"model": {...}, "baseline": {...}}``
a baseline. ``family_of(cfg)`` picks the family of a config object by its ``family`` attribute
(IMU-HOI's ``model.ModelConfig`` has none: the default).

    fam = family_of(cfg)
    params = fam.init_params(jax.random.PRNGKey(0), cfg)
    total, terms = fam.stage_loss(params, cfg, tcfg, "1", batch, key)   # batch: sampler windows
    s1, body, root, objects = fam.eval_parts(params, cfg, x, init)      # one sequence
"""

from __future__ import annotations

import dataclasses
import importlib
import json
from typing import Callable

DEFAULT = "imuhoi"
FAMILIES = {
    "imuhoi": "imuhoi_jax.model.imuhoi_family:FAMILY",
    "baseline": "imuhoi_jax.model.baselines.pipeline:FAMILY",
}


@dataclasses.dataclass(frozen=True)
class ModelFamily:
    """The functions a model family implements. ``cfg`` is the family's config object, ``tcfg`` a
    ``train.TrainConfig`` (its loss switches and weights), ``batch`` a sampler batch of windows
    (B, W, ...) with ``mask`` (B, W), ``x``/``init`` one sequence's ``inputs.Inputs``/``InitState``.

    name: the registry key (and the config key of a saved non-default family).
    extra_weights: {loss term: default weight} of terms only this family has (``TrainConfig.weights``
      may override them; IMU-HOI's are ``train.DEFAULT_WEIGHTS``).
    config_from_meta(meta) -> cfg: from a saved ``{"model": ..., name: ...}`` dict; ``meta_of(cfg)``
      is its inverse.
    init_params(key, cfg) -> params: random parameters, a dict of top-level subtrees.
    stages(cfg) -> the trainable stages, in the order they run; ``default_stages(cfg, init_from)``
      the curriculum a run with those subtrees loaded trains.
    stage_subtrees(cfg, stage) -> top-level keys that learn in ``stage`` (the rest stays frozen
      bit-exactly: ``optim.make_optimizer``); ``frozen_leaves(cfg)`` -> "top/leaf" paths never trained.
    stage_loss(params, cfg, tcfg, stage, batch, key) -> (weighted total, {term: unweighted value});
      key None: no augmentation.
    validation_terms(params, cfg, tcfg, batch) -> {group: {term: value}}, no augmentation: every
      stage's validation from one program; ``stage_groups(cfg, stage)`` the groups a stage sums.
    after_stage(params, cfg, tcfg, stage, val_batches) -> (params, log record or None): a fit once
      a stage ended (IMU-HOI: the contact temperature after Stage I).
    eval_parts(params, cfg, x, init) -> (s1 dict with ``contact_prob`` or None, body dict with
      ``joints_rel`` (T, 24, 3) and ``global_rot`` (T, 24, 3, 3), predicted root (T, 3),
      objects(root) -> {head: obj_pos (T, 3)}): what ``evaluate`` needs of one sequence.
    heads(cfg) -> the object heads it predicts (``eval_parts``' keys); ``has_translation(cfg)``:
      whether it learns the root translation.
    """

    name: str
    extra_weights: dict
    config_from_meta: Callable
    meta_of: Callable
    init_params: Callable
    stages: Callable
    default_stages: Callable
    stage_subtrees: Callable
    frozen_leaves: Callable
    stage_loss: Callable
    validation_terms: Callable
    stage_groups: Callable
    after_stage: Callable
    eval_parts: Callable
    heads: Callable
    has_translation: Callable


INTERFACE = tuple(f.name for f in dataclasses.fields(ModelFamily))


def get(name: str) -> ModelFamily:
    """The registered family ``name`` (its module imported on first use)."""
    if name not in FAMILIES:
        raise ValueError(f"model family {name!r} is not registered (families: {sorted(FAMILIES)})")
    module, attr = FAMILIES[name].split(":")
    fam = getattr(importlib.import_module(module), attr)
    if not isinstance(fam, ModelFamily) or fam.name != name:
        raise TypeError(f"{FAMILIES[name]} is not the ModelFamily {name!r}")
    return fam


def family_of(cfg) -> ModelFamily:
    """The family of a config object (its ``family`` attribute; none: IMU-HOI)."""
    return get(getattr(cfg, "family", DEFAULT))


def family_of_meta(meta: dict) -> ModelFamily:
    """The family of a saved config dict: the non-default family whose name is one of its keys."""
    named = [n for n in FAMILIES if n != DEFAULT and n in meta]
    if len(named) > 1:
        raise ValueError(f"a saved config names several model families: {named}")
    return get(named[0] if named else DEFAULT)


def config_of(cfg) -> dict:
    """The JSON-able saved form of a config object: ``{"model": ..., name: ...}``."""
    return family_of(cfg).meta_of(cfg)
