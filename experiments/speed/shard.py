import os, sys, time
import jax, jax.numpy as jnp, numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
from imuhoi_jax import model, inputs
from imuhoi_jax.commands.bench import random_sequence
T = 300; cfg = model.ModelConfig()
params = model.init_params(jax.random.PRNGKey(0), cfg)
seq = random_sequence(T); init = inputs.init_from_ground_truth(seq); x = inputs.prepare_inputs(seq, cfg, init)
print(jax.devices())
res = {}
for B in [int(b) for b in sys.argv[1].split(",")]:
    xb, ib = inputs.stack_trees([x] * B), inputs.stack_trees([init] * B)
    f = model.jit_run(cfg)
    c1 = f.lower(params, xb, ib).compile()
    o1 = c1(params, xb, ib)
    mesh = Mesh(np.array(jax.devices()), ("b",))
    sh = NamedSharding(mesh, P("b")); rep = NamedSharding(mesh, P())
    xs = jax.device_put((xb, ib), sh); ps = jax.device_put(params, rep)
    t0 = time.perf_counter()
    c2 = f.lower(ps, *xs).compile(); print("compile sharded", time.perf_counter() - t0)
    o2 = c2(ps, *xs)
    print("diff", float(jnp.abs(o1.obj_pos - np.asarray(o2.obj_pos)).max()))
    ts = {1: [], 2: []}
    for r in range(4):
        t0 = time.perf_counter(); jax.block_until_ready(c1(params, xb, ib)); ts[1].append(time.perf_counter() - t0)
        t0 = time.perf_counter(); jax.block_until_ready(c2(ps, *xs)); ts[2].append(time.perf_counter() - t0)
    for k, v in ts.items():
        print(f"B={B} devices={k if k == 1 else len(jax.devices())}: best {B*T/min(v):8.0f} fr/s med {B*T/np.median(v):8.0f} load {os.getloadavg()[0]:.2f}", flush=True)
