"""`imuhoi bench`: offline throughput and streaming latency of the IMU-HOI model.

Random weights (the numbers do not depend on their values), default model sizes unless
``--config`` says otherwise, a random IMU sequence of T frames. Measures:
- offline: ``model.jit_run`` (``jit(vmap(run))``; batches of >= 8 sequences per device split over
  the CPU devices, one per core by default, ``--cpu-devices``) frames/s at each batch size B
  (B * T frames per call; the best of ``--repeats`` calls after one warm-up call: on a shared
  machine the best is the least disturbed; the median is recorded too);
- compile_s: the first-call cost of ``jit(run)`` at B = 1 (trace + lower + compile);
- streaming at B = 1, ms per frame (median over ``--stream-frames`` frames after 30 warm-up
  frames; each frame waits for its outputs; p10 recorded too) of ``model.make_step`` (parameters
  baked in as constants: what ``imuhoi infer --stream`` runs) and, alternating frame by frame, of
  ``jit(model.step)`` with the parameters as arguments;
- FLOPs per frame: XLA's ``cost_analysis()`` of the compiled *step* (one frame, no loops, so the
  count is exact for what XLA runs) and an analytic count of the per-frame matmuls from the
  parameter shapes (2 * rows * cols per weight matrix, init MLPs excluded).
- training (``--compare-torch`` or ``--train``): frames/s of the real Stage II+III joint training
  step of ``imuhoi train`` (``train._stage_fns(..., "joint")``: inputs from the raw windows,
  forward, loss, backward, AdamW with clipping; no augmentation) on ``--train-batch`` windows of
  ``--train-frames`` frames of a synthetic sequence.
``--compare-torch`` times the PyTorch twin (``experiments/torch_twin.py``: nn.LSTM over whole
sequences, Stage III as the official per-frame loop, ``torch.inference_mode``) on the same
weights and inputs, interleaved with the JAX calls round by round, and adds ``"torch"`` (the same
figures plus ``train_frames_per_s``) and ``"ratios"`` (> 1: JAX faster) to the JSON. torch runs
every figure with 1 thread and with all cores' threads, interleaved, and reports the faster
(``"threads"``: which, per figure; ``"by_threads"``: both; one count for all figures, picked on a
short probe, was the wrong one for the others: under load OpenMP with 2 threads on 2 busy cores
was 14x slower than 1 thread, on a quiet machine 2 threads won at B = 64), JAX with XLA's default threading and
one CPU device per core (``JAX_NUM_CPU_DEVICES``; the training step on one device, ``--train-devices``).
The machine is shared (2 cores here): the load average before, during and after is recorded.
"""

HELP = "offline frames/s and streaming ms/frame of the model (random weights), --json to save"
EXAMPLE = "imuhoi bench --compare-torch --json bench.json"


def add_arguments(p):
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--config", metavar="FILE", help="model config JSON (default: ModelConfig())")
    p.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 8, 64], help="offline batch sizes")
    p.add_argument("--frames", type=int, default=300, help="sequence length T of the offline runs")
    p.add_argument("--repeats", type=int, default=5, help="timed offline calls per batch size (best is reported)")
    p.add_argument("--stream-frames", type=int, default=300, help="timed streaming frames")
    p.add_argument("--fuse-heads", type=int, choices=(0, 1), help="override cfg.fuse_heads (streaming step)")
    p.add_argument("--fuse-heads-offline", type=int, choices=(0, 1), help="override cfg.fuse_heads_offline (run)")
    p.add_argument("--unroll", type=int, help="override cfg.unroll (lax.scan unroll of the LSTM layers)")
    p.add_argument("--xla-options", type=int, choices=(0, 1), default=1,
                   help="compile with model.compiler_options() (1, default) or XLA's defaults (0)")
    p.add_argument("--compare-torch", action="store_true",
                   help="also time the PyTorch twin (experiments/torch_twin.py), interleaved; needs torch")
    p.add_argument("--train", action="store_true", help="also time the joint training step (implied by --compare-torch)")
    p.add_argument("--train-batch", type=int, default=16, help="windows per training step")
    p.add_argument("--train-frames", type=int, default=120, help="frames per training window")
    p.add_argument("--cpu-devices", type=int, metavar="N",
                   help="JAX CPU devices (one per core; JAX_NUM_CPU_DEVICES): large offline batches are split over "
                        "them (model.jit_run). Default: the JAX_NUM_CPU_DEVICES of the environment, else the number of "
                        "cores; 1 = the single-device programs")
    p.add_argument("--train-devices", type=int, default=1, metavar="N",
                   help="the training step data parallel over N devices as `imuhoi train --devices N` (default 1: "
                        "2 CPU devices were slower here)")


def random_sequence(T: int, seed: int = 0) -> dict:
    """A random schema-1 sequence with frame-0 ground truth (for S0)."""
    import numpy as np

    from imuhoi_jax.model import body
    from imuhoi_jax import geometry

    rng = np.random.default_rng(seed)
    R = np.asarray(geometry.axis_angle_to_matrix(np.cumsum(rng.normal(0, 0.05, (T, 7, 3)), 0).astype(np.float32)))
    pose = np.asarray(geometry.axis_angle_to_matrix(rng.normal(0, 0.2, (T, 24, 3)).astype(np.float32)))
    return {
        "imu_acc": rng.normal(0, 2, (T, 6, 3)).astype(np.float32), "imu_ori": R[:, :6],
        "obj_imu_acc": rng.normal(0, 2, (T, 3)).astype(np.float32), "obj_imu_ori": R[:, 6], "fps": 30.0,
        "pose": pose, "root": np.tile(np.float32([0, 1, 0]), (T, 1)), "offsets": body.default_offsets(),
        "obj_pos": np.tile(np.float32([0.3, 1.0, 0.3]), (T, 1)), "obj_rot": R[:, 6],
    }  # fmt: skip


def analytic_flops(params) -> int:
    """2 * rows * cols for every per-frame weight matrix (Linear w, LSTM w_ih and w_hh); the
    rnn_with_init init MLPs run once per sequence and are excluded."""
    import jax

    total = 0
    for path, leaf in jax.tree_util.tree_flatten_with_path(params)[0]:
        keys = [getattr(k, "key", None) for k in path]
        if "init_net" in keys or leaf.ndim != 2:
            continue
        if keys[-1] in ("w", "w_ih", "w_hh"):
            total += 2 * leaf.shape[0] * leaf.shape[1]
    return total


def _loadavg():
    try:
        with open("/proc/loadavg") as f:
            return float(f.read().split()[0])
    except OSError:
        return None


class Bench:
    """Compiled offline and streaming functions of one config, timed on demand (so that several
    configs can be timed interleaved on a shared machine)."""

    def __init__(self, cfg, batch_sizes=(1, 8, 64), T=300, stream_frames=300, xla_options=True, devices=None):
        import time

        import jax
        import numpy as np

        from imuhoi_jax.model import inputs, pipeline as model

        self.cfg, self.T, self.batch_sizes = cfg, T, tuple(batch_sizes)
        self.xla_options = opts = model.compiler_options() if xla_options else {}
        self.params = params = model.init_params(jax.random.PRNGKey(0), cfg)
        seq = random_sequence(T)
        init = inputs.init_from_ground_truth(seq)
        x = inputs.prepare_inputs(seq, cfg, init)
        self.x, self.init = x, init
        t0 = time.perf_counter()
        jax.jit(lambda p, x, i: model.run(p, cfg, x, i)).lower(params, x, init).compile(compiler_options=opts)
        self.compile_s = time.perf_counter() - t0
        self.offline, self.offline_split = {}, {}
        jr = model.jit_run(cfg, devices=devices)  # split over the CPU devices where that is faster
        self.devices = len(jr.devices)
        for B in self.batch_sizes:
            xb, ib = inputs.stack_trees([x] * B), inputs.stack_trees([init] * B)
            f = jr.for_batch(B)
            if not xla_options:
                f = jax.jit(jax.vmap(lambda p, x, i: model.run(p, cfg, x, i), in_axes=(None, 0, 0)))
            pb, xb, ib = jr.place(params, xb, ib) if xla_options else (params, xb, ib)
            c = f.lower(pb, xb, ib).compile(compiler_options=opts)
            jax.block_until_ready(c(pb, xb, ib))  # warm-up
            self.offline[B] = (c, pb, xb, ib)
            self.offline_split[str(B)] = bool(xla_options and jr.split(B))
        jstep = jax.jit(lambda p, c, fr: model.step(p, cfg, c, fr))
        self.carry0 = jax.jit(model.init_carry, static_argnums=1)(params, cfg, init)
        frames = jax.tree.map(np.asarray, inputs.frames_from_arrays(seq))
        self.frames = [jax.tree.map(lambda a: a[t % T], frames) for t in range(stream_frames)]
        t0 = time.perf_counter()
        self.step = jstep.lower(params, self.carry0, self.frames[0]).compile(compiler_options=opts)
        self.step_compile_s = time.perf_counter() - t0
        t0 = time.perf_counter()  # model.make_step: the parameters as compile-time constants
        const = jax.jit(lambda c, f: model.step(params, cfg, c, f))  # = model.make_step, options below
        self.step_const = const.lower(self.carry0, self.frames[0]).compile(compiler_options=opts)
        self.step_const_compile_s = time.perf_counter() - t0
        cost = self.step.cost_analysis()
        cost = cost[0] if isinstance(cost, (list, tuple)) else cost
        self.flop_xla = float(cost["flops"]) if cost and "flops" in cost else None
        self.flop_analytic = analytic_flops(params)
        self.offline_times = {B: [] for B in self.batch_sizes}
        self.stream_times, self.stream_const_times = [], []
        carry = carry2 = self.carry0
        for f in self.frames[:30]:  # warm-up
            carry, out = self.step(params, carry, f)
            carry2, out = self.step_const(carry2, f)
        jax.block_until_ready((carry, carry2))

    def time_offline(self, B):
        import time

        import jax

        c, pb, xb, ib = self.offline[B]
        t = time.perf_counter()
        jax.block_until_ready(c(pb, xb, ib))
        self.offline_times[B].append(time.perf_counter() - t)

    def time_stream(self, n=None):
        self.time_stream_frames(slice(None, n))

    def time_stream_frames(self, sl):
        """Stream ``self.frames[sl]`` from the initial carry."""
        import time

        import jax

        carry = carry2 = self.carry0
        for f in self.frames[sl]:  # the two step variants alternate frame by frame
            t = time.perf_counter()
            carry, out = self.step(self.params, carry, f)
            jax.block_until_ready((carry, out))
            t1 = time.perf_counter()
            carry2, out = self.step_const(carry2, f)
            jax.block_until_ready((carry2, out))
            self.stream_times.append(t1 - t)
            self.stream_const_times.append(time.perf_counter() - t1)

    def result(self) -> dict:
        import os

        import jax
        import numpy as np

        off = {str(B): self.T * B / min(v) for B, v in self.offline_times.items()}
        off_med = {str(B): self.T * B / float(np.median(v)) for B, v in self.offline_times.items()}
        st = np.array(self.stream_const_times) * 1e3
        st_arg = np.array(self.stream_times) * 1e3
        flop = self.flop_xla or float(self.flop_analytic)
        return {
            "flop_per_frame": flop, "compile_s": self.compile_s,
            "offline_frames_per_s": off, "stream_ms_per_frame": float(np.median(st)),
            "flop_source": "xla cost_analysis of the compiled step" if self.flop_xla else "analytic",
            "flop_per_frame_xla": self.flop_xla, "flop_per_frame_analytic": self.flop_analytic,
            "offline_frames_per_s_median": off_med, "offline_repeats": len(next(iter(self.offline_times.values()))),
            "stream_ms_per_frame_p10": float(np.percentile(st, 10)), "stream_ms_per_frame_mean": float(st.mean()),
            "stream_ms_per_frame_params_as_args": float(np.median(st_arg)),
            "stream_ms_per_frame_params_as_args_p10": float(np.percentile(st_arg, 10)),
            "stream_frames": int(st.size), "step_compile_s": self.step_const_compile_s,
            "step_params_as_args_compile_s": self.step_compile_s, "T": self.T,
            "config": self.cfg.to_dict(), "jax": jax.__version__, "device": str(jax.devices()[0]),
            "cpu_count": os.cpu_count(), "xla_flags": os.environ.get("XLA_FLAGS", ""), "xla_options": self.xla_options,
            "devices": self.devices, "offline_split_over_devices": self.offline_split,
            "timing": "offline: best of the repeats (B * T frames per call); stream: median per frame, each "
                      "frame waits for its outputs; stream_ms_per_frame = model.make_step (parameters as "
                      "compile-time constants, what `imuhoi infer --stream` runs), *_params_as_args = "
                      "jit(model.step) with the parameters as arguments",
        }  # fmt: skip


def train_windows(n: int, W: int, fps: float = 30.0, seed: int = 0) -> dict:
    """n consecutive W-frame windows of one synthetic sequence, in the sampler's batch layout
    (``train.SAMPLER_KEYS`` as (n, W, ...), offsets (n, 24, 3), mask (n, W) all True)."""
    import numpy as np

    from imuhoi_jax.motion import dataset
    from imuhoi_jax.train import loop as train

    seq = dataset.make_sequence(seed, n * W / fps + 1.0, fps)
    out = {}
    for k in train.SAMPLER_KEYS:
        v = np.asarray(getattr(seq, k))
        out[k] = np.stack([v] * n) if k == "offsets" else np.stack([v[i * W : (i + 1) * W] for i in range(n)])
    out["mask"] = np.ones((n, W), bool)
    return out


def _times(ts, frames):
    """-> (best frames/s, median frames/s) of a list of seconds per call of ``frames`` frames."""
    import numpy as np

    return frames / min(ts), frames / float(np.median(ts))


class TrainBench:
    """The real joint (Stage II + III) training step of ``imuhoi train`` (no augmentation)."""

    def __init__(self, cfg, params, batch, devices=1):
        import json
        import time

        import jax
        import jax.numpy as jnp

        from imuhoi_jax.train import distributed, loop as train

        n = batch["mask"].shape[0]
        self.devices = devices if devices > 1 and n % devices == 0 else 1  # as `imuhoi train --devices N`
        mesh = distributed.make_mesh(self.devices) if self.devices > 1 else None
        tcfg = train.TrainConfig(augment={}, batch_size=n, window=batch["mask"].shape[1])
        tx, step, _ = train._stage_fns(cfg, json.dumps(tcfg.to_dict(), sort_keys=True), "joint", mesh)
        self.batch = jax.tree.map(jnp.asarray, batch)
        self.state = {"params": params, "opt_state": tx.init(params), "step": jnp.array(0, jnp.int32),
                      "rng": jax.random.key_data(jax.random.PRNGKey(0))}  # fmt: skip
        if mesh is not None:
            self.state = jax.device_put(self.state, distributed.replicated(mesh))
            self.batch = jax.device_put(self.batch, distributed.batch_sharding(mesh))
        t0 = time.perf_counter()
        self.step = step.lower(self.state, self.batch).compile()
        self.compile_s = time.perf_counter() - t0
        self.frames = int(batch["mask"].size)
        self.times = []
        self.state, loss, _ = self.step(self.state, self.batch)  # warm-up
        jax.block_until_ready(loss)

    def time(self):
        import time

        import jax

        t = time.perf_counter()
        self.state, loss, _ = self.step(self.state, self.batch)
        jax.block_until_ready((self.state, loss))
        self.times.append(time.perf_counter() - t)

    def result(self) -> dict:
        best, med = _times(self.times, self.frames)
        return {"train_frames_per_s": best, "train_frames_per_s_median": med, "train_compile_s": self.compile_s,
                "train_steps": len(self.times), "train_devices": self.devices}  # fmt: skip


def load_torch_twin():
    """-> the ``experiments.torch_twin`` module (a source checkout's experiments/), or raise
    RuntimeError with what is missing."""
    import importlib.util
    from pathlib import Path

    try:
        import torch  # noqa: F401
    except ImportError:
        raise RuntimeError("--compare-torch needs PyTorch: pip install torch (or the package's 'test' extra)") from None
    path = Path(__file__).resolve().parents[2] / "experiments" / "torch_twin.py"
    if not path.exists():
        raise RuntimeError(f"--compare-torch needs experiments/torch_twin.py of a source checkout (not found at {path})")
    spec = importlib.util.spec_from_file_location("imuhoi_torch_twin", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class TorchBench:
    """The PyTorch twin on the same weights and inputs as a ``Bench`` (offline, streaming, training)."""

    def __init__(self, b: "Bench", train_batch=None):
        import copy
        import os

        import numpy as np
        import torch

        tw = self.tw = load_torch_twin()
        self.T, self.batch_sizes = b.T, b.batch_sizes
        self.twin = tw.TorchIMUHOI.from_params(b.params, b.cfg)
        x1, i1 = tw.inputs_to_torch(b.x, b.init, batch=False)
        self.offline = {B: ({k: v.expand(B, *v.shape[1:]).contiguous() for k, v in x1.items()},
                            {k: v.expand(B, *v.shape[1:]).contiguous() for k, v in i1.items()}) for B in self.batch_sizes}  # fmt: skip
        self.init = b.init
        self.frames = [type(f)(**{k: torch.from_numpy(np.array(getattr(f, k))) for k in ("imu_acc", "imu_ori", "obj_acc", "obj_ori")})
                       for f in b.frames]  # fmt: skip
        # every figure is timed with 1 thread and with all cores, interleaved, and reports the faster
        # (one count picked on a probe was the wrong one for the other batch sizes)
        self.thread_counts = sorted({1, os.cpu_count() or 1})
        self.offline_times = {n: {B: [] for B in self.batch_sizes} for n in self.thread_counts}
        self.stream_times = {n: [] for n in self.thread_counts}
        self.train_times = {n: [] for n in self.thread_counts}
        self.train_step = None
        if train_batch is not None:
            self.train_twin = copy.deepcopy(self.twin)
            self.train_step = tw.make_train_step(self.train_twin)
            self.train_batch = {k: torch.from_numpy(np.asarray(v)) for k, v in train_batch.items()}
            self.train_frames = int(train_batch["mask"].size)
            self.train_step(self.train_batch)  # warm-up
        for B in self.batch_sizes:  # warm-up
            with torch.inference_mode():
                self.twin.forward_batch(*self.offline[B])

    def _threads(self):
        """Yield each thread count in turn, torch set to it."""
        import torch

        for n in self.thread_counts:
            torch.set_num_threads(n)
            yield n

    def time_offline(self, B):
        import time

        import torch

        for n in self._threads():
            t = time.perf_counter()
            with torch.inference_mode():
                self.twin.forward_batch(*self.offline[B])
            self.offline_times[n][B].append(time.perf_counter() - t)

    def time_stream_frames(self, sl):
        import time

        for n in self._threads():
            carry = self.twin.init_carry(self.init)
            for f in self.frames[sl]:
                t = time.perf_counter()
                carry, out = self.twin.step(carry, f)
                self.stream_times[n].append(time.perf_counter() - t)

    def time_train(self):
        import time

        for n in self._threads():
            t = time.perf_counter()
            self.train_step(self.train_batch)
            self.train_times[n].append(time.perf_counter() - t)

    def result(self) -> dict:
        import numpy as np
        import torch

        by = {}  # thread count -> that count's figures
        for n in self.thread_counts:
            off = {str(B): _times(v, self.T * B) for B, v in self.offline_times[n].items()}
            st = np.array(self.stream_times[n]) * 1e3
            by[n] = {"offline_frames_per_s": {B: v[0] for B, v in off.items()},
                     "offline_frames_per_s_median": {B: v[1] for B, v in off.items()},
                     "stream_ms_per_frame": float(np.median(st)), "stream_ms_per_frame_p10": float(np.percentile(st, 10))}  # fmt: skip
            if self.train_times[n]:
                by[n]["train_frames_per_s"], by[n]["train_frames_per_s_median"] = _times(self.train_times[n], self.train_frames)
        sizes = [str(B) for B in self.batch_sizes]

        def faster(get, better=max):  # the thread count whose figure ``get(by[n])`` is better
            return better(self.thread_counts, key=lambda n: get(by[n]))

        threads = {f"offline_{B}": faster(lambda r, B=B: r["offline_frames_per_s"][B]) for B in sizes}
        threads["stream"] = faster(lambda r: r["stream_ms_per_frame"], min)
        res = {k: {B: by[threads[f"offline_{B}"]][k][B] for B in sizes}
               for k in ("offline_frames_per_s", "offline_frames_per_s_median")}  # fmt: skip
        res.update({k: by[threads["stream"]][k] for k in ("stream_ms_per_frame", "stream_ms_per_frame_p10")})
        res.update({
            "stream_frames": len(self.stream_times[threads["stream"]]), "torch": torch.__version__,
            "structure": "nn.LSTM over whole sequences (Stages I, II), Stage III the official per-frame loop, "
                         "torch.inference_mode; streaming: every rnn one frame per call",
        })  # fmt: skip
        if self.train_times[self.thread_counts[0]]:
            threads["train"] = faster(lambda r: r["train_frames_per_s"])
            res.update({k: by[threads["train"]][k] for k in ("train_frames_per_s", "train_frames_per_s_median")})
        res["threads"] = threads  # the faster thread count of each figure
        res["by_threads"] = {str(n): r for n, r in by.items()}
        return res


def ratios(jax_res: dict, torch_res: dict) -> dict:
    """JAX over torch (> 1: JAX faster) for every figure both have; streaming as torch ms / JAX ms."""
    out = {"offline_frames_per_s": {B: v / torch_res["offline_frames_per_s"][B]
                                    for B, v in jax_res["offline_frames_per_s"].items()},
           "stream_ms_per_frame": torch_res["stream_ms_per_frame"] / jax_res["stream_ms_per_frame"]}  # fmt: skip
    if "train_frames_per_s" in jax_res and "train_frames_per_s" in torch_res:
        out["train_frames_per_s"] = jax_res["train_frames_per_s"] / torch_res["train_frames_per_s"]
    return out


def run_bench(cfg, batch_sizes=(1, 8, 64), T=300, repeats=5, stream_frames=300, progress=True,
              compare_torch=False, train=False, train_batch=16, train_frames=120, xla_options=True,
              devices=None, train_devices=1) -> dict:
    """Bench one config. -> dict with flop_per_frame, compile_s, offline_frames_per_s
    {str(B): frames/s (best of ``repeats``)}, stream_ms_per_frame (median) and details; with
    ``train`` (or ``compare_torch``) train_frames_per_s; with ``compare_torch`` also "torch" and
    "ratios". JAX and torch calls alternate round by round (each round: every batch size, a
    1/``repeats`` share of the streaming frames, one training step), so load changes hit both."""
    import sys

    from tqdm import tqdm

    train = train or compare_torch
    tw = load_torch_twin() if compare_torch else None  # fail before compiling anything
    bar = tqdm(total=2 + repeats + bool(compare_torch), desc="bench (compile, repeats)", file=sys.stderr,
               disable=not progress)  # fmt: skip
    load0 = _loadavg()
    b = Bench(cfg, batch_sizes, T, stream_frames, xla_options, devices)
    batch = train_windows(train_batch, train_frames, cfg.fps) if train else None
    tb = TrainBench(cfg, b.params, batch, train_devices) if train else None
    bar.update(1)
    t = TorchBench(b, batch) if tw is not None else None
    if t is not None:
        bar.update(1)
    per_round = -(-stream_frames // repeats)
    loads = []
    for r in range(repeats):
        for B in b.batch_sizes:
            b.time_offline(B)
            if t is not None:
                t.time_offline(B)
        sl = slice(r * per_round, (r + 1) * per_round)
        b.time_stream_frames(sl)
        if t is not None:
            t.time_stream_frames(sl)
        if tb is not None:
            tb.time()
            if t is not None:
                t.time_train()
        loads.append(_loadavg())
        bar.update(1)
    bar.update(1)
    bar.close()
    res = {**b.result(), **(tb.result() if tb else {}), "load_avg_before": load0, "load_avg_during": loads,
           "load_avg_after": _loadavg()}  # fmt: skip
    if t is not None:
        res["torch"] = {"flop_per_frame": res["flop_per_frame"], "compile_s": None, **t.result()}
        res["ratios"] = ratios(res, res["torch"])
    return res


def set_cpu_devices(n=None):
    """JAX's CPU device count (``jax_num_cpu_devices``): n, else ``JAX_NUM_CPU_DEVICES`` from the
    environment, else the number of cores. Takes effect only before JAX's backend starts: after,
    an explicit n that differs is a RuntimeError, a default keeps the running count."""
    import os

    import jax

    asked = n
    if n is None:
        n = int(os.environ.get("JAX_NUM_CPU_DEVICES") or os.cpu_count() or 1)
    if n < 1:
        raise RuntimeError(f"--cpu-devices {n}: expected >= 1")
    try:
        jax.config.update("jax_num_cpu_devices", n)
    except RuntimeError as e:  # the backend already started (only in-process callers)
        if asked is not None and len(jax.devices("cpu")) != n:
            raise RuntimeError(f"--cpu-devices {n}: JAX already started with {len(jax.devices('cpu'))} ({e})") from None


def main(args) -> int:
    import dataclasses
    import json
    import sys

    from imuhoi_jax.model import pipeline as model

    try:
        if args.config:
            with open(args.config) as f:
                cfg = model.ModelConfig.from_json(f.read())
        else:
            cfg = model.ModelConfig()
        over = {}
        if args.fuse_heads is not None:
            over["fuse_heads"] = bool(args.fuse_heads)
        if args.fuse_heads_offline is not None:
            over["fuse_heads_offline"] = bool(args.fuse_heads_offline)
        if args.unroll is not None:
            over["unroll"] = args.unroll
        cfg = dataclasses.replace(cfg, **over)
    except (OSError, ValueError) as e:
        print(f"imuhoi bench: error: {e}", file=sys.stderr)
        return 2
    try:
        set_cpu_devices(args.cpu_devices)
        res = run_bench(cfg, args.batch_sizes, args.frames, args.repeats, args.stream_frames,
                        compare_torch=args.compare_torch, train=args.train, train_batch=args.train_batch,
                        train_frames=args.train_frames, xla_options=bool(args.xla_options),
                        train_devices=args.train_devices)  # fmt: skip
    except RuntimeError as e:
        print(f"imuhoi bench: error: {e}", file=sys.stderr)
        return 2
    print(f"model: {res['flop_per_frame'] / 1e6:.2f} MFLOP/frame ({res['flop_source']}; analytic "
          f"{res['flop_per_frame_analytic'] / 1e6:.2f}), first-call compile of run {res['compile_s']:.1f} s, "
          f"step {res['step_compile_s']:.1f} s")  # fmt: skip
    for B, v in res["offline_frames_per_s"].items():
        split = f", split over {res['devices']} CPU devices" if res["offline_split_over_devices"].get(B) else ""
        print(f"offline  B={B:>3}  T={res['T']}: {v:10.0f} frames/s (best of {res['offline_repeats']}{split})")
    print(f"stream   B=  1: {res['stream_ms_per_frame']:.3f} ms/frame (model.make_step, median; p10 "
          f"{res['stream_ms_per_frame_p10']:.3f}); jit(step) with parameters as arguments: "
          f"{res['stream_ms_per_frame_params_as_args']:.3f}")
    if "train_frames_per_s" in res:
        print(f"train    {args.train_batch} x {args.train_frames}: {res['train_frames_per_s']:10.0f} frames/s "
              f"(joint Stage II+III step, best of {res['train_steps']}, {res['train_devices']} device(s); "
              f"compile {res['train_compile_s']:.1f} s)")
    if "torch" in res:
        tr, ra = res["torch"], res["ratios"]
        th = tr["threads"]
        print(f"torch {tr['torch']}, each figure the faster of {' and '.join(tr['by_threads'])} thread(s); "
              "ratio = JAX / torch (> 1: JAX faster)")
        for B, v in tr["offline_frames_per_s"].items():
            print(f"torch offline B={B:>3}: {v:10.0f} frames/s   ratio {ra['offline_frames_per_s'][B]:.2f}x"
                  f"   ({th[f'offline_{B}']} thread(s))")
        print(f"torch stream  B=  1: {tr['stream_ms_per_frame']:.3f} ms/frame   ratio {ra['stream_ms_per_frame']:.2f}x"
              f"   ({th['stream']} thread(s))")
        if "train_frames_per_s" in ra:
            print(f"torch train        : {tr['train_frames_per_s']:10.0f} frames/s   ratio {ra['train_frames_per_s']:.2f}x"
                  f"   ({th['train']} thread(s))")
    print(f"load average before/after: {res['load_avg_before']} / {res['load_avg_after']} on {res['cpu_count']} cores "
          "(a shared machine: other jobs slow these numbers down)")  # fmt: skip
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
        print(f"wrote {args.json}")
    return 0
