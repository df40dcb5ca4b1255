"""The persistent XLA compilation cache every ``imuhoi`` command uses (on by default).

Compiling the model's programs is most of what a short command spends: ``imuhoi infer`` on a
200-frame file took 10-12 s from scratch and about 5 s with the compiled programs read back from
disk (docs/testing.md). :func:`setup` (called by ``imuhoi_jax.cli.main`` before a command runs)
points JAX's persistent compilation cache at

    $XDG_CACHE_HOME/imuhoi-jax/jax-cache/<host>/      (XDG_CACHE_HOME defaults to ~/.cache)

where ``<host>`` names the machine type and a hash of its CPU's feature flags, so that a home
folder shared by machines with different CPUs never hands one an executable built for another.
jax's own cache key covers the program, jax / jaxlib version, XLA flags and compile options.

- ``IMUHOI_NO_COMPILATION_CACHE=1`` or ``imuhoi --no-compilation-cache <command>`` turns it off
  (no cache read or written, not even one named by ``JAX_COMPILATION_CACHE_DIR``).
- A ``JAX_COMPILATION_CACHE_DIR`` set by the user is used as it is, with jax's (or the user's
  ``JAX_PERSISTENT_CACHE_*``) thresholds; this module changes nothing then (the test suite's
  shared session cache, tests/conftest.py, is such a folder).
- A corrupt, truncated or foreign file in the folder never breaks a run: an entry that cannot be
  read or decompressed is reported by jax as one warning ("Error reading persistent compilation
  cache entry ...") and compiled afresh, and the fresh executable replaces it (the unreadable file
  is removed when its read fails, :func:`_replace_unreadable_entries`); files that are not entries
  of this program's keys are never read. The cache holds executables, never results.
- An unusable folder (no home, read-only file system) leaves the cache off, silently.

The folder grows with each new program (model sizes, sequence lengths, jax versions); remove it
whenever you like (``rm -rf ~/.cache/imuhoi-jax``).
"""

from __future__ import annotations

import hashlib
import os
import platform
from pathlib import Path

ENV_OFF = "IMUHOI_NO_COMPILATION_CACHE"
# programs that compiled faster than this are not written (nor looked up): the many tiny eager
# ops cost more to read back than to compile (docs/testing.md has the measurements)
MIN_COMPILE_S = 0.1


def disabled_by_env() -> bool:
    return os.environ.get(ENV_OFF, "").strip().lower() not in ("", "0", "false", "no", "off")


def _host_tag() -> str:
    """``<machine>-<sha256 of the CPU model name and feature flags, 12 hex>``."""
    text = platform.machine() + platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            lines = [ln for ln in f if ln.startswith(("flags", "model name", "Features", "CPU part"))]
        text += "".join(sorted(set(lines)))
    except OSError:
        pass
    return f"{platform.machine() or 'unknown'}-{hashlib.sha256(text.encode()).hexdigest()[:12]}"


def default_dir() -> Path:
    """``$XDG_CACHE_HOME/imuhoi-jax/jax-cache/<host>`` (``~/.cache`` without XDG_CACHE_HOME)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "imuhoi-jax" / "jax-cache" / _host_tag()


def setup(disable: bool = False) -> str | None:
    """Turn the persistent compilation cache on for this process (before its first compile).

    disable: off (as ``IMUHOI_NO_COMPILATION_CACHE=1``). -> the cache folder in use, or None when off."""
    import jax

    if disable or disabled_by_env():
        jax.config.update("jax_enable_compilation_cache", False)
        return None
    user = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    if user:  # the user's (or the test session's) own cache: jax reads the variable itself
        return user
    d = default_dir()
    try:
        d.mkdir(parents=True, exist_ok=True)
        if not os.access(d, os.W_OK | os.X_OK):
            return None
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(d))
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    _replace_unreadable_entries(d)
    return str(d)


def _replace_unreadable_entries(folder: Path):
    """jax warns about an entry it cannot read and compiles instead, but never overwrites the file
    (its cache writes skip existing keys), so the warning and the compile would come back on every
    run: remove such an entry when its read fails, and jax's write after the compile puts a good
    one in its place. Only in our default folder; a no-op where jax's internals differ."""
    try:
        from jax._src import compilation_cache as cc
    except ImportError:
        return
    orig = getattr(cc, "get_executable_and_time", None)
    if orig is None or getattr(orig, "_imuhoi_folder", None) == str(folder):
        return
    orig = getattr(orig, "_imuhoi_orig", orig)

    def get_executable_and_time(cache_key, *a, **kw):
        try:
            return orig(cache_key, *a, **kw)
        except Exception:
            for suffix in ("-cache", "-atime"):
                try:
                    (folder / f"{cache_key}{suffix}").unlink()
                except OSError:
                    pass
            raise

    get_executable_and_time._imuhoi_folder = str(folder)
    get_executable_and_time._imuhoi_orig = orig
    cc.get_executable_and_time = get_executable_and_time
