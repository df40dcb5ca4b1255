"""`imuhoi train`: curriculum training (stages 1, 2, 3, joint; a baseline config's own) over
``train.train``, on one device, data parallel over several (``--devices``), or over several
processes / hosts (``--coordinator``, ``--num-processes``, ``--process-id``: ``jax.distributed``;
docs/distributed.md)."""

HELP = "curriculum training: stage 1, 2, 3, joint (checkpointed, resumable; data parallel over devices and hosts)"
EXAMPLE = ("imuhoi train --config experiments/configs/synthetic.json --workdir runs/synth --stage all --devices all\n"
           "  # two hosts (run on each, with its --process-id):\n"
           "  imuhoi train --config C.json --workdir /shared/run --coordinator 10.0.0.1:1234 --num-processes 2 --process-id 0")


def _devices(v):
    import argparse

    if v == "all":
        return v
    try:
        n = int(v)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of devices or 'all', got {v!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1 device, got {n}")
    return n


def add_arguments(p):
    p.add_argument("--config", required=True, help="training config (.json or .toml; see experiments/configs/)")
    p.add_argument("--workdir", required=True, help="run folder: config.json, checkpoints/, log.jsonl, loss PNGs, weights/ "
                   "(in a multi-host run: a folder every host sees)")
    p.add_argument("--stage", default="all", choices=["1", "2", "3", "joint", "backbone", "obj_head", "all"],
                   help="run the curriculum up to this stage (earlier stages are restored from --workdir, or run first "
                        "when missing), or all (default). IMU-HOI: 1, 2, 3, joint; a baseline config: its stages "
                        "(backbone, obj_head; plug-in: 1, backbone, 3; docs/baselines.md)")
    p.add_argument("--resume", action="store_true", help="continue from the latest checkpoints in --workdir after a kill")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--devices", type=_devices, metavar="N|all",
                   help="data parallel over N devices (or all): the config's batch_size is the global batch, split "
                        "over the devices (must be divisible). Default: one device; every device in a multi-process run")
    p.add_argument("--coordinator", metavar="HOST:PORT",
                   help="multi-process run: address of process 0's coordinator (jax.distributed; default: "
                        "$JAX_COORDINATOR_ADDRESS), or 'auto' to let JAX detect the run on SLURM / Open MPI / Kubernetes")
    p.add_argument("--num-processes", type=int, metavar="N", help="multi-process run: number of processes (default: $JAX_NUM_PROCESSES)")
    p.add_argument("--process-id", type=int, metavar="I", help="multi-process run: this process's index 0..N-1 (default: $JAX_PROCESS_ID)")
    p.add_argument("--cache-mb", type=float, default=256.0,
                   help="memory for decoded sequences per split; the files are read on demand (default 256)")


def curriculum_until(cfg, stage: str) -> tuple:
    """The config's curriculum (its model family's ``default_stages``) up to ``stage``: a single
    stage needs the earlier ones' results, which are restored from the workdir (or run first)."""
    order = cfg.model_family().default_stages(cfg.network_config(), cfg.init_from)
    if stage not in order:
        raise ValueError(f"--stage {stage}: not a stage of this config's curriculum {order}")
    return order[: order.index(stage) + 1]


def main(args) -> int:
    import sys

    from imuhoi_jax.train import distributed
    from imuhoi_jax.io.checkpoint import CheckpointError

    try:
        distributed.initialize(args.coordinator, args.num_processes, args.process_id)
        from imuhoi_jax.train.loop import TrainConfig, train

        cfg = TrainConfig.load(args.config)
        stages = None if args.stage == "all" else curriculum_until(cfg, args.stage)
        train(cfg, args.workdir, stages=stages, resume=args.resume or args.stage != "all",
              progress=not args.no_progress, devices=args.devices, cache_mb=args.cache_mb)
    except (ValueError, FileNotFoundError, CheckpointError) as e:
        print(f"imuhoi train: {e}", file=sys.stderr)
        return 2
    if distributed.is_primary():
        print(f"weights written to {args.workdir}/weights (config.json, params/, params.sha256.json)")
    return 0
