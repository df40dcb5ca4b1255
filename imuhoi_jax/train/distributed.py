"""Data parallel training over devices and hosts, with JAX's own machinery (docs/distributed.md).

- One 1-D ``jax.sharding.Mesh`` with axis ``"data"`` over the devices used: every batch array is
  sharded along its first (batch) axis (``NamedSharding(mesh, P("data"))``), parameters and
  optimizer state are replicated (``P()``); the jitted step sees the global batch, and XLA inserts
  the gradient all-reduce. The global batch is the config's ``batch_size``; each device gets
  ``batch_size / n_devices`` windows.
- Several hosts: ``initialize`` calls ``jax.distributed.initialize``; afterwards ``jax.devices()``
  lists every process's devices and the mesh spans them all. Each process reads only the rows of
  the global batch that live on its own devices (``local_rows``) and ``shard_batch`` assembles the
  global array with ``jax.make_array_from_process_local_data``.

Without a mesh (``make_mesh(None)`` -> None) training runs exactly as the single-device code always
did.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

DATA_AXIS = "data"


def initialize(coordinator: str | None = None, num_processes: int | None = None,
               process_id: int | None = None) -> bool:
    """Join a multi-process run with ``jax.distributed.initialize`` when one is asked for.

    Arguments left None come from the environment: ``JAX_COORDINATOR_ADDRESS`` (HOST:PORT),
    ``JAX_NUM_PROCESSES``, ``JAX_PROCESS_ID``; when some are still missing, JAX detects them on the
    clusters it knows (SLURM, Open MPI, Kubernetes, TPU pods); ``coordinator="auto"`` asks JAX to
    detect all three there. Call before any other JAX work.
    -> True when a multi-process run was initialised, False for a plain single-process run.
    """
    env = os.environ
    if coordinator == "auto":
        jax.distributed.initialize()
        return True
    coordinator = coordinator or env.get("JAX_COORDINATOR_ADDRESS") or None
    if num_processes is None and env.get("JAX_NUM_PROCESSES"):
        num_processes = _env_int("JAX_NUM_PROCESSES")
    if process_id is None and env.get("JAX_PROCESS_ID"):
        process_id = _env_int("JAX_PROCESS_ID")
    if coordinator is None and num_processes is None and process_id is None:
        return False
    if coordinator is not None and (":" not in coordinator or not coordinator.rsplit(":", 1)[1].isdigit()):
        raise ValueError(f"coordinator address {coordinator!r}: expected HOST:PORT (e.g. 10.0.0.1:1234)")
    if num_processes is not None and num_processes < 1:
        raise ValueError(f"num_processes is {num_processes}, expected >= 1")
    if process_id is not None and num_processes is not None and not 0 <= process_id < num_processes:
        raise ValueError(f"process_id is {process_id}, expected 0 <= process_id < num_processes = {num_processes}")
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes, process_id=process_id)
    return True


def _env_int(name):
    try:
        return int(os.environ[name])
    except ValueError:
        raise ValueError(f"environment variable {name}={os.environ[name]!r}: expected an integer") from None


def make_mesh(devices=None) -> Mesh | None:
    """The 1-D data mesh. devices: None (single process: no mesh, plain jit on the default device;
    several processes: every device), an int N (the first N of ``jax.devices()``), ``"all"``, or a
    list of devices. -> Mesh with axis ``"data"``, or None."""
    every = jax.devices()
    if devices is None:
        if jax.process_count() == 1:
            return None
        devices = "all"
    if isinstance(devices, str):
        if devices != "all":
            raise ValueError(f"devices {devices!r}: expected a number or 'all'")
        devs = every
    elif isinstance(devices, int):
        if not 1 <= devices <= len(every):
            raise ValueError(f"devices: asked for {devices}, but JAX sees {len(every)} "
                             f"({every[0].platform}; on CPU set XLA_FLAGS=--xla_force_host_platform_device_count=N)")
        devs = every[:devices]
    else:
        devs = list(devices)
    if jax.process_count() > 1 and len(devs) != len(every):
        raise ValueError(f"devices: a multi-process run uses every device ({len(every)} over "
                         f"{jax.process_count()} processes); asked for {len(devs)}")
    return Mesh(np.asarray(devs), (DATA_AXIS,))


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Leading (batch) axis split over the mesh."""
    return NamedSharding(mesh, PartitionSpec(DATA_AXIS))


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec())


def check_batch(mesh: Mesh, batch_size: int, what: str = "batch_size"):
    n = mesh.devices.size
    if batch_size % n:
        raise ValueError(f"{what} {batch_size} is not divisible by the {n} devices of the mesh "
                         f"(each device gets an equal slice of the global batch)")


def local_rows(mesh: Mesh, batch_size: int) -> tuple[int, int]:
    """(lo, hi): the rows of a global batch of ``batch_size`` that live on this process's devices
    (contiguous for a 1-D mesh over ``jax.devices()``, which lists devices process by process)."""
    check_batch(mesh, batch_size)
    idx = batch_sharding(mesh).addressable_devices_indices_map((batch_size,))
    starts = sorted((s[0].start or 0, s[0].stop or batch_size) for s in idx.values())
    lo, hi = starts[0][0], starts[-1][1]
    if sum(b - a for a, b in starts) != hi - lo:
        raise ValueError("local_rows: this process's devices do not hold a contiguous slice of the batch")
    return lo, hi


def shard_batch(mesh: Mesh, local: dict, batch_size: int) -> dict:
    """This process's rows {key: (B_local, ...)} -> global arrays {key: (batch_size, ...)} sharded
    along the batch axis."""
    sh = batch_sharding(mesh)
    return {k: jax.make_array_from_process_local_data(sh, np.asarray(v), (batch_size, *np.shape(v)[1:]))
            for k, v in local.items()}


def replicate(mesh: Mesh, tree):
    """A pytree of host values (identical on every process) -> arrays replicated over the mesh."""
    sh = replicated(mesh)

    def put(x):
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, sh, lambda idx: x[idx])

    return jax.tree.map(put, tree)


def to_host(tree):
    """Replicated (or single-device) arrays -> numpy, from this process's own copy."""
    def get(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return np.asarray(x.addressable_data(0))
        return np.asarray(x)

    return jax.tree.map(get, tree)


def is_primary() -> bool:
    """True on process 0 (the one that logs, plots and writes JSON files)."""
    return jax.process_index() == 0


def barrier(name: str):
    """Wait until every process reaches this point (no-op in a single process)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)
