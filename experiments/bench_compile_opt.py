"""CPU time of one XLA compilation with and without backend optimisations (docs/testing.md).

Reproduces: docs/testing.md, the first bullet (a full-model value-and-grad compiled with and without
XLA's optimisations, and the losses that agree).

Compiles ``jax.value_and_grad`` of the full model (the small test config of tests/test_model.py,
T = 200) once in a fresh process per setting and prints trace / compile CPU seconds and the loss
(to show the numbers agree). The test suite switches the optimisations off
(``jax_disable_most_optimizations``, tests/conftest.py) because it compiles far more than it runs.

    nice -n 19 .venv/bin/python experiments/bench_compile_opt.py
"""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r'''
import json, os, resource, sys
import jax
jax.config.update("jax_disable_most_optimizations", sys.argv[1] == "1")
import jax.numpy as jnp
sys.path.insert(0, "tests")
from test_model import SMALL, random_sequence
from imuhoi_jax.model import inputs, pipeline as model

def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime

cfg = model.ModelConfig(**SMALL)
params = model.init_params(jax.random.PRNGKey(0), cfg)
seq = random_sequence(200)
init = inputs.init_from_ground_truth(seq)
x = inputs.prepare_inputs(seq, cfg, init)
f = jax.jit(lambda p: jax.value_and_grad(lambda q: jnp.mean(model.run(q, cfg, x, init).obj_pos))(p))
c0 = cpu()
lowered = f.lower(params)
c1 = cpu()
compiled = lowered.compile()
c2 = cpu()
loss = float(compiled(params)[0])
print(json.dumps({"optimisations_off": sys.argv[1] == "1", "trace_cpu_s": round(c1 - c0, 2),
                  "compile_cpu_s": round(c2 - c1, 2), "loss": loss, "load_avg": os.getloadavg()}))
'''


def main():
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
    env.pop("JAX_DISABLE_MOST_OPTIMIZATIONS", None)
    for off in ("0", "1"):
        p = subprocess.run([sys.executable, "-c", CHILD, off], cwd=ROOT, env=env, capture_output=True, text=True)
        if p.returncode:
            sys.exit(p.stderr[-2000:])
        r = json.loads(p.stdout.strip().splitlines()[-1])
        print(f"optimisations {'off' if r['optimisations_off'] else 'on '}: compile {r['compile_cpu_s']:6.2f} s CPU "
              f"(trace {r['trace_cpu_s']:.2f} s), loss {r['loss']:.9f}, load {r['load_avg'][0]:.1f}")


if __name__ == "__main__":
    main()
