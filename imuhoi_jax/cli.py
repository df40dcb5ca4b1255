"""The ``imuhoi`` command line: a thin dispatcher over ``imuhoi_jax.commands.<name>`` modules.

Each command module defines ``HELP`` (one line), ``EXAMPLE`` (a shell line), ``add_arguments(p)``
and ``main(args) -> int``; it imports JAX and the heavy modules inside ``main`` so that
``imuhoi --help`` stays fast. A command whose module does not exist yet is still listed, and says
which issue brings it instead of printing anything fake.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

# name -> (issue that brings it, one-line help used until the module exists)
COMMANDS = {
    "demo": (2, "the main job on the embedded synthetic data: generate, run, score, plot"),
    "synth": (3, "generate the embedded synthetic HOI dataset"),
    "train": (6, "curriculum training (stages 1, 2, 3, joint)"),
    "eval": (5, "evaluate weights on a dataset: metrics JSON + markdown table"),
    "infer": (4, "run the model on IMU-only input (offline or --stream)"),
    "convert": (8, "convert OMOMO / BEHAVE / IMHD2 into schema-1 sequences"),
    "analyze": (9, "differentiable analysis of the contact-gated fusion"),
    "render": (3, "render a sequence (and a prediction) as GIF / MP4 / GLB"),
    "bench": (4, "offline and streaming throughput of the model"),
    "import-imu": (14, "read vendor IMU exports (Xsens DOT / MT, generic CSV) into a schema-1 sequence"),
    "calibrate": (14, "sensor-to-bone calibration from a still T-pose / N-pose"),
    "stream": (14, "run the model live on UDP sensor frames, JSON lines out"),
    "export": (14, "export a prediction as BVH motion or a Rerun recording"),
}


def _module_name(name: str) -> str:
    return f"imuhoi_jax.commands.{name.replace('-', '_')}"


def _has_module(name: str) -> bool:
    return importlib.util.find_spec(_module_name(name)) is not None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="imuhoi",
        description="IMU-HOI in JAX: human pose, root translation and object trajectory from "
        "6 body IMUs + 1 object IMU, with contact-gated FK/IMU fusion.",
        epilog="Run `imuhoi <command> --help` for a command's options and an example.",
    )
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    for name, (issue, fallback_help) in COMMANDS.items():
        if _has_module(name):
            mod = importlib.import_module(_module_name(name))
            p = sub.add_parser(
                name,
                help=mod.HELP,
                description=mod.HELP,
                epilog=f"example:\n  {mod.EXAMPLE}",
                formatter_class=argparse.RawDescriptionHelpFormatter,
            )
            mod.add_arguments(p)
        else:
            p = sub.add_parser(
                name,
                help=f"{fallback_help} [not built yet: issue #{issue}]",
                description=f"{fallback_help}. Not built yet: it arrives with issue #{issue}.",
            )
        p.set_defaults(_command=name)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    name = args._command
    if not _has_module(name):
        print(f"imuhoi {name}: not built yet; it arrives with issue #{COMMANDS[name][0]}.", file=sys.stderr)
        return 2
    if extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    mod = importlib.import_module(_module_name(name))
    return int(mod.main(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
