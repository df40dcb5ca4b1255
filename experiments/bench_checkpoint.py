"""Save / restore time of a training state (``checkpoint.TrainCheckpointer``): the packed format
against orbax leaf by leaf (what it wrote before), on the joint stage's state (params, AdamW
state, best params) of a model config.

Reproduces: docs/testing.md "Cheap training state" (save / restore of the tiny curriculum's state,
packed against leaf by leaf).

    .venv/bin/python experiments/bench_checkpoint.py [--sizes tiny|default] [--repeats 3]
"""

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp

from imuhoi_jax.train import loop as TR
from imuhoi_jax.io.checkpoint import TrainCheckpointer, tree_checksums
from imuhoi_jax.model.pipeline import ModelConfig, init_params

ROOT = Path(__file__).resolve().parent.parent


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", choices=("tiny", "default"), default="tiny")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    cfg = TR.TrainConfig.load(ROOT / "experiments" / "configs" / "tiny.json")
    mcfg = cfg.network_config() if a.sizes == "tiny" else ModelConfig()
    params = init_params(jax.random.PRNGKey(0), mcfg)
    tx, _, _ = TR._stage_fns(mcfg, json.dumps(cfg.to_dict(), sort_keys=True), "joint")
    state = {"params": params, "opt_state": tx.init(params), "step": jnp.array(0, jnp.int32),
             "rng": jax.random.key_data(jax.random.PRNGKey(0)), "best_params": params,
             "best_val": jnp.array(1.0)}  # fmt: skip
    leaves = jax.tree.leaves(state)
    mb = sum(x.nbytes for x in leaves) / 1e6
    print(f"{a.sizes} sizes: {len(leaves)} leaves, {mb:.1f} MB; load average {os.getloadavg()}")
    abstract = jax.eval_shape(lambda: state)
    d = Path(tempfile.mkdtemp())
    packed = TrainCheckpointer(d / "packed")
    legacy = ocp.CheckpointManager(d / "legacy", options=ocp.CheckpointManagerOptions(create=True, max_to_keep=2))
    for r in range(1, a.repeats + 1):
        t0 = time.perf_counter()
        packed.save(r, state, {})
        t1 = time.perf_counter()
        packed.restore(abstract)
        t2 = time.perf_counter()
        legacy.save(r, args=ocp.args.Composite(state=ocp.args.StandardSave(state),
                                               meta=ocp.args.JsonSave({"checksums": tree_checksums(state)})))  # fmt: skip
        legacy.wait_until_finished()
        t3 = time.perf_counter()
        legacy.restore(r, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract), meta=ocp.args.JsonRestore()))
        t4 = time.perf_counter()
        print(f"round {r}: packed save {t1 - t0:.3f} s, restore {t2 - t1:.3f} s | leaf by leaf save {t3 - t2:.3f} s, "
              f"restore {t4 - t3:.3f} s", flush=True)
    packed.close()
    legacy.close()


if __name__ == "__main__":
    main()
