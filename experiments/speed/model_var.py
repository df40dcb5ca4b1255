"""model-level variants, interleaved: python model_var.py VAR1,VAR2 B1,B2 [rounds]"""
import sys, time, os, dataclasses
import jax, jax.numpy as jnp, numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
from imuhoi_jax import model, nn, inputs
from imuhoi_jax.commands.bench import random_sequence
import importlib.util
spec = importlib.util.spec_from_file_location("variants", str(__import__("pathlib").Path(__file__).with_name("variants.py"))); V = importlib.util.module_from_spec(spec); spec.loader.exec_module(V)
names = sys.argv[1].split(","); Bs = [int(b) for b in sys.argv[2].split(",")]; rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 3
cfg0 = model.ModelConfig(); T = 300
params = model.init_params(jax.random.PRNGKey(0), cfg0)
seq = random_sequence(T); init = inputs.init_from_ground_truth(seq); x = inputs.prepare_inputs(seq, cfg0, init)
progs = {}
for B in Bs:
    xb, ib = inputs.stack_trees([x] * B), inputs.stack_trees([init] * B)
    ref = None
    for n in names:
        with V.VARIANTS[n]() as cfg:
            cfg = cfg or cfg0
            jr = model.jit_run(cfg)
            f = jr.for_batch(B); pb, xb, ib = jr.place(params, xb, ib)
            t0 = time.perf_counter(); c = f.lower(pb, xb, ib).compile(); ct = time.perf_counter() - t0
        o = c(pb, xb, ib)
        d = {k: float(np.abs(np.asarray(getattr(o, k)) - np.asarray(getattr(ref, k))).max()) for k in ("obj_pos", "joints", "pose")} if ref is not None else {}
        ref = ref if ref is not None else o
        progs[(n, B)] = (c, pb, xb, ib, [])
        print(f"compiled {n} B={B}: {ct:.1f}s  diff vs first {d}", flush=True)
for r in range(rounds):
    for (n, B), (c, pb, xb, ib, ts) in progs.items():
        t0 = time.perf_counter(); jax.block_until_ready(c(pb, xb, ib)); ts.append(time.perf_counter() - t0)
for (n, B), (c, pb, xb, ib, ts) in progs.items():
    print(f"B={B:3d} {n:14s} best {B*T/min(ts):8.0f} fr/s  med {B*T/np.median(ts):8.0f}  load {os.getloadavg()[0]:.2f}")
