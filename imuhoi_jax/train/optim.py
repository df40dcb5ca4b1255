"""Per-stage optimisers of the curriculum (DESIGN section 6).

Each curriculum stage trains some top-level subtrees of the parameter pytree (``stage1``,
``stage2``, ``stage3``, ``backbone``) and freezes the rest, with

    optax.partition({"train": clip + adamw, "frozen": optax.set_to_zero()}, labels)

rebuilt (and ``tx.init(params)``-ed) at the start of every stage. The two tempting alternatives
do not freeze: ``optax.masked(adamw, train_mask)`` passes the *raw gradient* through for masked-out
leaves, and ``chain(zero_frozen_grads, adamw)`` still applies AdamW's decoupled weight decay to
them (``tests/test_optim.py`` shows both).
"""

from __future__ import annotations

from typing import Iterable

import jax
import optax

STAGES = {
    "1": ("stage1",),
    "2": ("stage2",),
    "3": ("stage3",),
    "joint": ("stage2", "stage3"),
}


def stage_labels(params, trainable: Iterable[str]):
    """Pytree of "train" / "frozen" strings, one per leaf, by top-level key.

    params: dict with top-level keys such as "stage1"; trainable: the keys that learn.
    """
    trainable = set(trainable)
    unknown = trainable - set(params)
    if unknown:
        raise ValueError(f"trainable subtrees {sorted(unknown)} are not in the parameters (keys: {sorted(params)})")
    return {k: jax.tree.map(lambda _: "train" if k in trainable else "frozen", v) for k, v in params.items()}


def step_decay(lr: float, milestones: Iterable[int] = (), factor: float = 0.2):
    """lr multiplied by ``factor`` at each milestone step (the official MultiStepLR, gamma 0.2)."""
    return optax.piecewise_constant_schedule(lr, {int(m): factor for m in milestones})


def make_optimizer(
    params,
    trainable: Iterable[str],
    lr: float = 2e-3,
    weight_decay: float = 1e-4,
    milestones: Iterable[int] = (),
    decay_factor: float = 0.2,
    clip_norm: float | None = 1.0,
    labels=None,
):
    """The optimiser of one curriculum stage: AdamW with step decay and gradient clipping on the
    trainable subtrees, exact zeros on the others. -> optax.GradientTransformation.

    labels: the "train"/"frozen" pytree or a function params -> labels (default:
    ``stage_labels(params, trainable)``; pass a function to build the optimiser before the params).
    """
    train = [optax.adamw(step_decay(lr, milestones, decay_factor), weight_decay=weight_decay)]
    if clip_norm is not None:
        train.insert(0, optax.clip_by_global_norm(clip_norm))  # norm over the trainable leaves only
    return optax.partition(
        {"train": optax.chain(*train), "frozen": optax.set_to_zero()},
        stage_labels(params, trainable) if labels is None else labels,
    )
