"""The package's module import graph has no cycle, and no module is over MAX_LINES lines.

The graph is read from the source (AST), not by importing: every ``import`` and ``from ... import``
statement of every module under imuhoi_jax/, at any depth (inside functions and ``if
TYPE_CHECKING:`` blocks too), relative imports resolved against the importing module's package.
``from pkg import name`` is an edge to ``pkg.name`` when that is a module, else to ``pkg``.
Importing ``a.b.c`` runs ``a/__init__`` and ``a/b/__init__`` first; those implicit edges are
left out (every module would otherwise sit in a cycle with the package's ``__init__``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = "imuhoi_jax"
ROOT = Path(__file__).resolve().parent.parent / PACKAGE
MAX_LINES = 600

# Import edges (importer, imported) that close a known cycle; being removed by issue 32. An edge
# listed here is ignored by the cycle check; delete its line once the cycle is gone (a stale line
# fails nothing, so that the engineers breaking these cycles are not blocked by this file).
KNOWN_CYCLE_EDGES = frozenset({
})  # fmt: skip

# Modules over MAX_LINES lines that are being split now; being removed by issue 32.
KNOWN_LONG_MODULES = frozenset({
})  # fmt: skip


def module_name(path: Path, root: Path = ROOT, package: str = PACKAGE) -> str:
    """imuhoi_jax/a/b.py -> "imuhoi_jax.a.b"; imuhoi_jax/a/__init__.py -> "imuhoi_jax.a"."""
    parts = (package,) + path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def package_modules(root: Path = ROOT, package: str = PACKAGE) -> dict:
    """-> {module name: its source file} of every .py file under root."""
    return {module_name(p, root, package): p for p in sorted(root.rglob("*.py"))}


def imported_modules(source: str, name: str, is_package: bool, modules) -> set:
    """The modules of ``modules`` that the source of module ``name`` imports (any depth)."""
    here = name.split(".") if is_package else name.split(".")[:-1]  # the package relative imports start from
    out = set()

    def add(target: str):
        parts = target.split(".")  # the longest prefix that is a module of ours (import a.b.func: no)
        for n in range(len(parts), 0, -1):
            if ".".join(parts[:n]) in modules:
                out.add(".".join(parts[:n]))
                return

    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                if node.level - 1 > len(here) - 1:
                    raise ValueError(f"{name}: relative import beyond the top package (line {node.lineno})")
                base = here[: len(here) - (node.level - 1)] + (node.module.split(".") if node.module else [])
            else:
                base = node.module.split(".")
            base = ".".join(base)
            for alias in node.names:
                if f"{base}.{alias.name}" in modules:
                    out.add(f"{base}.{alias.name}")
                else:
                    add(base)
    out.discard(name)
    return out


def import_graph(root: Path = ROOT, package: str = PACKAGE) -> dict:
    """-> {module: set of the package's modules it imports}."""
    modules = package_modules(root, package)
    return {m: imported_modules(p.read_text(), m, p.name == "__init__.py", modules) for m, p in modules.items()}


def cycles(graph: dict) -> list:
    """The strongly connected components of more than one module (Tarjan), each sorted; sorted."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def _line_count(path: Path) -> int:
    return len(path.read_text().splitlines())


# ------------------------------------------------------------------------------ the graph reader
def _write(root: Path, files: dict):
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)


def test_graph_reader_resolves_every_import_form(tmp_path):
    """A toy package with one import of each form; the edges are written out by hand."""
    root = tmp_path / "pkg"
    _write(root, {
        "__init__.py": "from . import a\nfrom .b import thing\n",
        "a.py": "import pkg.sub.c\nimport os\n",
        "b.py": "def f():\n    from .sub import d\n    return d\nthing = 1\n",
        "sub/__init__.py": "from .. import b\nfrom ..a import name\n",
        "sub/c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from . import d\n",
        "sub/d.py": "from pkg import thing\nimport pkg.sub.c as c\n",
    })  # fmt: skip
    g = import_graph(root, "pkg")
    assert g == {
        "pkg": {"pkg.a", "pkg.b"},
        "pkg.a": {"pkg.sub.c"},
        "pkg.b": {"pkg.sub.d"},  # inside a function
        "pkg.sub": {"pkg.b", "pkg.a"},  # `from .. import b` is the module b; `from ..a import name` is a
        "pkg.sub.c": {"pkg.sub.d"},  # under TYPE_CHECKING
        "pkg.sub.d": {"pkg", "pkg.sub.c"},  # `from pkg import thing`: thing is no module, so pkg
    }  # fmt: skip
    assert cycles(g) == [["pkg", "pkg.a", "pkg.b", "pkg.sub.c", "pkg.sub.d"]]


def test_cycles_finds_each_circle_and_only_circles():
    g = {"a": {"b"}, "b": {"a", "c"}, "c": {"d"}, "d": set(), "e": {"f"}, "f": {"g"}, "g": {"e"}, "h": {"h"}}
    assert cycles(g) == [["a", "b"], ["e", "f", "g"]]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_relative_import_beyond_the_package_is_an_error(tmp_path):
    _write(tmp_path / "pkg", {"__init__.py": "", "a.py": "from ... import x\n"})
    with pytest.raises(ValueError, match=r"pkg\.a: relative import beyond"):
        import_graph(tmp_path / "pkg", "pkg")


# ------------------------------------------------------------------------------ the package
def test_package_has_no_import_cycle():
    graph = import_graph()
    assert len(graph) > 50 and "imuhoi_jax.model.pipeline" in graph["imuhoi_jax"]  # the reader sees the package
    allowed = {m: {n for n in imported if (m, n) not in KNOWN_CYCLE_EDGES} for m, imported in graph.items()}
    found = cycles(allowed)
    assert not found, "import cycles in imuhoi_jax (each line: the modules of one cycle):\n" + "\n".join(
        " <-> ".join(c) for c in found
    )


def test_no_module_over_max_lines():
    lengths = {p.relative_to(ROOT.parent).as_posix(): _line_count(p) for p in sorted(ROOT.rglob("*.py"))}
    assert len(lengths) > 50 and "imuhoi_jax/model/pipeline.py" in lengths
    too_long = {p: n for p, n in lengths.items() if n > MAX_LINES and p not in KNOWN_LONG_MODULES}
    assert not too_long, f"modules over {MAX_LINES} lines (split them by cohesion): {too_long}"


# DESIGN section 10: names other tools rely on, whatever the package's layout
DESIGN_NAMES = {
    "imuhoi_jax.geometry": ("axis_angle_to_matrix", "matrix_to_axis_angle", "quat_to_matrix", "matrix_to_quat",
                            "r6d_to_matrix", "matrix_to_r6d", "geodesic_angle"),
    "imuhoi_jax.body": ("JOINT_NAMES", "SMPL_PARENTS", "default_offsets", "forward_kinematics", "load_body_model",
                        "body_model_forward"),
    "imuhoi_jax.data": ("load_sequence", "save_sequence"),
    "imuhoi_jax.model": ("ModelConfig", "init_params", "run", "init_carry", "step"),
}  # fmt: skip


@pytest.mark.parametrize("module", sorted(DESIGN_NAMES))
def test_design_section_10_names_import(module):
    import importlib

    import imuhoi_jax

    mod = importlib.import_module(module)
    missing = [n for n in DESIGN_NAMES[module] if not callable(getattr(mod, n, None)) and not hasattr(mod, n)]
    assert not missing, (module, missing)
    assert getattr(imuhoi_jax, module.split(".")[1]).__name__.startswith("imuhoi_jax.")  # the attribute path too
