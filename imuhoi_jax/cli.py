"""The ``imuhoi`` command line: a thin dispatcher over ``imuhoi_jax.commands.<name>`` modules.

Each command module defines ``HELP`` (one line), ``EXAMPLE`` (a shell line), ``add_arguments(p)``
and ``main(args) -> int``; it imports JAX and the heavy modules inside ``main`` so that
``imuhoi --help`` stays fast. A command whose module does not exist yet is still listed, and says
which issue brings it instead of printing anything fake.

Errors end the same way for every command (``main``): one line ``imuhoi <command>: error: ...``
on stderr and exit status 2 for bad input (argument errors included: no usage block), no
traceback, and no output left behind: an ``--out`` / ``--json`` path that did not exist before
the command is removed again when the command fails. An unexpected exception (a bug) is one line
too, with exit status 1; ``IMUHOI_TRACEBACK=1`` shows its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import shutil
import sys
import zipfile
from pathlib import Path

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
    "weights": (24, "list the shipped weights"),
    "examples": (31, "write the example IMU exports and BVH clip that the docs use"),
}


# arguments naming what a command writes (--out, --json, export --to); removed again when the
# command fails, if they did not exist before it
OUTPUT_ARGS = ("out", "json", "to")
# bad input, not a bug: one line, exit 2 (plus CheckpointError and the export module's
# FFmpegNotFoundError, matched by name so that this module does not import JAX)
USER_ERRORS = (ValueError, OSError, EOFError, zipfile.BadZipFile)
USER_ERROR_NAMES = ("CheckpointError", "FFmpegNotFoundError")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the default prints the whole usage block first)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


def _is_user_error(e: BaseException) -> bool:
    return isinstance(e, USER_ERRORS) or any(c.__name__ in USER_ERROR_NAMES for c in type(e).__mro__)


def _new_outputs(args) -> list:
    """The outermost not-yet-existing folder or file of each output argument (what a failed
    command must not leave behind)."""
    out = []
    for a in OUTPUT_ARGS:
        v = getattr(args, a, None)
        if not isinstance(v, (str, os.PathLike)) or str(v) in ("", "-") or "://" in str(v):
            continue
        p = Path(v).absolute()
        if os.path.lexists(p):
            continue
        while not os.path.lexists(p.parent) and p.parent != p:
            p = p.parent
        out.append(p)
    return out


def _remove(paths):
    for p in paths:
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        elif os.path.lexists(p):
            p.unlink()


def _module_name(name: str) -> str:
    return f"imuhoi_jax.commands.{name.replace('-', '_')}"


def _has_module(name: str) -> bool:
    return importlib.util.find_spec(_module_name(name)) is not None


def version() -> str:
    """The installed distribution's version (``importlib.metadata``), else ``imuhoi_jax.__version__``."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version("imuhoi-jax")
    except PackageNotFoundError:  # a checkout on PYTHONPATH, not installed
        from imuhoi_jax import __version__

        return __version__


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="imuhoi",
        description="IMU-HOI in JAX: human pose, root translation and object trajectory from "
        "6 body IMUs + 1 object IMU, with contact-gated FK/IMU fusion.",
        epilog="Run `imuhoi <command> --help` for a command's options and an example. `imuhoi weights` "
        "lists the shipped weights; every --weights takes one of their names or a folder. Compiled "
        "programs are kept in a persistent cache ($XDG_CACHE_HOME/imuhoi-jax/jax-cache, default "
        "~/.cache/...; IMUHOI_NO_COMPILATION_CACHE=1 or --no-compilation-cache turns it off).",
    )
    parser.add_argument("--version", action="version", version=f"imuhoi {version()}")
    parser.add_argument("--no-compilation-cache", action="store_true",
                        help="compile every program afresh: no persistent compilation cache read or written "
                        "(as IMUHOI_NO_COMPILATION_CACHE=1)")  # fmt: skip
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


def _dispatch(parser, args, extra) -> int:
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
    from imuhoi_jax import jitcache

    jitcache.setup(disable=args.no_compilation_cache)
    return int(mod.main(args) or 0)


def main(argv=None) -> int:
    """The ``imuhoi`` console script. -> exit status; every failure is one line on stderr."""
    parser = build_parser()
    prog, created = "imuhoi", []
    try:
        args, extra = parser.parse_known_args(argv)
        prog = f"imuhoi {args.command}" if args.command else prog
        created = _new_outputs(args)
        rc = _dispatch(parser, args, extra)
    except SystemExit as e:  # argparse: --help (0) or a one-line usage error (2)
        rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        rc = 130
    except BrokenPipeError:  # `imuhoi weights | head`: the reader has gone; not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        rc = 0
    except Exception as e:
        if os.environ.get("IMUHOI_TRACEBACK"):
            raise
        if _is_user_error(e):
            print(f"{prog}: error: {_one_line(e)}", file=sys.stderr)
            rc = 2
        else:
            print(f"{prog}: internal error: {type(e).__name__}: {_one_line(e)} "
                  "(set IMUHOI_TRACEBACK=1 to see the traceback)", file=sys.stderr)
            rc = 1
    if rc:
        _remove(created)
    return rc


if __name__ == "__main__":
    sys.exit(main())
