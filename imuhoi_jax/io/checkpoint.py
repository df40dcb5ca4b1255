"""Checkpoints: training state (orbax ``CheckpointManager``) and shipped weights.

Training state, in ``<workdir>/checkpoints/<stage>/<step>/``: ``state`` (params, optimizer state,
step, RNG key data, packed into one flat array per dtype) restored against an *abstract target*
built from the current config, and ``meta`` (JSON: data-sampler position, stage, the packed
layout, a per-leaf checksum). orbax writes each
step into a temporary folder and renames it when complete, so a kill mid-save leaves the previous
step intact. ``config.json`` is written beside the checkpoints.

Shipped weights, ``weights/<name>/`` (package data ``imuhoi_jax._weights``: ``imuhoi_jax.io.shipped``):
``config.json`` (the model config), ``params/`` (an orbax checkpoint of the parameter pytree) and
``params.sha256.json`` (one checksum per leaf).

Every failure is a :class:`CheckpointError` that says which folder and what is wrong: missing,
truncated or corrupt files, a parameter tree or shapes that do not match the config, a checksum
mismatch. Nothing ever falls back silently to fresh weights.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

import jax
import numpy as np

from imuhoi_jax.train.distributed import to_host
from imuhoi_jax.io.shipped import CheckpointError, announce_license, resolve
from imuhoi_jax.model.family import family_of_meta


def _ocp():
    import orbax.checkpoint as ocp

    return ocp


def _silence_orphaned_reads():
    """Drop the "Event loop is closed" errors of a failed restore's orphaned reads.

    orbax runs a restore in a fresh asyncio loop and closes it as soon as the first read fails;
    the tensorstore reads still in flight complete later (at once, or at interpreter exit) and
    their callbacks find the loop closed. Each such ``RuntimeError: Event loop is closed`` is
    printed as a traceback, through ``sys.unraisablehook`` or, when tensorstore's own thread
    runs the callback, through ``PyErr_Print`` and so ``sys.excepthook``. The error itself has
    been reported by then (a ``CheckpointError``), so exactly these are filtered out of both
    hooks (from ``sys.excepthook`` only when raised in asyncio's ``call_soon_threadsafe`` called
    straight from outside Python). Anything else still reaches the previous hook. There is no
    handle on those reads to await instead. Installed before each restore: a read can fail
    before the restore's error reaches the caller.
    """
    import logging

    # the same orphaned callbacks also surface through asyncio's "Exception in callback" log
    # record (with the traceback) when they run on a loop that is closing
    logging.getLogger("asyncio").setLevel(logging.CRITICAL)

    def orphaned(exc):
        return isinstance(exc, RuntimeError) and str(exc) == "Event loop is closed"

    def from_outside_python(tb):  # not an error of the main program, which has Python frames first
        return tb is not None and tb.tb_frame.f_code.co_name == "call_soon_threadsafe"

    if not getattr(sys.unraisablehook, "_imuhoi_orphaned_reads", False):
        prev_unraisable = sys.unraisablehook

        def unraisable(u):
            if not orphaned(u.exc_value):
                prev_unraisable(u)

        unraisable._imuhoi_orphaned_reads = True
        sys.unraisablehook = unraisable
    if not getattr(sys.excepthook, "_imuhoi_orphaned_reads", False):
        prev_except = sys.excepthook

        def excepthook(typ, value, tb):
            if not (orphaned(value) and from_outside_python(tb)):
                prev_except(typ, value, tb)

        excepthook._imuhoi_orphaned_reads = True
        sys.excepthook = excepthook


def tree_checksums(tree) -> dict:
    """sha256 of every leaf's bytes, keyed by its path. tree: pytree of arrays -> {path: hex}."""
    out = {}
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        a = np.ascontiguousarray(np.asarray(leaf))
        h = hashlib.sha256(str((a.dtype.str, a.shape)).encode() + a.tobytes()).hexdigest()
        out[jax.tree_util.keystr(path)] = h
    return out


def _verify_checksums(tree, expected: dict, where: str):
    found = tree_checksums(tree)
    if set(found) != set(expected):
        missing = sorted(set(expected) - set(found))[:5]
        extra = sorted(set(found) - set(expected))[:5]
        raise CheckpointError(f"{where}: parameter tree differs from the saved one (missing {missing}, extra {extra})")
    bad = [k for k in expected if expected[k] != found[k]]
    if bad:
        raise CheckpointError(f"{where}: checksum mismatch in {len(bad)} arrays (first: {bad[0]}); the files are corrupt")


def write_json_atomic(path, obj):
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=2, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# --------------------------------------------------------------------------- shipped weights
def save_weights(directory, params, config: dict, extra_files: dict | None = None):
    """Write ``config.json``, ``params/`` and ``params.sha256.json`` into ``directory``.

    params: the parameter pytree; config: the model config as a JSON-able dict;
    extra_files: {filename: JSON-able} written beside them (e.g. ``metrics.json``).
    """
    ocp = _ocp()
    d = Path(directory).absolute()
    d.mkdir(parents=True, exist_ok=True)
    params = jax.tree.map(np.asarray, params)
    ckptr = ocp.StandardCheckpointer()
    try:
        ckptr.save(d / "params", params, force=True)  # in a multi-process run: every process, orbax coordinates
        ckptr.wait_until_finished()
    finally:
        ckptr.close()
    if jax.process_index() != 0:  # the JSON files: process 0 alone
        return
    write_json_atomic(d / "params.sha256.json", tree_checksums(params))
    write_json_atomic(d / "config.json", config)
    for name, obj in (extra_files or {}).items():
        write_json_atomic(d / name, obj)


def load_params(directory, abstract_params):
    """Restore ``directory/params`` against ``abstract_params`` (a pytree of ShapeDtypeStruct)."""
    ocp = _ocp()
    d = Path(directory).absolute()
    if not (d / "params").is_dir():
        raise CheckpointError(f"{d}: no 'params' checkpoint folder (expected {d / 'params'})")
    ckptr = ocp.StandardCheckpointer()
    _silence_orphaned_reads()
    try:
        params = ckptr.restore(d / "params", abstract_params)
    except Exception as e:  # orbax / tensorstore raise many types; name the folder and the cause
        raise CheckpointError(f"{d / 'params'}: cannot restore the parameters against the config's model: {type(e).__name__}: {e}") from e
    finally:
        ckptr.close()
    sums = d / "params.sha256.json"
    if not sums.exists():
        raise CheckpointError(f"{d}: 'params.sha256.json' is missing; cannot verify the weights")
    _verify_checksums(params, json.loads(sums.read_text()), str(d))
    return params


def load_weights(directory):
    """Load weights of any model family: a folder, or the name of shipped weights (``imuhoi weights``
    lists them; :func:`imuhoi_jax.io.shipped.resolve`). -> (params, cfg: ``ModelConfig`` for
    IMU-HOI, ``BaselineConfig`` for a baseline: ``family.family_of_meta``). Raises CheckpointError
    on any problem."""
    d = resolve(directory)
    announce_license(d)
    cfg_path = d / "config.json"
    if not cfg_path.exists():
        raise CheckpointError(f"{d}: no config.json (is this a weights folder? expected config.json and params/)")
    try:
        meta = json.loads(cfg_path.read_text())
        fam = family_of_meta(meta)
        cfg = fam.config_from_meta(meta)
    except Exception as e:
        raise CheckpointError(f"{cfg_path}: not a valid model config: {e}") from e
    abstract = jax.eval_shape(lambda: fam.init_params(jax.random.PRNGKey(0), cfg))
    return load_params(d, abstract), cfg


# --------------------------------------------------------------------------- training state
def _layout(tree) -> list:
    """[[path, dtype, shape], ...] of every leaf of ``tree`` (arrays or ShapeDtypeStruct), in
    flattening order."""
    return [[jax.tree_util.keystr(p), np.dtype(a.dtype).name, list(a.shape)]
            for p, a in jax.tree_util.tree_flatten_with_path(tree)[0]]  # fmt: skip


def _pack(leaves) -> dict:
    """-> {dtype name: 1-D array}: the leaves' values concatenated per dtype, in order."""
    groups = {}
    for a in leaves:
        groups.setdefault(a.dtype.name, []).append(a.ravel())
    return {k: np.concatenate(v) for k, v in groups.items()}


def _unpack(packed: dict, layout: list) -> list:
    """Inverse of ``_pack`` for the leaves described by ``layout``. -> list of numpy arrays."""
    offsets = dict.fromkeys(packed, 0)
    out = []
    for _, dtype, shape in layout:
        n = int(np.prod(shape, dtype=np.int64))
        out.append(packed[dtype][offsets[dtype] : offsets[dtype] + n].reshape(shape))
        offsets[dtype] += n
    return out


class TrainCheckpointer:
    """orbax CheckpointManager over one training stage's state.

    state: pytree of arrays (params, opt_state, step, rng); meta: JSON-able dict (sampler position,
    losses, ...). ``restore`` needs an abstract target (``jax.eval_shape`` of the fresh state).

    The state is stored *packed*: its leaves concatenated into one flat array per dtype, with
    their paths, dtypes and shapes (``layout``) in the meta. orbax's cost is per array (about
    1.5 ms each on 2 CPU cores), and a training state has hundreds of small leaves: a packed save
    or restore of the tiny test model's 797-leaf state takes 0.05-0.12 s instead of 1.0-1.5 s; at
    the default sizes (101 MB) restoring takes 0.5 s instead of 1.9-2.6 s and saving about as long
    as before (``experiments/bench_checkpoint.py``). Checkpoints written leaf by leaf (before the
    packed format) still restore.
    """

    FORMAT = "packed-v1"

    def __init__(self, directory, max_to_keep: int = 2):
        ocp = _ocp()
        self.directory = Path(directory).absolute()
        opts = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True, enable_async_checkpointing=False)
        self.manager = ocp.CheckpointManager(self.directory, options=opts)

    def latest_step(self):
        return self.manager.latest_step()

    def save(self, step: int, state, meta: dict):
        ocp = _ocp()
        leaves = jax.tree.leaves(to_host(state))
        meta = dict(meta, checksums=tree_checksums(state), format=self.FORMAT, layout=_layout(state))
        self.manager.save(int(step), args=ocp.args.Composite(state=ocp.args.StandardSave(_pack(leaves)),
                                                             meta=ocp.args.JsonSave(meta)), force=True)  # fmt: skip
        self.manager.wait_until_finished()

    def restore(self, abstract_state, step: int | None = None):
        """-> (state, meta) of ``step`` (default: latest), or None when there is no checkpoint.
        The state's arrays take the abstract leaves' shardings where they have one."""
        ocp = _ocp()
        step = self.latest_step() if step is None else step
        if step is None:
            return None
        where = f"{self.directory}/{step}"
        prefix = f"{where}: cannot restore training state (corrupt, truncated, or saved with another config)"
        _silence_orphaned_reads()
        try:
            meta = dict(self.manager.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore())).meta)
            if meta.get("format") == self.FORMAT:
                state = self._restore_packed(step, abstract_state, meta, prefix)
            else:  # written leaf by leaf
                state = self.manager.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract_state))).state
        except CheckpointError:
            raise
        except Exception as e:
            raise CheckpointError(f"{prefix}: {type(e).__name__}: {e}") from e
        for k in ("format", "layout"):
            meta.pop(k, None)
        _verify_checksums(state, meta.pop("checksums", {}), where)
        return state, meta

    def _restore_packed(self, step, abstract_state, meta, prefix):
        ocp = _ocp()
        want, saved = _layout(abstract_state), meta["layout"]
        if want != saved:
            say = lambda x: f"{x[0]} {x[1]} {tuple(x[2])}" if x else "no such leaf"  # noqa: E731
            w, v = next((w, v) for w, v in zip(want + [None] * len(saved), saved + [None] * len(want)) if w != v)
            raise CheckpointError(f"{prefix}: saved {say(v)}, this run expects {say(w)} "
                                  f"({len(saved)} leaves saved, {len(want)} expected)")  # fmt: skip
        sizes = {}
        for _, dtype, shape in want:
            sizes[dtype] = sizes.get(dtype, 0) + int(np.prod(shape, dtype=np.int64))
        target = {k: np.zeros(n, np.dtype(k)) for k, n in sizes.items()}
        packed = self.manager.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(target))).state
        packed = {k: np.asarray(v) for k, v in packed.items()}
        bad = [k for k in target if packed.get(k) is None or packed[k].shape != target[k].shape]
        if bad:
            raise CheckpointError(f"{prefix}: the packed {bad[0]} array has the wrong size")
        abstract_leaves, treedef = jax.tree.flatten(abstract_state)

        def place(x, a):
            sh = getattr(a, "sharding", None)
            if isinstance(sh, jax.sharding.NamedSharding):
                return jax.make_array_from_callback(x.shape, sh, lambda idx: x[idx])
            return jax.numpy.asarray(x)

        return treedef.unflatten([place(x, a) for x, a in zip(_unpack(packed, want), abstract_leaves)])

    def close(self):
        self.manager.close()
