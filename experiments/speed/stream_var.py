import os, sys, time, json
import jax, jax.numpy as jnp, numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
from imuhoi_jax import model, inputs
from imuhoi_jax.commands.bench import random_sequence
T = 300; cfg = model.ModelConfig()
params = model.init_params(jax.random.PRNGKey(0), cfg)
seq = random_sequence(T); init = inputs.init_from_ground_truth(seq)
frames = jax.tree.map(np.asarray, inputs.frames_from_arrays(seq))
fr = [jax.tree.map(lambda a: a[t], frames) for t in range(120)]
carry0 = jax.jit(model.init_carry, static_argnums=1)(params, cfg, init)
V = json.loads(sys.argv[1])
from imuhoi_jax import nn
def cell_cat(layer_p, x, h, c):
    w = jnp.concatenate([layer_p["w_ih"], layer_p["w_hh"]], 1).T
    gates = jnp.concatenate([x, h], -1) @ w + (layer_p["b_ih"] + layer_p["b_hh"])
    return nn._gates_to_state(gates, c)
orig_cell = nn.lstm_cell
orig_gates = nn._gates_to_state
progs = {}
for name, extra in V.items():
    opts = {**model.compiler_options(), **extra}
    nn.lstm_cell = cell_cat if extra.pop("cat", False) else orig_cell
    nn._gates_to_state = nn._gates_to_state_ref if extra.pop("sig", False) else orig_gates
    opts = {**model.compiler_options(), **extra}
    t0 = time.perf_counter()
    try:
        c = jax.jit(lambda c, f: model.step(params, cfg, c, f)).lower(carry0, fr[0]).compile(compiler_options=opts)
    except Exception as e:
        print(name, "failed", str(e)[:200]); continue
    print(f"{name}: compile {time.perf_counter() - t0:.1f}s", flush=True)
    progs[name] = (c, [])
outs = {}
for name, (c, ts) in progs.items():
    carry = carry0
    for f in fr[:20]: carry, o = c(carry, f)
    jax.block_until_ready(carry)
for r in range(3):
    for name, (c, ts) in progs.items():
        carry = carry0
        for f in fr:
            t0 = time.perf_counter(); carry, o = c(carry, f); jax.block_until_ready((carry, o)); ts.append(time.perf_counter() - t0)
        outs[name] = np.asarray(o.obj_pos)
first = next(iter(outs.values()))
for name, (c, ts) in progs.items():
    print(f"{name:20s} median {np.median(ts)*1e3:.3f} ms p10 {np.percentile(ts, 10)*1e3:.3f} diff {np.abs(outs[name]-first).max():.1e} load {os.getloadavg()[0]:.2f}")
