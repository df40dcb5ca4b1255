"""The joint training step (``train._stage_fns(..., "joint")``) with and without
``model.compiler_options()`` and with the optimizer leaf by leaf or flattened
(``optax.flatten`` inside the trainable partition), interleaved in one process.

    nice -n 5 .venv/bin/python experiments/speed/train_step_options.py [CONFIG] [BATCH] [ROUNDS]

CONFIG: a training config (default experiments/configs/real_mix_round2.json: the default model
sizes, 120-frame windows); BATCH: windows per step (default 6: the 4 generated sequences give 7
windows). Prints compile time, ms per step (mean of 5 after 3 warm-up steps) and the loss.
"""

import json
import os
import sys
import tempfile
import time

import jax
import optax

from imuhoi_jax import dataset, model, optim
from imuhoi_jax import train as TR

cfg_path = sys.argv[1] if len(sys.argv) > 1 else "experiments/configs/real_mix_round2.json"
batch_size = int(sys.argv[2]) if len(sys.argv) > 2 else 6
rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 2
cfg = TR.TrainConfig.load(cfg_path)
mcfg = cfg.network_config()
d = tempfile.mkdtemp()
dataset.build_dataset(d + "/data", 4, 2, 0, 0, 0, progress=False)
sampler = dataset.WindowSampler(dataset.load_split(d + "/data", "train"), batch_size, cfg.window, seed=0,
                                keys=TR.SAMPLER_KEYS)  # fmt: skip
batch = TR._strip(sampler.next_batch())
params = model.init_params(jax.random.PRNGKey(0), mcfg)
options, partition = model.compiler_options, optax.partition


def flat_partition(transforms, labels):
    return partition({k: optax.flatten(v) if k == "train" else v for k, v in transforms.items()}, labels)


variants = {"defaults": (lambda: {}, partition), "compiler_options": (options, partition),
            "flattened optimizer": (lambda: {}, flat_partition)}  # fmt: skip
print(f"load average {os.getloadavg()}, batch {batch_size} x {cfg.window}")
for r in range(rounds):
    for name, (opts, part) in variants.items():
        model.compiler_options, optim.optax.partition = opts, part
        TR._stage_fns.cache_clear()
        tx, step, _ = TR._stage_fns(mcfg, json.dumps(cfg.to_dict(), sort_keys=True), "joint")
        if name == "compiler_options":  # train.py jits without them: add them here
            step = jax.jit(step.__wrapped__, compiler_options=options())
        state = {"params": params, "opt_state": tx.init(params), "step": jax.numpy.array(0),
                 "rng": jax.random.key_data(jax.random.PRNGKey(0)), "best_params": params,
                 "best_val": jax.numpy.array(1.0)}  # fmt: skip
        t0 = time.time()
        c = step.lower(state, batch).compile()
        t1 = time.time()
        s = state
        for i in range(8):
            if i == 3:
                t2 = time.time()
            s, loss, _ = c(s, batch)
            jax.block_until_ready(loss)
        t3 = time.time()
        print(f"round {r} {name:20s} compile {t1 - t0:5.1f} s  step {(t3 - t2) / 5 * 1000:5.0f} ms  "
              f"loss {float(loss):.6f}  load {os.getloadavg()[0]:.2f}", flush=True)
model.compiler_options, optim.optax.partition = options, partition
