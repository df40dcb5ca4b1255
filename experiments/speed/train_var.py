import os, sys, time, json, dataclasses, contextlib
import jax, jax.numpy as jnp, numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
from imuhoi_jax import model, nn, train
from imuhoi_jax.commands.bench import train_windows
cfg0 = model.ModelConfig()
params = model.init_params(jax.random.PRNGKey(0), cfg0)
batch = jax.tree.map(jnp.asarray, train_windows(16, 120, 30.0))
tcfg = train.TrainConfig(augment={}, batch_size=16, window=120)
@contextlib.contextmanager
def sig():
    old = nn._gates_to_state; nn._gates_to_state = nn._gates_to_state_ref
    try: yield
    finally: nn._gates_to_state = old
def plain_recurrence(x_proj, w_hh_t, h0, c0, unroll=1):  # lstm_recurrence differentiated by plain JAX autodiff of the scan
    def body(carry, xp):
        h, c = nn._gates_to_state(xp + carry[0] @ w_hh_t, carry[1])
        return (h, c), h
    (h, c), hs = jax.lax.scan(body, (h0, c0), x_proj, unroll=unroll)
    return hs, h, c
@contextlib.contextmanager
def plain_tangent():
    old = nn.lstm_recurrence; nn.lstm_recurrence = plain_recurrence
    try: yield
    finally: nn.lstm_recurrence = old
V = {"tanh": (cfg0, {}, contextlib.nullcontext), "sigmoid": (cfg0, {}, sig), "plain_tangent": (cfg0, {}, plain_tangent),
     "tanh+opts": (cfg0, model.compiler_options(), contextlib.nullcontext),
     "tanh+opts+noHoist": (dataclasses.replace(cfg0, hoist_lstm_input=False), model.compiler_options(), contextlib.nullcontext),
     "tanh+opts+fused": (dataclasses.replace(cfg0, fuse_heads_offline=True), model.compiler_options(), contextlib.nullcontext)}
names = sys.argv[1].split(",")
progs = {}
for n in names:
    cfg, opts, ctx = V[n]
    with ctx():
        tx, step, _ = train._stage_fns(cfg, json.dumps(dict(tcfg.to_dict(), seed=hash(n) % 1000), sort_keys=True), "joint")
        state = {"params": params, "opt_state": tx.init(params), "step": jnp.array(0, jnp.int32), "rng": jax.random.key_data(jax.random.PRNGKey(0))}
        t0 = time.perf_counter(); c = step.lower(state, batch).compile(compiler_options=opts); ct = time.perf_counter() - t0
    s2, loss, _ = c(state, batch); jax.block_until_ready(loss)
    print(f"{n}: compile {ct:.1f}s loss {float(loss):.6f}", flush=True)
    progs[n] = (c, state, [])
for r in range(int(os.environ.get("ROUNDS", 4))):
    for n, (c, state, ts) in progs.items():
        t0 = time.perf_counter(); s2, loss, _ = c(state, batch); jax.block_until_ready((s2, loss)); ts.append(time.perf_counter() - t0)
for n, (c, state, ts) in progs.items():
    print(f"{n:20s} best {16*120/min(ts):7.0f} fr/s med {16*120/np.median(ts):7.0f} load {os.getloadavg()[0]:.2f}")
