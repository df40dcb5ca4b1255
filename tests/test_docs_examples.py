"""Every docs example runs from the installed wheel (issue 31 item 4).

The convention (shared by every docs file): shell examples are fenced ```bash blocks; every line
in them that starts with ``imuhoi `` (or ``$ imuhoi ``), with its ``\\`` continuation lines, is a
command. A block preceded by the line ``<!-- docs-test: skip (REASON) -->`` is not run (long
training, a dataset the reader must download, a live sensor). Output shown in a block goes on
lines that do not start with ``imuhoi``.

The slow test builds the wheel, installs it into a virtual environment in a temporary folder (no
network: ``--no-deps``, and the dependencies come from the running interpreter's site-packages
through a ``.pth`` line, added after the install so that pip never sees the checkout's editable
install), then per docs file, in a scratch folder outside the checkout with no PYTHONPATH, runs
``imuhoi examples examples`` (a docs line of that command is this step) and each command in
file order, and asserts each exits 0.
``IMUHOI_DOCS_TEST_VENV=DIR`` reuses a virtual environment that has the wheel installed already
(CI's ``.ci/run`` passes the one it builds). The fast tests check the extraction and that no
example names a weights folder left out of the wheel or a path of the checkout's tests/fixtures.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import importlib.metadata
import os
import re
import shlex
import shutil
import subprocess
import sys
import sysconfig
import time
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SKIP = re.compile(r"<!-- docs-test: skip \((.+)\) -->")
FENCE = re.compile(r"^\s*```")
ENV_VENV = "IMUHOI_DOCS_TEST_VENV"


def _docs_params() -> list:
    return [pytest.param(p, id=p.name) for p in DOCS]


@dataclasses.dataclass(frozen=True)
class Command:
    file: str
    line: int  # 1-based line of the command's first line
    text: str  # the shell line, continuation lines joined, without the "$ " prompt
    skip: str | None  # the block's skip reason, or None: it runs


def extract(text: str, file: str = "<text>") -> list[Command]:
    """The ``imuhoi`` commands of the ```bash blocks of one markdown text, in file order.
    -> [Command]; ValueError naming the line for an unclosed block or a dangling ``\\``."""
    lines = text.splitlines()
    out, i, last = [], 0, ""
    while i < len(lines):
        ln = lines[i]
        if not FENCE.match(ln):
            if ln.strip():
                last = ln.strip()
            i += 1
            continue
        lang = ln.strip()[3:].strip().split()[0].lower() if ln.strip()[3:].strip() else ""
        m = SKIP.fullmatch(last)
        skip = m.group(1) if m else None
        j = i + 1
        while j < len(lines) and not FENCE.match(lines[j]):
            j += 1
        if j == len(lines):
            raise ValueError(f"{file}:{i + 1}: code block never closed")
        k = i + 1
        while lang == "bash" and k < j:
            start, cmd = k, lines[k]
            if cmd.startswith(("imuhoi ", "$ imuhoi ")):
                cmd = cmd.removeprefix("$ ")
                while cmd.rstrip().endswith("\\"):
                    k += 1
                    if k >= j:
                        raise ValueError(f"{file}:{start + 1}: the command's last line ends with '\\'")
                    cmd = cmd.rstrip()[:-1].rstrip() + " " + lines[k].strip()
                out.append(Command(file, start + 1, cmd, skip))
            k += 1
        last, i = "", j + 1
    return out


def is_examples_step(c: Command) -> bool:
    """A docs line ``imuhoi examples examples`` is the step the test runs first, not run twice."""
    return shlex.split(c.text, comments=True) == ["imuhoi", "examples", "examples"]


def commands(path: Path) -> list[Command]:
    return extract(path.read_text(encoding="utf-8"), str(path.relative_to(ROOT)))


def _weights_outside_the_wheel() -> set[str]:
    """Weights folders of the checkout that pyproject's exclude-package-data leaves out of the wheel."""
    excl = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["exclude-package-data"]
    pats = excl.get("imuhoi_jax._weights", [])
    names = [p.name for p in (ROOT / "weights").iterdir() if (p / "config.json").is_file()]
    return {n for n in names if any(fnmatch.fnmatch(f"{n}/config.json", p) for p in pats)}


# ----------------------------------------------------------------------------------- fast


def test_extract_reads_bash_blocks_only_with_continuations_and_skips():
    md = "\n".join([
        "text imuhoi weights",  # prose: not a command
        "```bash",
        "imuhoi examples examples",
        "$ imuhoi import-imu --format csv \\",
        "      --out a.npz   # comment",
        "wrote a.npz: 44 frames",  # output
        "  imuhoi indented",  # not at the line start: not a command
        "```",
        "```",
        "imuhoi plain-block",
        "```",
        "<!-- docs-test: skip (needs a live sensor) -->",
        "",
        "```bash",
        "imuhoi stream --listen 127.0.0.1:9763",
        "```",
        "```python",
        "imuhoi python-block",
        "```",
        "```bash",
        "imuhoi last",
        "```",
    ])  # fmt: skip
    got = extract(md, "x.md")
    assert got == [Command("x.md", 3, "imuhoi examples examples", None),
                   Command("x.md", 4, "imuhoi import-imu --format csv --out a.npz   # comment", None),
                   Command("x.md", 15, "imuhoi stream --listen 127.0.0.1:9763", "needs a live sensor"),
                   Command("x.md", 21, "imuhoi last", None)]  # fmt: skip
    with pytest.raises(ValueError, match=r"x.md:1: code block never closed"):
        extract("```bash\nimuhoi a\n", "x.md")
    with pytest.raises(ValueError, match=r"x.md:2: .*ends with"):
        extract("```bash\nimuhoi a \\\n```\n", "x.md")


def test_the_docs_have_runnable_commands():
    found = {p.name: commands(p) for p in DOCS}
    runnable = {n: [c for c in cs if c.skip is None] for n, cs in found.items()}
    assert len(runnable["README.md"]) >= 3 and len(runnable["sensors.md"]) >= 5
    assert sum(map(len, runnable.values())) >= 20


@pytest.mark.parametrize("doc", _docs_params())
def test_examples_name_only_shipped_weights_and_no_checkout_paths(doc):
    """A skipped example too must not name weights left out of the wheel or the tests' fixtures; one
    that runs must not need experiments/ either; and no shell example hides in a plain ``` block."""
    outside = _weights_outside_the_wheel()
    assert {"imuhoi-v2-real", "imuhoi-synth-v1", "imuhoi-v3-two-studio"} <= outside  # what pyproject says now
    bad = []
    for c in commands(doc):
        words = set(re.findall(r"imuhoi-[A-Za-z0-9.-]+", c.text))
        if words & outside or "tests/fixtures" in c.text or (c.skip is None and "experiments/" in c.text):
            bad.append(f"{c.file}:{c.line}: {c.text}")
    plain = extract(re.sub(r"^([ \t]*)```[ \t]*$", r"\1```bash", doc.read_text(encoding="utf-8"), flags=re.M), doc.name)
    # (console output such as "imuhoi infer: warning: ..." is no command)
    bad += [f"{doc.name}:{c.line}: in a ``` block without bash: {c.text}" for c in plain
            if (c.line, c.text) not in {(k.line, k.text) for k in commands(doc)}
            and not re.match(r"imuhoi [\w-]*: ", c.text)]
    assert bad == [], "examples that need the checkout or that the docs test cannot see"


# ----------------------------------------------------------------------------------- slow: from the wheel


def _run(args, **kw):
    r = subprocess.run(args, capture_output=True, text=True, **kw)
    assert r.returncode == 0, f"{' '.join(map(str, args))}: rc {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
    return r


def _env(venv: Path, home: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "JAX_COMPILATION_CACHE_DIR", "VIRTUAL_ENV")}
    env.update(PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}", JAX_PLATFORMS="cpu", XDG_CACHE_HOME=str(home / "cache"),
               MPLBACKEND="Agg")  # fmt: skip
    return env


def _build_venv(tmp: Path) -> Path:
    """The wheel of this checkout in a fresh venv that borrows the running interpreter's dependencies."""
    # the running environment's setuptools when it meets pyproject's build requirement (no network,
    # seconds); else pip's isolated build, which fetches one
    try:
        own = int(importlib.metadata.version("setuptools").split(".")[0]) >= 77
    except (importlib.metadata.PackageNotFoundError, ValueError):
        own = False
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", *(["--no-build-isolation"] if own else []), "-q",
          "-w", str(tmp / "wheel"), str(ROOT)])  # fmt: skip
    (whl,) = (tmp / "wheel").glob("imuhoi_jax-*.whl")
    venv = tmp / "v"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)])
    _run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install", "-q", "--no-deps",
          "--no-index", str(whl)])  # fmt: skip
    # after the install (pip must not see the editable install): the dependencies, as a plain path
    # entry (the site-packages' own .pth files, the editable finder among them, are not run)
    purelib = Path(_run([str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                        cwd=tmp).stdout.strip())  # fmt: skip
    (purelib / "zz_imuhoi_docs_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return venv


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    given = os.environ.get(ENV_VENV)
    v = Path(given).absolute() if given else _build_venv(tmp)
    if not (v / "bin" / "imuhoi").is_file():
        pytest.fail(f"{ENV_VENV}={given}: no bin/imuhoi in that virtual environment")
    where = _run([str(v / "bin" / "python"), "-c", "import imuhoi_jax, sys; print(imuhoi_jax.__file__); "
                  "import os; print(sys.argv[1] not in [os.path.abspath(p) for p in sys.path])", str(ROOT)],
                 cwd=tmp, env=_env(v, tmp)).stdout.split()  # fmt: skip
    assert Path(where[0]).resolve().is_relative_to(v.resolve()) and where[1] == "True", where
    return v


@pytest.mark.slow
@pytest.mark.parametrize("doc", _docs_params())
def test_docs_commands_run_from_the_installed_wheel(doc, venv, tmp_path):
    todo = [c for c in commands(doc) if c.skip is None and not is_examples_step(c)]
    if not todo:
        pytest.skip(f"{doc.name}: no runnable examples")
    env = _env(venv, tmp_path.parent)
    work = tmp_path / "scratch"
    work.mkdir()
    _run(["imuhoi", "examples", "examples"], cwd=work, env=env)
    times = []
    for c in todo:
        t0 = time.perf_counter()
        r = subprocess.run(["bash", "-o", "pipefail", "-c", c.text], cwd=work, env=env, capture_output=True, text=True,
                           timeout=900)  # fmt: skip
        times.append((round(time.perf_counter() - t0, 1), c.line))
        assert r.returncode == 0, f"{c.file}:{c.line}: `{c.text}` exited {r.returncode}\n{r.stdout[-1500:]}\n{r.stderr[-2500:]}"
    print(f"{doc.name}: {len(todo)} commands, seconds (line): {times}")
    shutil.rmtree(work, ignore_errors=True)
