"""The embedded synthetic dataset (DESIGN sections 2-4): build it, load a split, sample windows.

- ``make_sequence``: procedural motion (``imuhoi_jax.motion.synth.generate_motion``) -> IMU synthesis ->
  optional test-time IMU noise -> a validated ``Sequence``.
- ``build_dataset``: a folder of schema-1 files ``<split>_<idx:04d>.npz`` plus ``manifest.json``;
  every sequence's seeds come from ``np.random.SeedSequence(seed, spawn_key=(split_id, idx))``, so
  a set built with fewer sequences is a prefix of a bigger one with the same seed.
- ``load_split``: the sequences of one split, in memory, or (``lazy=True``) as ``SequenceFile``
  handles read on demand through a bounded ``SequenceCache``, for datasets larger than memory.
- ``WindowSampler``: deterministic, resumable training batches of fixed 120-frame windows cut
  from random 5-10 s crops of the sequences of one split (cut after the split: no leakage);
  ``Prefetcher`` makes its batches ahead in a background thread.
"""

from __future__ import annotations

import collections
import queue
import re
import threading
import time
import zipfile
from pathlib import Path

import numpy as np

from imuhoi_jax.io import data
from imuhoi_jax.motion import imu
from imuhoi_jax.io.data import ARRAY_KEYS, Sequence

SPLITS = ("train", "val", "test", "long")
_SPLIT_ID = {s: i for i, s in enumerate(SPLITS)}
TRAIN_DURATION_S = (5.0, 10.0)
LONG_DURATION_S = (60.0, 120.0)
DATASET_NAME = "imuhoi-synth"
_FILE_RE = re.compile(r"^(train|val|test|long)_\d{4}\.npz$")


def _default_motion_fn():
    from imuhoi_jax.motion.synth import generate_motion

    return generate_motion


def derive_seeds(seed: int, split: str, idx: int) -> dict:
    """Per-sequence seeds and draws: {"motion_seed", "noise_seed", "u"} (u in [0, 1) picks the
    duration). From ``np.random.SeedSequence(seed, spawn_key=(split_id, idx))``."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(_SPLIT_ID[split], int(idx)))
    rng = np.random.default_rng(ss)
    motion_seed, noise_seed = (int(x) for x in rng.integers(0, 2**31 - 1, size=2))
    return {"motion_seed": motion_seed, "noise_seed": noise_seed, "u": float(rng.random())}


def make_sequence(seed: int, duration_s: float, fps: float = 30.0, synth_config=None,
                  noise: imu.NoiseConfig | None = None, name: str = "", motion_fn=None,
                  noise_seed: int | None = None, dataset: str = DATASET_NAME) -> Sequence:
    """One synthetic sequence: motion from ``motion_fn`` (default ``synth.generate_motion``), IMUs
    by ``imu.synthesize_imus`` (joint positions; identity mounting, except the object IMU's
    ``obj_mount`` (3, 3) when the motion has one: a randomised grasp), then ``imu.apply_noise`` with
    ``noise`` (None or clean = exact readings) seeded by ``noise_seed`` (default: derived from
    ``seed``). The ground truth is the motion itself. -> validated ``Sequence`` with T frames,
    T = the generator's frame count (~ duration_s * fps).
    """
    motion_fn = motion_fn or _default_motion_fn()
    m = motion_fn(int(seed), float(duration_s), float(fps), synth_config)
    missing = [k for k in ("pose", "root", "joints", "global_rot", "offsets", "obj_pos", "obj_rot",
                           "contact", "foot_contact", "obj_moving") if k not in m]
    if missing:
        raise ValueError(f"make_sequence: the motion function returned no {missing}")
    imus = imu.synthesize_imus(m["global_rot"], m["joints"], m["obj_pos"], m["obj_rot"], fps,
                               vertices=m.get("vertices"), obj_mount=m.get("obj_mount"),
                               obj_ref_offset=m.get("obj_ref_offset"))
    if noise is not None and not noise.is_clean:
        if noise_seed is None:
            noise_seed = int(np.random.SeedSequence(int(seed), spawn_key=(7,)).generate_state(1)[0])
        imus = imu.apply_noise(imus, noise, noise_seed, fps)
    arrays = {k: m[k] for k in ARRAY_KEYS if k in m and k in data.GT_KEYS}
    arrays.update(imus)
    arrays.update(fps=float(fps), name=name or f"synth_{int(seed)}", dataset=dataset,
                  object=str(m.get("object", "")), subject=str(m.get("subject", "")),
                  activity=str(m.get("activity", "")))
    allow_nan = noise is not None and noise.nan_prob > 0
    return data.sequence_from_arrays(arrays, source=f"make_sequence(seed={seed})", allow_nan=allow_nan)


def _clear_dataset_dir(out: Path, overwrite: bool):
    existing = [p for p in out.iterdir() if p.name == data.MANIFEST or _FILE_RE.match(p.name)]
    if existing and not overwrite:
        raise FileExistsError(f"{out}: already holds a dataset ({len(existing)} files such as "
                              f"{existing[0].name}); pass overwrite=True (CLI: --overwrite)")
    for p in existing:
        p.unlink()


def build_dataset(out_dir, n_train: int, n_val: int, n_test: int, n_long: int, seed: int,
                  synth_config=None, noise: imu.NoiseConfig | None = None,
                  train_noise: imu.NoiseConfig | None = None, fps: float = 30.0,
                  progress: bool = True, motion_fn=None, overwrite: bool = False,
                  train_duration_s=TRAIN_DURATION_S, long_duration_s=LONG_DURATION_S,
                  name: str = DATASET_NAME) -> dict:
    """Generate the synthetic dataset into ``out_dir`` -> the manifest dict (also written).

    Splits train / val / test (durations uniform in ``train_duration_s``, 5-10 s) and long
    (``long_duration_s``, 60-120 s, for drift tests; its own split). ``noise`` is the test-time IMU
    noise of val, test and long (None = clean); ``train_noise`` that of train (default None: clean,
    training adds its own augmentation with ``imu.augment_imu_jax``). Single process.
    """
    from tqdm import tqdm

    counts = {"train": n_train, "val": n_val, "test": n_test, "long": n_long}
    for s, n in counts.items():
        if int(n) != n or n < 0:
            raise ValueError(f"build_dataset: n_{s} is {n!r}, expected an integer >= 0")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _clear_dataset_dir(out, overwrite)
    default_fn = motion_fn is None
    if default_fn:
        motion_fn = _default_motion_fn()
        if synth_config is None:
            from imuhoi_jax.motion.synth import SynthConfig

            synth_config = SynthConfig()
    split_noise = {s: (train_noise if s == "train" else noise) for s in SPLITS}
    splits = {s: [] for s in SPLITS}
    seqs = {}
    t0 = time.perf_counter()
    n_frames_total = 0
    with tqdm(total=sum(counts.values()), desc="synth", unit="seq", disable=not progress) as bar:
        for split in SPLITS:
            lo, hi = long_duration_s if split == "long" else train_duration_s
            for i in range(int(counts[split])):
                nm = f"{split}_{i:04d}"
                sd = derive_seeds(seed, split, i)
                dur = lo + (hi - lo) * sd["u"]
                seq = make_sequence(sd["motion_seed"], dur, fps, synth_config, split_noise[split],
                                    name=nm, motion_fn=motion_fn, noise_seed=sd["noise_seed"],
                                    dataset=name)
                data.save_sequence(seq, out / f"{nm}.npz", validate=False)  # make_sequence validated it
                splits[split].append(nm)
                seqs[nm] = {"split": split, "motion_seed": sd["motion_seed"],
                            "noise_seed": sd["noise_seed"], "duration_s": round(seq.duration_s, 6),
                            "n_frames": seq.n_frames, "object": seq.object, "activity": seq.activity,
                            "subject": seq.subject}
                n_frames_total += seq.n_frames
                bar.update(1)
    from imuhoi_jax import __version__

    fn_name = f"{getattr(motion_fn, '__module__', '?')}.{getattr(motion_fn, '__name__', type(motion_fn).__name__)}"

    manifest = {
        "schema": data.SCHEMA,
        "name": name,
        "source": f"synthetic: {fn_name} + imuhoi_jax.motion.imu.synthesize_imus",
        "created_by": f"imuhoi_jax {__version__} (imuhoi_jax.motion.dataset.build_dataset)",
        "fps": float(fps),
        "seed": int(seed),
        "splits": splits,
        "generator": None if synth_config is None else synth_config.to_dict(),
        "noise": {s: (None if nz is None else nz.to_dict()) for s, nz in split_noise.items()},
        "durations_s": {"train_val_test": list(train_duration_s), "long": list(long_duration_s)},
        "n_frames": n_frames_total,
        "sequences": seqs,
        "sha256": data.dataset_hash(out, list(seqs)),
    }
    data.write_manifest(out, manifest)
    manifest["build_seconds"] = time.perf_counter() - t0  # returned only: the file stays reproducible
    return manifest


def load_split(dataset_dir, split: str, allow_nan: bool = False, lazy: bool = False,
               cache_mb: float = 256.0) -> list:
    """The sequences of one split, in manifest order.

    lazy=False: -> list[Sequence], every file read and validated now. lazy=True: -> list of
    ``SequenceFile`` sharing one ``SequenceCache`` of ``cache_mb`` MB: only the archives' headers
    are read now (frame counts, fps, which keys, shapes: a bad header is an error naming the file
    and key now), the arrays when a window needs them (validated then, as by ``load_sequence``),
    so memory stays bounded by the cache whatever the dataset's size.
    """
    m = data.load_manifest(dataset_dir)
    if split not in m["splits"]:
        raise ValueError(f"{Path(dataset_dir) / data.MANIFEST}: no split '{split}' "
                         f"(splits: {sorted(m['splits'])})")
    paths = [Path(dataset_dir) / f"{n}.npz" for n in m["splits"][split]]
    if not lazy:
        return [data.load_sequence(p, allow_nan=allow_nan) for p in paths]
    cache = SequenceCache(cache_mb, allow_nan=allow_nan)
    return [SequenceFile(p, cache) for p in paths]


def _npz_headers(path, read=("fps", "name")) -> tuple[dict, dict]:
    """-> ({key: (shape, dtype)} of every ``.npy`` member of an ``.npz`` archive from its header,
    {key: value} of the (small) members named in ``read``), without reading the other arrays."""
    heads, values = {}, {}
    try:
        with zipfile.ZipFile(path) as zf:
            for name in zf.namelist():
                if not name.endswith(".npy"):
                    continue
                with zf.open(name) as f:
                    if name[:-4] in read:
                        a = np.lib.format.read_array(f, allow_pickle=False)
                        values[name[:-4]] = a
                        heads[name[:-4]] = (a.shape, a.dtype)
                        continue
                    version = np.lib.format.read_magic(f)
                    rd = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                    shape, _, dtype = rd(f)
                heads[name[:-4]] = (tuple(shape), dtype)
    except (zipfile.BadZipFile, ValueError, OSError) as e:
        raise ValueError(f"{path}: not a readable .npz file ({e})") from None
    return heads, values


def _schema_dtype(key, a):
    """An array of a file already validated, in the dtype ``data.load_sequence`` gives it."""
    return a.astype(np.bool_ if ARRAY_KEYS[key][1] == "bool" else np.float32, copy=False)


class SequenceCache:
    """Least-recently-used cache of sequences read from files, bounded in bytes.

    ``get(file, keys)`` -> Sequence. The first read of a file is ``data.load_sequence`` (every key,
    every check); later reads of a file already validated load only ``keys`` (the arrays the
    sampler gathers) without repeating the checks. The newest entry is kept even when it alone is
    larger than the bound. Thread-safe (the ``Prefetcher`` thread and the main thread share it).
    """

    def __init__(self, max_mb: float = 256.0, allow_nan: bool = False):
        if not max_mb > 0:
            raise ValueError(f"SequenceCache: max_mb is {max_mb}, expected > 0")
        self.max_bytes, self.allow_nan = int(max_mb * 2**20), bool(allow_nan)
        self._items: collections.OrderedDict = collections.OrderedDict()
        self._validated: set[str] = set()
        self._bytes, self._lock = 0, threading.Lock()
        self.hits = self.misses = 0

    def get(self, file: "SequenceFile", keys=None) -> Sequence:
        key = str(file.path)
        want = file.keys if keys is None else file.keys & set(keys)
        with self._lock:
            if key in self._items and want <= self._items[key][0].arrays().keys():
                self._items.move_to_end(key)
                self.hits += 1
                return self._items[key][0]
            validated = key in self._validated
        # outside the lock: reads overlap
        if validated:
            with np.load(file.path, allow_pickle=False) as z:
                seq = Sequence(fps=file.fps, name=file.name, **{k: _schema_dtype(k, z[k]) for k in want})
        else:
            seq = data.load_sequence(file.path, allow_nan=self.allow_nan)
        size = sum(a.nbytes for a in seq.arrays().values())
        with self._lock:
            self.misses += 1
            self._validated.add(key)
            if key in self._items:
                self._bytes -= self._items.pop(key)[1]
            self._items[key] = (seq, size)
            self._bytes += size
            while self._bytes > self.max_bytes and len(self._items) > 1:
                _, (_, n) = self._items.popitem(last=False)
                self._bytes -= n
        return seq

    @property
    def nbytes(self) -> int:
        return self._bytes


class SequenceFile:
    """A schema-1 file read on demand (``load_split(..., lazy=True)``).

    Known without reading the arrays: ``path``, ``name``, ``fps``, ``n_frames`` (T) and ``keys`` (the
    array keys present), from the archive's ``.npy`` headers, whose shapes are checked against the
    schema here (an error names the file and the key). ``load()`` -> the validated ``Sequence``
    through the shared cache.
    """

    def __init__(self, path, cache: SequenceCache):
        self.path, self._cache = Path(path), cache
        if not self.path.exists():
            raise FileNotFoundError(f"{self.path}: no such sequence file")
        heads, values = _npz_headers(self.path)
        missing = [k for k in ("schema", "fps", *data.REQUIRED_KEYS) if k not in heads]
        if missing:
            raise ValueError(f"{self.path}: missing required key '{missing[0]}'")
        T = None
        for k, (template, _) in ARRAY_KEYS.items():
            if k not in heads:
                continue
            shape = heads[k][0]
            if len(shape) != len(template) or any(t != "T" and t != d for t, d in zip(template, shape)):
                raise ValueError(f"{self.path}: key '{k}' has shape {shape}, expected {data._fmt_shape(template, None)}")
            if template[0] == "T":
                if T is not None and shape[0] != T:
                    raise ValueError(f"{self.path}: key '{k}' has {shape[0]} frames, expected T = {T} as in imu_acc")
                T = shape[0]
        self.keys = frozenset(k for k in ARRAY_KEYS if k in heads)
        self.n_frames = int(T)
        self.fps = float(values["fps"])
        self.name = str(values["name"]) if "name" in values else self.path.stem

    def load(self, keys=None) -> Sequence:
        """The sequence (all keys on its first read, validated; later, at least ``keys``)."""
        return self._cache.get(self, keys)

    def __repr__(self):
        return f"SequenceFile({str(self.path)!r}, n_frames={self.n_frames})"


def _present_keys(s) -> frozenset:
    if isinstance(s, SequenceFile):
        return s.keys
    return frozenset(k for k in ARRAY_KEYS if getattr(s, k) is not None)


# ----------------------------------------------------------------------------------- sampler


class WindowSampler:
    """Deterministic, resumable window batches for training.

    Each epoch e (rng from ``SeedSequence(seed, spawn_key=(e,))``) cuts every sequence into
    consecutive crops of random length in ``crop_s`` seconds (5-10 s), cuts each crop into
    consecutive ``window``-frame windows (a last, shorter window with at least ``min_valid`` frames
    is kept and padded by repeating its last frame; shorter remainders are dropped), shuffles all
    windows and groups them into batches of ``batch_size`` (the incomplete last batch is dropped).

    ``next_batch()`` -> dict of numpy arrays: every key of ``keys`` as (B, window, ...) (per-frame
    keys) or (B, ...) (``offsets``, ``obj_ref_offset``), ``mask`` (B, window) bool (False on padding),
    ``seq_index`` (B,) int32 and ``start`` (B,) int32 (source sequence and first frame).
    State = (epoch, position): ``state_dict()`` / ``load_state_dict()`` resume exactly.

    sequences: ``Sequence`` objects or ``SequenceFile`` handles (read on demand; same batches).
    rows: (lo, hi) to gather only rows lo:hi of every batch (B = hi - lo): one process's share of
    a global batch in multi-host training; the plan (and the state) is that of the whole batch.
    """

    def __init__(self, sequences: list, batch_size: int, window: int = 120, seed: int = 0,
                 crop_s=(5.0, 10.0), keys=None, min_valid: int = 60, shuffle: bool = True,
                 rows: tuple[int, int] | None = None):
        if not sequences:
            raise ValueError("WindowSampler: no sequences")
        fps = {float(s.fps) for s in sequences}
        if len(fps) != 1:
            raise ValueError(f"WindowSampler: sequences have different fps {sorted(fps)}; resample first")
        self.fps = fps.pop()
        if batch_size < 1 or window < 1 or not 1 <= min_valid <= window:
            raise ValueError(f"WindowSampler: need batch_size >= 1, window >= 1, 1 <= min_valid <= window; "
                             f"got {batch_size}, {window}, {min_valid}")
        lo, hi = (int(round(c * self.fps)) for c in crop_s)
        if not 1 <= lo <= hi:
            raise ValueError(f"WindowSampler: crop_s {crop_s} gives {lo}-{hi} frames, expected 1 <= lo <= hi")
        present = [_present_keys(s) for s in sequences]
        if keys is None:
            keys = [k for k in ARRAY_KEYS if all(k in p for p in present)]
        for k in keys:
            if k not in ARRAY_KEYS:
                raise ValueError(f"WindowSampler: unknown key '{k}'")
            missing = [s.name or str(i) for i, (s, p) in enumerate(zip(sequences, present)) if k not in p]
            if missing:
                raise ValueError(f"WindowSampler: key '{k}' is missing in sequences {missing[:5]}")
        self.sequences = list(sequences)
        self.keys = tuple(keys)
        self.batch_size, self.window, self.seed = int(batch_size), int(window), int(seed)
        self.crop_frames, self.min_valid, self.shuffle = (lo, hi), int(min_valid), bool(shuffle)
        self.epoch, self.position = 0, 0
        lo, hi = (0, self.batch_size) if rows is None else (int(rows[0]), int(rows[1]))
        if not 0 <= lo < hi <= self.batch_size:
            raise ValueError(f"WindowSampler: rows {rows} is not a non-empty slice of a batch of {batch_size}")
        self.rows = (lo, hi)
        self._plan_cache = (None, None)
        if self.batches_per_epoch(0) == 0:
            raise ValueError(f"WindowSampler: epoch 0 has {len(self._plan(0))} windows, fewer than "
                             f"batch_size {batch_size}")

    def _plan(self, epoch: int) -> np.ndarray:
        """(n_windows, 3) int64 rows (seq_index, start, n_valid) in batch order for ``epoch``."""
        if self._plan_cache[0] == epoch:
            return self._plan_cache[1]
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(int(epoch),)))
        rows = []
        lo, hi = self.crop_frames
        for i, s in enumerate(self.sequences):
            T, c0 = s.n_frames, 0
            while c0 < T:
                c1 = min(T, c0 + int(rng.integers(lo, hi + 1)))
                for w0 in range(c0, c1, self.window):
                    n = min(self.window, c1 - w0)
                    if n >= self.min_valid:
                        rows.append((i, w0, n))
                c0 = c1
        plan = np.asarray(rows, np.int64).reshape(-1, 3)
        if self.shuffle:
            plan = plan[rng.permutation(len(plan))]
        self._plan_cache = (epoch, plan)
        return plan

    def batches_per_epoch(self, epoch: int | None = None) -> int:
        """Number of full batches in ``epoch`` (default: the current one); crops vary per epoch."""
        return len(self._plan(self.epoch if epoch is None else epoch)) // self.batch_size

    def windows(self, epoch: int | None = None) -> np.ndarray:
        """The epoch's windows (n, 3) = (seq_index, start, n_valid), in batch order."""
        return self._plan(self.epoch if epoch is None else epoch).copy()

    def next_batch(self) -> dict:
        while self.position >= self.batches_per_epoch():
            if self.batches_per_epoch() == 0 and self.position == 0:
                raise ValueError(f"WindowSampler: epoch {self.epoch} has fewer windows than batch_size")
            self.epoch, self.position = self.epoch + 1, 0
        first = self.position * self.batch_size
        rows = self._plan(self.epoch)[first + self.rows[0]:first + self.rows[1]]
        self.position += 1
        return self._gather(rows)

    def _gather(self, rows) -> dict:
        W = self.window
        out = {}
        frame_idx = rows[:, 1:2] + np.minimum(np.arange(W)[None], rows[:, 2:3] - 1)  # edge padding
        seqs = [self.sequences[i] for i in rows[:, 0]]
        seqs = [s.load(self.keys) if isinstance(s, SequenceFile) else s for s in seqs]
        for k in self.keys:
            per_frame = ARRAY_KEYS[k][0][0] == "T"
            out[k] = np.stack([getattr(s, k)[idx] if per_frame else getattr(s, k) for s, idx in zip(seqs, frame_idx)])
        out["mask"] = np.arange(W)[None] < rows[:, 2:3]
        out["seq_index"] = rows[:, 0].astype(np.int32)
        out["start"] = rows[:, 1].astype(np.int32)
        return out

    def __iter__(self):
        while True:
            yield self.next_batch()

    def state_dict(self) -> dict:
        """JSON-serialisable state: where the next batch comes from, plus the settings it needs."""
        return {"epoch": int(self.epoch), "position": int(self.position), "seed": self.seed,
                "batch_size": self.batch_size, "window": self.window, "n_sequences": len(self.sequences)}

    def load_state_dict(self, state: dict) -> None:
        for k in ("seed", "batch_size", "window", "n_sequences"):
            if k in state and state[k] != self.state_dict()[k]:
                raise ValueError(f"WindowSampler.load_state_dict: '{k}' is {state[k]} in the state but "
                                 f"{self.state_dict()[k]} in this sampler")
        epoch, position = int(state["epoch"]), int(state["position"])
        if epoch < 0 or position < 0:
            raise ValueError(f"WindowSampler.load_state_dict: epoch {epoch}, position {position} must be >= 0")
        self.epoch, self.position = epoch, position


class Prefetcher:
    """The batches of a ``WindowSampler`` made ``depth`` ahead in a background thread, so that the
    training step does not wait for files to be read.

    ``next()`` -> (batch, sampler state after that batch): checkpoint that state, not the
    sampler's own (which is ahead), to resume exactly. ``transform(batch)`` runs in the thread too
    (e.g. dropping keys, placing on devices). ``close()`` stops the thread; an exception in the
    thread is raised by the next ``next()``.
    """

    def __init__(self, sampler: WindowSampler, depth: int = 2, transform=None):
        if depth < 1:
            raise ValueError(f"Prefetcher: depth is {depth}, expected >= 1")
        self._q: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._transform = transform or (lambda b: b)
        self._thread = threading.Thread(target=self._run, args=(sampler,), daemon=True, name="imuhoi-prefetch")
        self._thread.start()

    def _put(self, item) -> bool:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _run(self, sampler):
        try:
            while not self._stop.is_set():
                b = sampler.next_batch()
                if not self._put((self._transform(b), sampler.state_dict(), None)):
                    return
        except BaseException as e:  # handed to the consumer
            self._put((None, None, e))

    def next(self):
        batch, state, err = self._q.get()
        if err is not None:
            self.close()
            raise err
        return batch, state

    def close(self):
        self._stop.set()
        while self._thread.is_alive():
            try:
                self._q.get_nowait()
            except queue.Empty:
                self._thread.join(timeout=0.1)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
