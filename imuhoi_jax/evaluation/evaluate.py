"""Evaluation of a model on a set of sequences: protocols, heads, pooled and per-sequence metrics,
error-vs-time curves (DESIGN sections 7 and 10; paper Sec. "Experiments"; docs/metrics.md).

    res = evaluate(params, cfg, sequences)                 # the `imuhoi eval` JSON, as a dict
    res["protocols"]["with_root"]["fusion"]["obj_err_cm"]
    print(format_table(res))                               # the markdown table

Protocols (DESIGN 7): ``"with_root"`` scores the model as it runs; ``"without_root"`` replaces the
predicted root by the ground-truth root for the body *and* for the wrists that feed Stage III, so
Stage III is run again on that body (what ``model.run(..., root_override=gt_root)`` does), and
``trans_err_*`` is exactly 0.

Heads: ``"fusion"`` (paper Eq. 9), ``"fk_only"`` (the two contact-weighted FK branches, IMU
branch removed, gate renormalised over them), ``"imu_only"`` (the IMU branch alone, integrated
from S0). One Stage III run yields all three (``Outputs.obj_pos``, ``obj_pos_fk_only``,
``obj_pos_imu_only``); the body metrics (pos / ang / jitter / trans / contact) do not depend on the
head, so they are computed once per protocol and copied into every head.

Batching: sequences are sorted by length and cut into batches of ``batch_size``; each batch is
padded in time to its longest sequence rounded up to a multiple of ``pad_multiple`` frames (by
repeating the last frame, masked out of every metric) and, when it holds fewer sequences than
the others, padded with masked copies of its last sequence. One jitted, vmapped program per
padded shape runs S0 -> inputs -> Stages I, II, III (once per protocol) -> metrics, so a data set
compiles a few shapes. The model is causal, so padding never changes a valid frame.

Baselines (``imuhoi_jax.model.baselines``; docs/baselines.md): pass a ``baselines.BaselineConfig`` as
``cfg`` (and its params) and the same pipeline scores it. A "*" model has one object head,
``"star"`` (its integrated object-velocity head); a plug-in model has the three heads above.
A "*" model predicts no hand contact, so its results have no contact scores. (DIP* looks 5 frames
ahead, so the last 5 valid frames of a time-padded sequence see padding: a negligible effect.)
"""

from __future__ import annotations

import csv
import functools
import json
import math
from pathlib import Path
from typing import Mapping, Sequence as Seq

import jax
import jax.numpy as jnp
import numpy as np

from imuhoi_jax.model import body, inputs, pipeline as model
from imuhoi_jax.evaluation import plausibility
from imuhoi_jax.evaluation import metrics as M
from imuhoi_jax.model.family import family_of
from imuhoi_jax.model.imuhoi_family import HEAD_FIELDS  # noqa: F401  (the Outputs field of each head)

PROTOCOLS = ("with_root", "without_root")
HEADS = model.HEADS  # ("fusion", "fk_only", "imu_only")
HEAD_LABELS = {"fusion": "Fusion", "fk_only": "FK only", "imu_only": "IMU only", "star": "object head (*)"}
ALL_HEADS = HEADS + ("star",)  # "star": a baseline "*" model's object head
PROTOCOL_LABELS = {"with_root": "with root", "without_root": "w/o root (GT root)"}
CURVE_KEYS = ("obj_err_cm", "hoi_err_cm", "trans_err_cm")
REQUIRED_GT = ("pose", "root", "obj_pos", "contact")
PAD_MULTIPLE = 150  # frames (5 s at 30 fps): padded lengths are multiples of this

# (metric name, markdown column header) of the table
TABLE_COLUMNS = (
    ("obj_err_cm", "Obj Err (cm)"),
    ("hoi_err_cm", "HOI Err (cm)"),
    ("pos_err_cm", "Pos Err (cm)"),
    ("ang_err_deg", "Ang Err (deg)"),
    ("jitter_km_s3", "Jitter (km/s³)"),
    ("trans_err_cm", "Trans Err (cm)"),
    ("trans_err_1s_cm", "Trans Err 1 s (cm)"),
    ("path_ratio", "Path ratio"),
    ("contact_f1_left", "Contact F1 L"),
    ("contact_f1_right", "Contact F1 R"),
    ("contact_wrong_hand", "Wrong hand"),
)
PLAUSIBILITY_COLUMN = "Implausible (%)"  # format_table's last column: plausibility.pool's share, per protocol
SCORE_KEYS = tuple(f"contact_{s}_{h}" for s in ("precision", "recall", "f1") for h in M.HAND_NAMES)
RESULT_KEYS = M.MEAN_KEYS + SCORE_KEYS + M.WRONG_HAND_KEYS  # every number of a head's entry
# a head's entry also holds M.SPEED_BANDS_KEY: {band: {"ratio", "frames"}}, ratios null w/o root


# ----------------------------------------------------------------------------- argument checks
def _normalize(values, allowed, everything: str, order, what: str) -> tuple:
    """Names with '-' or '_', or ``everything`` for all of ``allowed`` -> a tuple in ``order``."""
    if isinstance(values, str):
        values = (values,)
    out = set()
    for v in values:
        q = str(v).replace("-", "_")
        if q == everything:
            out.update(allowed)
        elif q in allowed:
            out.add(q)
        else:
            raise ValueError(f"{what}: expected one of {tuple(allowed)} or '{everything}', found {v!r}")
    if not out:
        raise ValueError(f"{what}s: expected at least one {what}, found none")
    return tuple(x for x in order if x in out)


def normalize_protocols(protocols) -> tuple:
    """("with-root" | "with_root" | "both", ...) -> a tuple of PROTOCOLS names, in PROTOCOLS order."""
    return _normalize(protocols, PROTOCOLS, "both", PROTOCOLS, "protocol")


def normalize_heads(heads, allowed=HEADS) -> tuple:
    """("fusion" | "fk_only" | "fk-only" | "imu_only" | "all", ...) -> a tuple of HEADS, in HEADS order.
    allowed: the heads the model has (``model_heads(cfg)``; default the main model's)."""
    return _normalize(heads, tuple(allowed), "all", ALL_HEADS, "head")


def model_heads(cfg) -> tuple:
    """The object heads of a model config: ``HEADS`` for the main model, ``cfg.heads`` for a
    baseline (``("star",)`` for a "*" model): its family's ``heads``."""
    return tuple(family_of(cfg).heads(cfg))


def model_parts(params, cfg, x, init):
    """One sequence through the model, split the way the protocols need it: its family's
    ``eval_parts`` (``family.ModelFamily``).

    -> (s1: Stage I dict with ``contact_prob``, or None when the model predicts no contact;
    body: dict with ``joints_rel`` (T, 24, 3), ``global_rot`` (T, 24, 3, 3); root_pred (T, 3);
    objects(root) -> {head: obj_pos (T, 3)} for every head of ``model_heads(cfg)``, re-run on
    the given root (the without-root protocol feeds the ground truth)). cfg: ``model.ModelConfig``
    or a ``baselines.BaselineConfig``.
    """
    return family_of(cfg).eval_parts(params, cfg, x, init)


def _get(seq, key):
    """seq[key] for a mapping / np.load result, getattr for a ``data.Sequence``; None if absent."""
    if isinstance(seq, Mapping) or hasattr(seq, "files"):
        return seq[key] if key in seq else None
    return getattr(seq, key, None)


def _name(seq, i):
    n = _get(seq, "name")
    return str(n) if n else f"sequence_{i}"


def _check_sequence(seq, i, cfg):
    name = _name(seq, i)
    missing = [k for k in REQUIRED_GT if _get(seq, k) is None]
    if _get(seq, "obj_rot") is None and _get(seq, "obj_imu_ori") is None:
        missing.append("obj_rot")
    if missing:
        raise ValueError(f"sequence '{name}': missing ground truth {missing} (evaluation needs "
                         f"{list(REQUIRED_GT)} and obj_rot or obj_imu_ori)")
    fps = _get(seq, "fps")
    if fps is not None and abs(float(np.asarray(fps)) - cfg.fps) > 1e-3:
        raise ValueError(f"sequence '{name}': 'fps' is {float(np.asarray(fps))}, the model runs at {cfg.fps} fps "
                         "(resample it first; the dataset converters do)")  # fmt: skip
    try:
        frames = inputs.frames_from_arrays(seq)
    except ValueError as e:
        raise ValueError(f"sequence '{name}': {e}") from None
    T = frames.imu_acc.shape[0]
    shapes = {"pose": (T, 24, 3, 3), "root": (T, 3), "obj_pos": (T, 3), "contact": (T, 2)}
    if _get(seq, "joints") is not None:
        shapes["joints"] = (T, 24, 3)
    for k, shape in shapes.items():
        found = tuple(np.shape(_get(seq, k)))
        if found != shape:
            raise ValueError(f"sequence '{name}': '{k}' has shape {found}, expected {shape}")
    return name, T


# ----------------------------------------------------------------------------- one padded sequence
def _sequence_outputs(params, cfg, frames, init, gt, mask, protocols, heads):
    """Model + metrics of one padded sequence (vmapped over a batch by ``_evaluate_batch``).

    frames: ``inputs.Frame`` (T, ...) raw IMU samples; init: ``InitState``; gt: dict root (T, 3),
    joints (T, 24, 3), pose (T, 24, 3, 3), obj_pos (T, 3), contact (T, 2) bool, offsets (24, 3);
    mask (T,) bool. -> (metrics {protocol: {head: sequence_metrics dict}},
    errors {protocol: {head: metrics.frame_errors dict}}, invalid_sensor (T, 7),
    prediction {"root": (T, 3) the model's root, "joints_rel": (T, 24, 3) joints minus root}).
    """
    x = inputs.make_inputs(frames, init, cfg.acc_scale)
    s1, s2, root_pred, objects = model_parts(params, cfg, x, init)
    gt_rot, _ = body.forward_kinematics(gt["offsets"], gt["pose"], gt["root"])
    hands = np.asarray(body.HAND_JOINTS)
    gt_wrists = gt["joints"][:, hands]
    g_body = {"joints": gt["joints"], "global_rot": gt_rot, "root": gt["root"], "contact": gt["contact"]}
    g_obj = {"obj_pos": gt["obj_pos"], "wrists": gt_wrists, "contact": gt["contact"]}
    # protocol (i): the GT root drives the body and the wrists of Stage III (Stage III re-run).
    # The protocols (and below the heads) are a vmapped axis, so each part compiles once.
    roots = jnp.stack([gt["root"] if p == "without_root" else root_pred for p in protocols])  # (P, T, 3)

    def per_protocol(root):
        s3 = objects(root)
        joints = s2["joints_rel"] + root[:, None, :]
        wrists = joints[:, hands]
        p_body = {"joints": joints, "global_rot": s2["global_rot"], "root": root}
        if s1 is not None:
            p_body["contact_prob"] = s1["contact_prob"]
        body_m = M.sequence_metrics(p_body, g_body, mask, fps=cfg.fps)  # head-independent: once

        def per_head(obj):
            m = M.sequence_metrics({"obj_pos": obj, "wrists": wrists}, g_obj, mask, fps=cfg.fps)
            m["hoi_err_official_cm"] = M.hoi_err_official(obj, wrists, joints[:, 0], gt["obj_pos"], gt_wrists,
                                                          gt["joints"][:, 0], gt["contact"], mask)  # fmt: skip
            e = M.frame_errors({"obj_pos": obj, "wrists": wrists, "root": root}, {**g_obj, "root": gt["root"]})
            return m, e

        objs = jnp.stack([s3[h] for h in heads])  # (H, T, 3)
        head_m, head_e = jax.vmap(per_head)(objs)
        return body_m, head_m, head_e

    body_m, head_m, head_e = jax.vmap(per_protocol)(roots)
    take = lambda tree, *i: jax.tree.map(lambda a: a[i], tree)  # noqa: E731
    metrics = {p: {h: {**take(body_m, i), **take(head_m, i, j)} for j, h in enumerate(heads)}
               for i, p in enumerate(protocols)}  # fmt: skip
    errors = {p: {h: take(head_e, i, j) for j, h in enumerate(heads)} for i, p in enumerate(protocols)}
    return metrics, errors, x.invalid_sensor, {"root": root_pred, "joints_rel": s2["joints_rel"]}


@functools.partial(jax.jit, static_argnames=("cfg", "protocols", "heads"))
def _evaluate_batch(params, frames, init, gt, mask, *, cfg, protocols, heads):
    """``_sequence_outputs`` over a batch (leading B on every array), one compile per shape."""
    fn = lambda f, i, g, m: _sequence_outputs(params, cfg, f, i, g, m, protocols, heads)  # noqa: E731
    return jax.vmap(fn)(frames, init, gt, mask)


def padded_length(n: int, pad_multiple: int = PAD_MULTIPLE) -> int:
    """The padded length of a batch whose longest sequence has n frames: n rounded up to a
    multiple of pad_multiple."""
    return int(math.ceil(n / pad_multiple) * pad_multiple)


def _pad_time(a, T_pad):
    """(n, ...) -> (T_pad, ...) by repeating the last frame."""
    a = np.asarray(a)
    return a[np.minimum(np.arange(T_pad), a.shape[0] - 1)]


def _batch_arrays(seqs, T_pad, B):
    """Padded numpy batch (B rows: the sequences, then masked copies of the last one)."""
    rows = list(seqs) + [seqs[-1]] * (B - len(seqs))
    fr, gt, ini, masks = [], [], [], []
    for r, s in enumerate(rows):
        n = np.shape(_get(s, "imu_acc"))[0]
        fr.append({k: _pad_time(_get(s, k), T_pad) for k in ("imu_acc", "imu_ori", "obj_imu_acc", "obj_imu_ori")})
        offsets = _get(s, "offsets")
        offsets = body.default_offsets() if offsets is None else np.asarray(offsets, np.float32)
        joints = _get(s, "joints")
        if joints is None:
            joints = np.asarray(body.forward_kinematics(offsets, np.asarray(_get(s, "pose"), np.float32),
                                                        np.asarray(_get(s, "root"), np.float32))[1])  # fmt: skip
        g = {k: _pad_time(_get(s, k), T_pad).astype(np.float32) for k in ("root", "pose", "obj_pos")}
        g.update(joints=_pad_time(joints, T_pad).astype(np.float32), contact=_pad_time(_get(s, "contact"), T_pad).astype(bool),
                 offsets=offsets)  # fmt: skip
        gt.append(g)
        ini.append(inputs.init_from_ground_truth(s))
        masks.append((np.arange(T_pad) < n) & (r < len(seqs)))
    stack = lambda ds: {k: np.stack([d[k] for d in ds]) for k in ds[0]}  # noqa: E731
    f = stack(fr)
    frames = inputs.Frame(imu_acc=jnp.asarray(f["imu_acc"], jnp.float32), imu_ori=jnp.asarray(f["imu_ori"], jnp.float32),
                          obj_acc=jnp.asarray(f["obj_imu_acc"], jnp.float32),
                          obj_ori=jnp.asarray(f["obj_imu_ori"], jnp.float32))  # fmt: skip
    return frames, inputs.stack_trees(ini), stack(gt), np.stack(masks)


# ----------------------------------------------------------------------------- JSON helpers
def to_jsonable(obj):
    """Nested dicts / lists / numpy -> plain JSON types; NaN and ±Inf become None (null)."""
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


def _curve_list(c):
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(c, np.float64)]


# ----------------------------------------------------------------------------- evaluate
def evaluate(params, cfg, sequences: Seq, protocols=PROTOCOLS, heads=None, batch_size: int = 8,
             progress: bool = True, curves: bool = False, pad_multiple: int = PAD_MULTIPLE,
             weighting: str = "frame", on_invalid: str = "error", curve_protocol: str | None = None,
             fill_batch: bool = False) -> dict:
    """Evaluate ``params`` (``model.init_params`` tree) of ``cfg`` (``model.ModelConfig``) on
    ``sequences`` (``data.Sequence`` objects or mappings of schema-1 arrays with ground truth
    pose, root, obj_pos, contact, obj_rot (or obj_imu_ori), optional joints / offsets).
    cfg may also be a ``baselines.BaselineConfig`` (with that baseline's params).

    S0 comes from frame 0 of the ground truth (``inputs.init_from_ground_truth``). protocols: a
    subset of ``PROTOCOLS`` (or "both"); heads: a subset of ``model_heads(cfg)`` (None: all of them). batch_size: sequences per
    vmapped batch (fill_batch: every batch has batch_size rows, fewer sequences are padded with
    masked copies, so that evaluations of different sizes share one compiled program; default:
    min(batch_size, number of sequences) rows); pad_multiple: padded lengths are multiples of this (frames). weighting:
    ``metrics.pool`` weighting of the pooled numbers ("frame" = every valid frame weighs the
    same; "sequence" = the official mean of per-sequence means). on_invalid: "error" (a
    ValueError naming the sequence, frame and sensor of the first invalid IMU sample) or "hold"
    (hold the last valid sample, as ``inputs.make_inputs``). curves: also return the pooled
    error-vs-time curves of ``curve_protocol`` (default "with_root" when evaluated, else
    "without_root").

    -> a JSON-ready dict (NaN -> None; identical to what ``write_json`` writes):
    ``{"n_sequences", "n_frames", "weighting", "protocols": {protocol: {head: {name: value}}},
    "per_sequence": [{"name", "n_frames", "protocols": {protocol: {head: {name: value}}},
    "plausibility": {protocol: plausibility block}}], "plausibility": {protocol: pooled block},
    ["curves": {"protocol", "weighting", "time_s": [...], "n_running": [...] (sequences still running),
    head: {"obj_err_cm" | "hoi_err_cm" | "trans_err_cm": [...]}}]}``; names: ``RESULT_KEYS`` (``metrics.pool``'s names)
    and ``speed_ratio_bands`` ({band: {"ratio", "frames"}}; every ratio null under "without_root",
    where the predicted root is the true one). The plausibility blocks (``plausibility.check`` /
    ``plausibility.pool``; docs/metrics.md "Plausibility") flag the frames in which the predicted
    body (the model's root, or the true root without root, plus the predicted joints) does what no
    body does; computed in numpy after the jitted run.
    """
    from tqdm.auto import tqdm

    protocols = normalize_protocols(protocols)
    heads = normalize_heads(model_heads(cfg) if heads is None else heads, model_heads(cfg))
    if weighting not in ("frame", "sequence"):
        raise ValueError(f"weighting: expected 'frame' or 'sequence', found {weighting!r}")
    if on_invalid not in ("error", "hold"):
        raise ValueError(f"on_invalid: expected 'error' or 'hold', found {on_invalid!r}")
    if int(batch_size) != batch_size or batch_size < 1:
        raise ValueError(f"batch_size: expected an integer >= 1, found {batch_size!r}")
    if int(pad_multiple) != pad_multiple or pad_multiple < 1:
        raise ValueError(f"pad_multiple: expected an integer >= 1, found {pad_multiple!r}")
    sequences = list(sequences)
    if not sequences:
        raise ValueError("sequences: expected at least one sequence, found none")
    if curves:
        curve_protocol = curve_protocol or ("with_root" if "with_root" in protocols else "without_root")
        curve_protocol = normalize_protocols(curve_protocol)[0]
        if curve_protocol not in protocols:
            raise ValueError(f"curve_protocol: {curve_protocol!r} is not among the evaluated protocols {protocols}")
    checked = [_check_sequence(s, i, cfg) for i, s in enumerate(sequences)]
    names = [c[0] for c in checked]
    lengths = np.array([c[1] for c in checked])
    N = len(sequences)
    B = int(batch_size) if fill_batch else min(int(batch_size), N)
    order = np.argsort(lengths, kind="stable")
    results = [None] * N
    errs = [None] * N
    plaus = [None] * N
    with tqdm(total=N, desc="eval", unit="seq", disable=not progress) as bar:
        for start in range(0, N, B):
            idx = [int(i) for i in order[start:start + B]]
            T_pad = padded_length(int(lengths[idx].max()), int(pad_multiple))
            bar.set_postfix_str(f"batch {B}x{T_pad} frames")
            frames, init, gt, mask = _batch_arrays([sequences[i] for i in idx], T_pad, B)
            out = _evaluate_batch(params, frames, init, gt, mask, cfg=cfg, protocols=protocols, heads=heads)
            met, fe, invalid, pred = jax.device_get(out)
            for r, i in enumerate(idx):
                n = int(lengths[i])
                if on_invalid == "error" and np.asarray(invalid[r, :n]).any():
                    _raise_invalid(sequences[i], names[i], np.asarray(invalid[r, :n]))
                results[i] = jax.tree.map(lambda a: np.asarray(a)[r], met)
                plaus[i] = _plausibility(sequences[i], {k: np.asarray(v)[r, :n] for k, v in pred.items()},
                                         protocols, cfg.fps)  # fmt: skip
                if curves:
                    errs[i] = {h: {k: np.asarray(v)[r, :n] for k, v in fe[curve_protocol][h].items()} for h in heads}
            bar.update(len(idx))

    per_seq_means = {p: {h: M.per_sequence_means([results[i][p][h] for i in range(N)]) for h in heads}
                     for p in protocols}  # fmt: skip
    res = {**M.dataset_counts([results[i][protocols[0]][heads[0]] for i in range(N)]), "weighting": weighting}
    res["protocols"] = {p: {h: _ordered(M.pool([results[i][p][h] for i in range(N)], weighting=weighting), p)
                            for h in heads} for p in protocols}  # fmt: skip
    res["per_sequence"] = [
        {"name": names[i], "n_frames": int(lengths[i]),
         "protocols": {p: {h: _ordered({k: v[i] for k, v in per_seq_means[p][h].items()}, p) for h in heads}
                       for p in protocols},
         "plausibility": plaus[i]}
        for i in range(N)
    ]  # fmt: skip
    res["plausibility"] = {p: plausibility.pool([plaus[i][p] for i in range(N)]) for p in protocols}
    if curves:
        res["curves"] = _pool_curves(errs, heads, curve_protocol, weighting, cfg.fps)
    return to_jsonable(res)


def _plausibility(seq, pred, protocols, fps) -> dict:
    """The plausibility block (``plausibility.check``) of one sequence's predicted body under each
    protocol: the model's root (with root) or the true root (without root) plus the predicted
    joints. pred: root (n, 3), joints_rel (n, 24, 3), unpadded numpy. -> {protocol: block}."""
    offsets = _get(seq, "offsets")
    offsets = body.default_offsets() if offsets is None else np.asarray(offsets, np.float32)
    out = {}
    for p in protocols:
        root = np.asarray(_get(seq, "root"), np.float64) if p == "without_root" else pred["root"]
        out[p] = plausibility.check(root, pred["joints_rel"] + root[:, None], fps, offsets)[1]
    return out


def _ordered(d: dict, protocol: str) -> dict:
    """Metric dict in RESULT_KEYS order (then anything else). Under "without_root" the speed-band
    ratios compare the true root with itself (1 by construction): null, the frame counts kept."""
    out = {k: d[k] for k in RESULT_KEYS if k in d}
    out.update({k: v for k, v in d.items() if k not in out})
    if protocol == "without_root" and M.SPEED_BANDS_KEY in out:
        out[M.SPEED_BANDS_KEY] = {b: {**v, "ratio": None} for b, v in out[M.SPEED_BANDS_KEY].items()}
    return out


def _raise_invalid(seq, name, invalid):
    try:
        inputs.check_inputs(seq)
    except ValueError as e:
        raise ValueError(f"sequence '{name}': {e}") from None
    t, s = map(int, np.argwhere(invalid)[0])
    raise ValueError(f"sequence '{name}': invalid input at frame {t}, sensor '{inputs.SENSOR_NAMES[s]}'; "
                     "pass on_invalid='hold' (CLI: --on-invalid hold) to hold the last valid sample")  # fmt: skip


def _pool_curves(errs, heads, protocol, weighting, fps) -> dict:
    """Per-sequence frame errors -> pooled cumulative-mean curves (metrics.pool_cumulative_curves)."""
    T = max(e[heads[0]]["obj_err_cm"].shape[0] for e in errs)
    lengths = np.array([e[heads[0]]["obj_err_cm"].shape[0] for e in errs])
    out = {"protocol": protocol, "weighting": weighting, "time_s": (np.arange(T) / float(fps)).tolist(),
           "n_running": [int(n) for n in (lengths[None, :] > np.arange(T)[:, None]).sum(1)]}
    for h in heads:
        obj = M.pool_cumulative_curves([e[h]["obj_err_cm"] for e in errs], None, weighting)
        hoi = M.pool_cumulative_curves([e[h]["hoi_err_cm"] for e in errs], [e[h]["hoi_valid"] for e in errs], weighting)
        tr = M.pool_cumulative_curves([e[h]["trans_err_cm"] for e in errs], None, weighting)
        hoi = np.concatenate([hoi, np.full(T - hoi.shape[0], np.nan)])  # sequences without late contact
        out[h] = {"obj_err_cm": _curve_list(obj), "hoi_err_cm": _curve_list(hoi), "trans_err_cm": _curve_list(tr)}
    return out


# ----------------------------------------------------------------------------- outputs
def _fmt(v, digits=2):
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}"


def format_speed_bands(rows, label: str = "Root") -> str:
    """Markdown table of ``speed_ratio_bands`` dicts: one column per band, cells "ratio (frames)".
    rows: [(row label, band dict or None (absent: every cell "–"))]; label: the first column's header."""
    lines = [f"| {label} | " + " | ".join(f"{b} m/s" for b in M.SPEED_BAND_NAMES) + " |",
             "|" + "---|" * (len(M.SPEED_BAND_NAMES) + 1)]  # fmt: skip
    for name, bands in rows:
        cells = ["–" if bands is None else f"{_fmt(bands[b]['ratio'])} ({bands[b]['frames']})" for b in M.SPEED_BAND_NAMES]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def format_table(res: dict, title: str | None = None) -> str:
    """Markdown table of ``evaluate``'s result: one row per protocol x head, the columns of
    ``TABLE_COLUMNS`` (units in the headers; "–" where undefined) and ``PLAUSIBILITY_COLUMN``
    (the protocol's share of implausible predicted frames, %); below it the root speed ratio
    per true-speed band of each protocol that has one (with root: the body, so any head's)."""
    head = "| Protocol | Head | " + " | ".join(h for _, h in TABLE_COLUMNS) + f" | {PLAUSIBILITY_COLUMN} |"
    sep = "|" + "---|" * (len(TABLE_COLUMNS) + 3)
    plaus = res.get("plausibility") or {}
    lines = []
    if title:
        lines += [f"## {title}", ""]
    lines += [f"{res['n_sequences']} sequences, {res['n_frames']} frames; {res.get('weighting', 'frame')}-weighted "
              "means (definitions: docs/metrics.md).", "", head, sep]  # fmt: skip
    for p, by_head in res["protocols"].items():
        for h, m in by_head.items():
            cells = [_fmt(m.get(k), 3 if k.startswith("contact") else 2) for k, _ in TABLE_COLUMNS]
            share = (plaus.get(p) or {}).get("implausible_share")
            cells.append(_fmt(None if share is None else 100.0 * share, 1))
            lines.append(f"| {PROTOCOL_LABELS.get(p, p)} | {HEAD_LABELS.get(h, h)} | " + " | ".join(cells) + " |")
    bands = []
    for p, by_head in res["protocols"].items():
        b = next(iter(by_head.values())).get(M.SPEED_BANDS_KEY)  # a body metric: the same for every head
        if b and any(v["ratio"] is not None for v in b.values()):
            bands.append((f"predicted / true, {PROTOCOL_LABELS.get(p, p)}", b))
    if bands:
        lines += ["", "Root speed ratio per true-speed band: predicted over true horizontal root speed on 0.5 s hops, "
                  "summed over the frames whose true speed lies in the band (frames in parentheses).", "",
                  format_speed_bands(bands).rstrip("\n")]  # fmt: skip
    return "\n".join(lines) + "\n"


def display_path(path, root=None) -> str:
    """``path`` as results should name it: relative to ``root`` (default: the working directory)
    when it lies inside, POSIX separators; otherwise as given. Results written by one machine
    then carry no machine-specific prefix (``/home/me/imuhoi-jax/runs/x`` -> ``runs/x``)."""
    p = Path(path)
    base = Path.cwd() if root is None else Path(root)
    try:
        return p.absolute().relative_to(base.absolute()).as_posix() or "."
    except ValueError:
        return str(path)


def write_json(res: dict, path) -> Path:
    """Write ``res`` as strict JSON (NaN -> null). -> the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_jsonable(res), indent=2, allow_nan=False) + "\n")
    return path


def write_per_sequence_csv(res: dict, path) -> Path:
    """One row per (sequence, protocol, head): name, n_frames, protocol, head, then every metric
    of ``RESULT_KEYS`` (empty where undefined). -> the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(("name", "n_frames", "protocol", "head") + RESULT_KEYS)
        for s in res["per_sequence"]:
            for p, by_head in s["protocols"].items():
                for h, m in by_head.items():
                    w.writerow([s["name"], s["n_frames"], p, h] +
                               ["" if m.get(k) is None else f"{m[k]:.6g}" for k in RESULT_KEYS])  # fmt: skip
    return path


def plot_curves(curves: dict, path, title: str | None = None) -> Path:
    """The error-vs-time figure (paper Figs. 3 and 5): three panels (cumulative mean Obj Err,
    HOI Err, Trans Err against time since the start), one line per head. -> the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(curves["time_s"], np.float64)
    heads = [h for h in ALL_HEADS if h in curves]
    as_arr = lambda v: np.array([np.nan if x is None else x for x in v], np.float64)  # noqa: E731
    fig, axes = plt.subplots(1, 3, figsize=(14, 4), sharex=True)
    panels = (("obj_err_cm", "Obj Err (cm)"), ("hoi_err_cm", "HOI Err (cm)"), ("trans_err_cm", "Trans Err (cm)"))
    colors = {"fusion": "tab:red", "fk_only": "tab:blue", "imu_only": "tab:green", "star": "tab:purple"}
    for ax, (k, label) in zip(axes, panels):
        if k == "trans_err_cm":  # the root does not depend on the object head: one line
            ax.plot(t, as_arr(curves[heads[0]][k]), color="k", label="all heads (body)")
        else:
            for h in sorted(heads, key=lambda h: h == "fusion"):  # fusion drawn last, on top
                y = as_arr(curves[h][k])
                ax.plot(t[: len(y)], y, color=colors.get(h), label=HEAD_LABELS.get(h, h),
                        lw=2.0 if h == "fusion" else 1.3)
        n_run = np.asarray(curves.get("n_running", []))
        ends = t[1:][np.diff(n_run) < 0] if n_run.size == t.size else []
        for i, te in enumerate(ends):  # the pooled curve jumps where a sequence stops contributing
            ax.axvline(te, color="0.6", ls=":", lw=1, label="a sequence ends" if i == 0 else None)
        ax.set_xlabel("time since start (s)")
        ax.set_ylabel(f"cumulative mean {label}")
        ax.grid(alpha=0.3)
        ax.legend()
    proto = PROTOCOL_LABELS.get(curves.get("protocol", ""), curves.get("protocol", ""))
    fig.suptitle(title or f"Error vs time ({proto}, {curves.get('weighting', 'frame')}-weighted)")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
