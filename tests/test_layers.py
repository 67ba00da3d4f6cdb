"""The package layers, read from the source: imports only go down, no cycle between packages or files.

models < control < hardware < twin < gym < tools. Every module of every package is parsed (its
AST, so imports inside functions count as much as those at the top), every import of a
``ballbeam.*`` package, absolute or relative, is resolved to its package, and an import
of a package above the importer's fails the test. The same imports resolved to modules must
form no cycle either: a helper two files share lives in a module below both.
"""

from __future__ import annotations

import ast
import functools
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ORDER = ("models", "control", "hardware", "twin", "gym", "tools")

pytestmark = pytest.mark.xdist_group("layers")


def _packages() -> dict[str, Path]:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    dirs = cfg["tool"]["setuptools"]["package-dir"]
    return {name.split(".")[1]: ROOT / d for name, d in dirs.items() if name.count(".") == 1}


def _module_parts(pkg: str, root: Path, f: Path) -> list[str]:
    rel = f.relative_to(root).with_suffix("").parts
    parts = ["ballbeam", pkg, *rel]
    return parts[:-1] if parts[-1] == "__init__" else parts


@functools.lru_cache(maxsize=None)
def _imports(pkg: str, root: Path, f: Path) -> tuple[tuple[str, int], ...]:
    """(dotted name, line) of everything one module imports, relative imports resolved: ``import a.b``
    gives ``a.b``; ``from m import n`` gives ``m.n`` (a submodule, or a name inside ``m``). Parsed once a
    run for the tests of this module (one xdist group), which read every file."""
    tree = ast.parse(f.read_text(), filename=str(f))
    here = _module_parts(pkg, root, f)
    is_pkg = f.name == "__init__.py"
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here if is_pkg else here[:-1]
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + (node.module.split(".") if node.module else []))
            else:
                mod = node.module or ""
            out += [(f"{mod}.{a.name}", node.lineno) for a in node.names]
    return tuple(out)


def imported_packages(pkg: str, root: Path, f: Path) -> set[tuple[str, int]]:
    """(ballbeam package, line) of every import of one module, relative ones resolved."""
    out = set()
    for name, line in _imports(pkg, root, f):
        p = name.split(".")
        if len(p) >= 2 and p[0] == "ballbeam":
            out.add((p[1], line))
    return out


def graph() -> tuple[dict[str, set[str]], list[str]]:
    g: dict[str, set[str]] = {p: set() for p in _packages()}
    where: list[str] = []
    for pkg, root in _packages().items():
        for f in sorted(root.rglob("*.py")):
            for q, line in imported_packages(pkg, root, f):
                if q != pkg:
                    g[pkg].add(q)
                    where.append(f"{f.relative_to(ROOT)}:{line} {pkg} -> {q}")
    return g, where


def test_every_package_has_a_layer():
    assert set(_packages()) == set(ORDER)


def test_imports_only_go_down():
    _, where = graph()
    up = [w for w in where if ORDER.index(w.split()[-1]) > ORDER.index(w.split()[-3])]
    assert not up, "imports of a higher layer:\n" + "\n".join(up)


def test_no_cycle_between_packages():
    g, _ = graph()
    state: dict[str, int] = {}

    def visit(p, path):
        state[p] = 1
        for q in g[p]:
            if state.get(q) == 1:
                pytest.fail("cycle: " + " -> ".join(path + [p, q]))
            if q not in state:
                visit(q, path + [p])
        state[p] = 2

    for p in g:
        if p not in state:
            visit(p, [])


def test_the_checker_sees_function_level_and_relative_imports(tmp_path):
    # the test above must be able to fail: a function-level relative import of a higher layer is found
    root = tmp_path / "hardware"
    root.mkdir()
    f = root / "m.py"
    f.write_text("def f():\n    from ..twin import sim\n    import ballbeam.tools.cli\n    from . import board\n")
    got = {q for q, _ in imported_packages("hardware", root, f)}
    assert got == {"twin", "tools", "hardware"}


def _modules() -> dict[str, Path]:
    """Every ``ballbeam.*`` module's dotted name -> its file."""
    out = {}
    for pkg, root in _packages().items():
        for f in sorted(root.rglob("*.py")):
            out[".".join(_module_parts(pkg, root, f))] = f
    return out


def imported_modules(pkg: str, root: Path, f: Path, known: set[str]) -> set[str]:
    """Every ``ballbeam`` module one module imports (``from . import m`` and ``from .m import name`` both
    name module ``m``; a name that is not a module names the module it is taken from)."""
    out = set()
    for c, _ in _imports(pkg, root, f):
        while c and c not in known:          # a name inside a module: the module
            c = c.rpartition(".")[0]
        if c:
            out.add(c)
    return out


def module_cycles(modules: dict[str, Path] | None = None) -> list[list[str]]:
    """The import cycles between modules (strongly connected components of more than one module),
    leaving out a package's ``__init__`` (importing a package runs it, and it may re-export its modules)."""
    modules = modules if modules is not None else _modules()
    known = set(modules)
    pkgs = _packages()
    g: dict[str, set[str]] = {}
    for name, f in modules.items():
        if f.name == "__init__.py":
            continue
        pkg = name.split(".")[1]
        deps = imported_modules(pkg, pkgs.get(pkg, f.parent), f, known) if pkg in pkgs else set()
        g[name] = {d for d in deps if d != name and modules[d].name != "__init__.py"}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[list[str]] = []

    def strong(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            strong(v)
    return comps


def test_no_cycle_between_files():
    cycles = module_cycles()
    assert not cycles, "import cycles between files:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_the_file_checker_finds_a_cycle_hidden_in_a_function(tmp_path, monkeypatch):
    root = tmp_path / "models"
    root.mkdir()
    (root / "a.py").write_text("from .b import helper\n")
    (root / "b.py").write_text("def helper():\n    from . import a\n")
    (root / "c.py").write_text("from .a import helper\n")
    mods = {"ballbeam.models.a": root / "a.py", "ballbeam.models.b": root / "b.py", "ballbeam.models.c": root / "c.py"}
    import sys
    mod = sys.modules[__name__]
    monkeypatch.setattr(mod, "_packages", lambda: {"models": root})
    assert module_cycles(mods) == [["ballbeam.models.a", "ballbeam.models.b"]]
