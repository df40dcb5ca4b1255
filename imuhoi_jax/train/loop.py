"""Curriculum training (paper Sec. 3.5, DESIGN section 6): ``train(config, workdir)``.

Stages, each one optax loop over a jitted step with the other subtrees frozen bit-exactly
(``optim.make_optimizer``: ``optax.partition`` + ``set_to_zero``, rebuilt per stage):

1. Stage I alone: object velocity (Huber), hand velocity (Huber), contacts (focal), the
   "object moving" logit, integral consistency over k frames, the stationarity gate.
   Afterwards the contact temperature is fitted on the validation split.
2. Stage II with I frozen: joint velocities, reduced pose (6D), root velocity (local and world),
   root translation, wrist positions, foot contacts.
3. Stage III with I and II frozen: object translation, offset direction and length and the HOI
   offset on contact frames, velocity and acceleration consistency, gate and FK smoothness.
joint. II + III fine-tuned together at a reduced learning rate, I frozen.

The loop knows no model: it asks the run's ``family.ModelFamily`` (``TrainConfig.model_family``:
IMU-HOI, or a baseline when ``TrainConfig.baseline`` is set; docs/baselines.md) for the parameters,
the stages and the subtrees each trains, the loss of a stage and what to fit after it. A baseline
trains ``backbone`` (the backbone's pose / root / contact losses) and ``obj_head`` (the "*" object
head's HOI losses, backbone frozen), or for a plug-in stages ``1`` and ``3`` on the backbone's
body instead of Stage II's. ``TrainConfig.init_from`` loads top-level subtrees from existing
weights first (e.g. Stage I of the main model, the backbone of a "*" run); a baseline's
stages of loaded subtrees are skipped (``default_stages``).

Modules: ``train_config`` (``TrainConfig``, ``StageConfig``, the default weights), ``train_steps``
(the jitted per-stage programs), ``losses`` (the stages' terms), this one the loop; the names of
all of them are re-exported here.

Model selection on the validation split (the official code selects on test): every
``val_every`` steps the stage's loss on fixed validation windows is computed and the best
parameters are kept; a stage ends with its best parameters.

``workdir`` layout: ``config.json``, ``data/`` (the synthetic dataset when the config names no
dataset), ``checkpoints/<stage>/<step>/`` (orbax: params, optimizer state, step, RNG, best params;
sampler position in the JSON meta), ``log.jsonl``, ``loss_<stage>.png``, ``weights/`` (the final
model: ``checkpoint.save_weights`` layout). ``resume=True`` continues every stage from its latest
checkpoint; a finished stage is not re-run.

Data parallel (``devices``, ``imuhoi train --devices N|all``; ``imuhoi_jax.train.distributed``,
docs/distributed.md): a 1-D mesh over the devices, the global batch (``batch_size``) sharded along
it, parameters and optimizer state replicated, one jitted step whose gradient all-reduce XLA
inserts. In a multi-process run (``jax.distributed``) each process reads its own rows of every
batch, every process takes part in the (orbax-coordinated) checkpoints, and process 0 alone writes
the logs, plots and JSON files. The training windows are read from the files on demand
(``load_split(..., lazy=True)``) and batches are made ahead in a background thread
(``dataset.Prefetcher``); neither changes a batch.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax.train import distributed as D
from imuhoi_jax.io.checkpoint import CheckpointError, TrainCheckpointer, write_json_atomic
from imuhoi_jax.model.imuhoi_family import STAGE_GROUPS, fit_contact_temperature, window_model_inputs  # noqa: F401  (re-exported)
from imuhoi_jax.model.losses import backward_vel as _backward_vel  # noqa: F401  (re-exported)
from imuhoi_jax.model.losses import gate_branch_target, stage1_terms, stage2_terms, stage3_terms  # noqa: F401  (re-exported)
from imuhoi_jax.train.optim import STAGES  # noqa: F401  (re-exported)
from imuhoi_jax.train.config import DEFAULT_WEIGHTS, STAGE_ORDER, STAGE_SEEDS, TRAIN_ORDER, StageConfig, TrainConfig  # noqa: F401
from imuhoi_jax.train.steps import WARM_START_NEW_LEAVES, _init_from, _jit_sharded, _stage_fns, _train_only, _validation_program, _warm_start, stage_losses, validation_terms

SAMPLER_KEYS = ("imu_acc", "imu_ori", "obj_imu_acc", "obj_imu_ori", "pose", "root", "joints", "offsets",
                "obj_pos", "obj_rot", "contact", "foot_contact", "obj_moving")  # fmt: skip


# ------------------------------------------------------------------------------ the loop

def _stage_steps(tcfg, stage):
    return tcfg.stages.get(stage, StageConfig(steps=0)).steps


def _strip(batch):
    """A sampler batch without its bookkeeping keys (``seq_index``, ``start``)."""
    return {k: v for k, v in batch.items() if k not in ("seq_index", "start")}


def _log(workdir, record):
    with open(Path(workdir) / "log.jsonl", "a") as f:
        f.write(json.dumps(record) + "\n")


def _trim_log(workdir, stage, step):
    """Drop log lines of ``stage`` after ``step`` (they were written after the restored checkpoint)."""
    p = Path(workdir) / "log.jsonl"
    if not p.exists():
        return
    keep = [ln for ln in p.read_text().splitlines() if ln.strip() and not (
        json.loads(ln).get("stage") == stage and json.loads(ln).get("step", 0) > step)]  # fmt: skip
    p.write_text("".join(ln + "\n" for ln in keep))


def plot_losses(workdir, stage):
    """``loss_<stage>.png`` from ``log.jsonl``: training total and terms, validation total."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = Path(workdir) / "log.jsonl"
    recs = [json.loads(ln) for ln in p.read_text().splitlines() if ln.strip()]
    tr = [r for r in recs if r.get("stage") == stage and r.get("kind") == "train"]
    va = [r for r in recs if r.get("stage") == stage and r.get("kind") == "val"]
    if not tr:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    steps = [r["step"] for r in tr]
    axes[0].plot(steps, [r["loss"] for r in tr], label="train (weighted total)", c="k")
    if va:
        axes[0].plot([r["step"] for r in va], [r["loss"] for r in va], "o-", label="validation", c="tab:red")
    axes[0].set_yscale("log")
    axes[0].set_xlabel("step")
    axes[0].set_title(f"stage {stage}: total loss")
    axes[0].legend()
    for k in tr[0]["terms"]:
        axes[1].plot(steps, [r["terms"][k] for r in tr], label=k)
    axes[1].set_yscale("log")
    axes[1].set_xlabel("step")
    axes[1].set_title(f"stage {stage}: unweighted terms")
    axes[1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    out = Path(workdir) / f"loss_{stage}.png"
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def _load_data(tcfg: TrainConfig, workdir: Path, progress: bool, cache_mb: float = 256.0):
    """-> (dataset folder, train split, val split), both as ``SequenceFile`` handles read on
    demand (``cache_mb`` MB of decoded sequences each). The synthetic set is generated by process 0."""
    from imuhoi_jax.io.data import load_manifest
    from imuhoi_jax.motion.dataset import build_dataset, load_split
    from imuhoi_jax.motion.imu import NoiseConfig

    if tcfg.dataset is not None:
        ddir = Path(tcfg.dataset)
        if not (ddir / "manifest.json").exists():
            raise FileNotFoundError(f"dataset {ddir}: no manifest.json (make one with `imuhoi synth` or `imuhoi convert`)")
    else:
        ddir = workdir / "data"
        if D.is_primary() and not (ddir / "manifest.json").exists():
            s = dict(tcfg.synth)
            # val / test / long get the realistic test-time sensor noise; train stays clean (the
            # training step adds its own augmentation)
            if s.get("real_share", 0.0) > 0:  # procedural + real-motion HOI (imuhoi_jax.motion.realmotion)
                from imuhoi_jax.motion.compose import ComposeConfig
                from imuhoi_jax.motion.realmotion import build_mixed_dataset

                build_mixed_dataset(ddir, s["n_train"], s["n_val"], s["n_test"], s.get("n_long", 0), s["seed"],
                                    real_share=s["real_share"], noise=NoiseConfig.default(), progress=progress,
                                    compose_config=ComposeConfig.from_dict(s.get("compose", {})),
                                    libraries=s.get("libraries"), library_shares=s.get("library_shares"),
                                    motion_augment=s.get("motion_augment"))
            else:
                build_dataset(ddir, s["n_train"], s["n_val"], s["n_test"], s.get("n_long", 0), s["seed"],
                              noise=NoiseConfig.default(), progress=progress)
        D.barrier("imuhoi-synth-data")
    load_manifest(ddir)
    return ddir, load_split(ddir, "train", lazy=True, cache_mb=cache_mb), load_split(ddir, "val", lazy=True, cache_mb=cache_mb)


def train(config: TrainConfig, workdir, stages=None, resume: bool = False, progress: bool = True,
          stop_after: int | None = None, devices=None, cache_mb: float = 256.0):
    """Run the curriculum ``stages`` (in the family's order) and write ``<workdir>/weights``. -> final params.

    stages: None (or ``STAGE_ORDER``, what ``imuhoi train --stage all`` passes): the family's
    ``default_stages``; a stage the family does not have is a ValueError.
    stop_after: stop (as if killed) after this many optimisation steps in total (tests of resume).
    devices: None (one device, or every device of a multi-process run), N or "all": data parallel
    over a mesh of that many devices (``distributed.make_mesh``); ``batch_size`` stays the global
    batch and must be divisible by the device count. The params are then returned as numpy.
    cache_mb: bound of the decoded-sequence cache of each split (the files are read on demand).
    """
    from tqdm.auto import tqdm

    from imuhoi_jax.io.checkpoint import save_weights
    from imuhoi_jax.motion.dataset import Prefetcher, WindowSampler

    mesh = D.make_mesh(devices)
    primary = D.is_primary()
    progress = progress and primary
    host = D.to_host if mesh is not None else np.asarray
    log = _log if primary else (lambda *a: None)
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    cfg_path = workdir / "config.json"
    if resume and cfg_path.exists():
        saved = json.loads(cfg_path.read_text())
        if saved != json.loads(json.dumps(config.to_dict())):
            raise CheckpointError(f"{cfg_path}: --resume with a different training config than the one the run started with")
    if primary:
        write_json_atomic(cfg_path, config.to_dict())
    fam = config.model_family()
    mcfg = config.network_config()
    if stages is None or tuple(stages) == STAGE_ORDER:
        stages = fam.default_stages(mcfg, config.init_from)
    bad = [s for s in stages if s not in fam.stages(mcfg)]
    if bad:
        raise ValueError(f"stages {bad} do not apply to this {fam.name} model (stages: {fam.stages(mcfg)})")
    ddir, train_seqs, val_seqs = _load_data(config, workdir, progress, cache_mb)
    val_sampler = WindowSampler(val_seqs, min(config.batch_size, 8), config.window, seed=config.seed + 1,
                                keys=SAMPLER_KEYS, shuffle=False)  # fmt: skip
    n_val = min(config.val_batches, val_sampler.batches_per_epoch())
    val_batches = [_strip(val_sampler.next_batch()) for _ in range(n_val)]
    val_input, val_sharded = val_batches, False  # what val_fn reads
    if mesh is not None:
        D.check_batch(mesh, config.batch_size)
        vb = val_sampler.batch_size
        val_sharded = vb % mesh.devices.size == 0
        if val_sharded:
            lo, hi = D.local_rows(mesh, vb)
            val_input = [D.shard_batch(mesh, {k: v[lo:hi] for k, v in b.items()}, vb) for b in val_batches]
        else:
            val_input = [D.replicate(mesh, b) for b in val_batches]

    params = fam.init_params(jax.random.PRNGKey(config.seed), mcfg)
    if config.init_from:
        params = _init_from(params, config.init_from)
    total_steps = 0
    done_stages = []
    for stage in fam.stages(mcfg):
        if stage not in stages or stage not in config.stages:  # a stage the config leaves out does not run
            continue
        n_steps = _stage_steps(config, stage)
        tx, step_fn, val_fn = _stage_fns(mcfg, json.dumps(config.to_dict(), sort_keys=True), stage, mesh, val_sharded)
        state = {"params": params, "opt_state": tx.init(params), "step": jnp.array(0, jnp.int32),
                 "rng": jax.random.key_data(jax.random.PRNGKey(config.seed * 1000 + STAGE_SEEDS[stage])),
                 "best_params": params, "best_val": jnp.array(np.inf, jnp.float32)}  # fmt: skip
        rows = None if mesh is None else D.local_rows(mesh, config.batch_size)
        sampler = WindowSampler(train_seqs, config.batch_size, config.window, seed=config.seed * 7919 + STAGE_SEEDS[stage],
                                keys=SAMPLER_KEYS, rows=rows)  # fmt: skip
        ck = TrainCheckpointer(workdir / "checkpoints" / stage)
        meta = {"done": False}
        if resume:
            abstract = jax.eval_shape(lambda: state)
            if mesh is not None:
                abstract = jax.tree.map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=D.replicated(mesh)), abstract)
            restored = ck.restore(abstract)
            if restored is not None:
                state, meta = restored
                sampler.load_state_dict(meta["sampler"])
                if primary:
                    _trim_log(workdir, stage, int(host(state["step"])))
        elif ck.latest_step() is not None:
            raise CheckpointError(f"{ck.directory} already holds checkpoints; pass resume=True (--resume) or use a new workdir")
        if mesh is not None:
            state = D.replicate(mesh, host(state))
            to_device = lambda b: D.shard_batch(mesh, _strip(b), config.batch_size)  # noqa: E731
        else:
            to_device = _strip
        start = int(host(state["step"]))
        if not meta.get("done", False) and start < n_steps:
            bar = tqdm(total=n_steps, initial=start, desc=f"stage {stage}", disable=not progress, dynamic_ncols=True)
            t0 = time.time()
            feed = Prefetcher(sampler, depth=2, transform=to_device)
            try:
                for i in range(start, n_steps):
                    batch, sampler_state = feed.next()
                    state, loss, terms = step_fn(state, batch)
                    total_steps += 1
                    bar.update(1)
                    s = i + 1
                    if s % config.log_every == 0 or s == n_steps:
                        loss_v = float(host(loss))
                        log(workdir, {"kind": "train", "stage": stage, "step": s, "loss": loss_v,
                                      "terms": {k: float(host(v)) for k, v in terms.items()},
                                      "time_s": round(time.time() - t0, 2)})  # fmt: skip
                        bar.set_postfix(loss=f"{loss_v:.4g}")
                    if s % config.val_every == 0 or s == n_steps:
                        vl = float(np.mean([val_fn(state["params"], b) for b in val_input]))
                        log(workdir, {"kind": "val", "stage": stage, "step": s, "loss": vl})
                        if vl < float(host(state["best_val"])):
                            best_val = jnp.array(vl, jnp.float32) if mesh is None else D.replicate(mesh, np.float32(vl))
                            state = dict(state, best_params=state["params"], best_val=best_val)
                    last = s == n_steps
                    if s % config.ckpt_every == 0 or last:
                        ck.save(s, state, {"sampler": sampler_state, "done": last, "stage": stage})
                    if stop_after is not None and total_steps >= stop_after:
                        bar.close()
                        ck.close()
                        return state["params"] if mesh is None else host(state["params"])
            finally:
                feed.close()
            bar.close()
            if primary:
                plot_losses(workdir, stage)
        ck.close()
        params = state["best_params"] if np.isfinite(float(host(state["best_val"]))) else state["params"]
        if mesh is not None:
            params = host(params)
        params, record = fam.after_stage(params, mcfg, config, stage, val_batches)
        if record is not None:
            log(workdir, record)
        done_stages.append(stage)

    meta = {**fam.meta_of(mcfg), "train": config.to_dict(), "stages": done_stages, "dataset": str(ddir)}
    save_weights(workdir / "weights", params, meta)  # every process: orbax coordinates the save
    D.barrier("imuhoi-weights")
    return params
