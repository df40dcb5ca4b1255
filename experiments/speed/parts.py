import sys, time, os
import jax, jax.numpy as jnp, numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
from imuhoi_jax import model, nn, inputs, stage2
from imuhoi_jax.commands.bench import random_sequence
B = int(sys.argv[1]); T = 300
cfg = model.ModelConfig()
params = model.init_params(jax.random.PRNGKey(0), cfg)
seq = random_sequence(T); init = inputs.init_from_ground_truth(seq); x = inputs.prepare_inputs(seq, cfg, init)
xb, ib = inputs.stack_trees([x] * B), inputs.stack_trees([init] * B)
def pose(p, x, i):
    return stage2.pose_apply(p["stage2"], cfg, x, i.offsets, stage2.initial_states(p["stage2"], i), step=False)[0]
def posers_only(p, x, i):
    p2 = p["stage2"]; st = stage2.initial_states(p2, i)
    ys = []
    for n in ("legs", "torso", "arms"):
        for k in ("vel", "pose"):
            q = p2[f"{n}_{k}"]; d = q["linear1"]["w"].shape[1]
            ys.append(nn.rnn_scan(q, x.body[:, :d] if d <= 54 else jnp.tile(x.body, (1, 2))[:, :d], st[f"{n}_{k}"])[0])
    return ys
def s12(p, x, i):
    return model.run_stage1(p, cfg, x, i), model.run_stage2(p, cfg, x, i)
parts = dict(s12=s12, run=lambda p, x, i: model.run(p, cfg, x, i), s1=lambda p, x, i: model.run_stage1(p, cfg, x, i),
             s2=lambda p, x, i: model.run_stage2(p, cfg, x, i), pose=pose, posers=posers_only, s2trans=lambda p, x, i: model.run_stage2(p, cfg, x, i)[0]["root_vel"])
for n, f in parts.items():
    c = jax.jit(jax.vmap(f, in_axes=(None, 0, 0))).lower(params, xb, ib).compile(compiler_options=model.compiler_options())
    jax.block_until_ready(c(params, xb, ib)); ts = []
    for _ in range(3):
        t0 = time.perf_counter(); jax.block_until_ready(c(params, xb, ib)); ts.append(time.perf_counter() - t0)
    print(f"B={B} {n:8s} {min(ts)*1e3:8.1f} ms  load {os.getloadavg()[0]:.2f}", flush=True)
