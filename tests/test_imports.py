"""The import structure of the project's packages.

Every package of ``pyproject.toml``'s ``[tool.setuptools.package-dir]`` (read here, so a
package added there is covered without editing this file; a listed folder that does
not exist yet is skipped) is checked for

* every module importing, in a fresh interpreter, without an error or a warning;
* no import cycle between modules: imports are read from the source with :mod:`ast`,
  those inside functions included (a cycle hidden in a function is still a cycle),
  relative imports resolved;
* the layering ``model < rtl < driver < sim < tools``: a package imports nothing from a
  package above it (the golden model knows no gateware, the gateware no driver or
  simulation, the driver no simulation harness, nothing the tools).
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Lowest first: a package may import only from packages at or below its own level.
LAYERS = ("tauflow.model", "tauflow.rtl", "tauflow.driver", "tauflow.sim", "tauflow.tools")


def _package_dirs() -> dict[str, Path]:
    """Package -> its folder, for the listed packages whose folder exists."""
    with open(ROOT / "pyproject.toml", "rb") as f:
        table = tomllib.load(f)["tool"]["setuptools"]["package-dir"]
    return {pkg: ROOT / d for pkg, d in table.items() if (ROOT / d).is_dir()}


def _modules() -> dict[str, tuple[Path, bool]]:
    """Module name -> (source file, is a package ``__init__``)."""
    out = {}
    for pkg, folder in _package_dirs().items():
        for p in sorted(folder.rglob("*.py")):
            parts = list(p.relative_to(folder).with_suffix("").parts)
            is_pkg = parts[-1] == "__init__"
            if is_pkg:
                parts = parts[:-1]
            out[".".join([pkg, *parts])] = (p, is_pkg)
    return out


MODULES = _modules()


def _imported_names(name: str, path: Path, is_pkg: bool) -> set[str]:
    """Every dotted name a module's import statements may load, anywhere in the module:
    ``import a.b`` gives ``a.b``; ``from a import b`` gives ``a`` and ``a.b``."""
    package = name if is_pkg else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                if node.level - 1 >= len(parts):
                    raise AssertionError(f"{path}:{node.lineno}: relative import beyond "
                                         f"the top-level package")
                base = ".".join(parts[:len(parts) - (node.level - 1)])
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names if a.name != "*")
    return out


IMPORTS = {m: _imported_names(m, p, is_pkg) for m, (p, is_pkg) in MODULES.items()}
EDGES = {m: sorted(t for t in names if t in MODULES and t != m) for m, names in IMPORTS.items()}


def _in(name: str, pkg: str) -> bool:
    return name == pkg or name.startswith(pkg + ".")


def _strongly_connected(edges: dict[str, list[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components with more than one module."""
    index, low, stack, on_stack, comps = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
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
                comps.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return comps


def _cycle_through(start: str, comp: set[str], edges: dict[str, list[str]]) -> list[str]:
    """A shortest import cycle from ``start`` back to it inside ``comp`` (BFS)."""
    prev, frontier = {start: None}, [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in edges[v]:
                if w == start:
                    path = [v]
                    while prev[path[-1]] is not None:
                        path.append(prev[path[-1]])
                    return path[::-1] + [start]
                if w in comp and w not in prev:
                    prev[w] = v
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"no cycle through {start}")


def test_the_packages_are_found():
    assert "tauflow.model" in _package_dirs()
    assert any(_in(m, "tauflow.model") for m in MODULES)


def test_every_module_imports_without_warnings():
    """In a fresh interpreter with ``-W error``: an import-time warning (or one a module
    already imported by an earlier test would hide) fails."""
    script = (
        "import importlib, json, sys\n"
        "bad = {}\n"
        "for m in sys.argv[1:]:\n"
        "    try:\n"
        "        importlib.import_module(m)\n"
        "    except BaseException as e:\n"
        "        bad[m] = f'{type(e).__name__}: {e}'\n"
        "print(json.dumps(bad))\n")
    r = subprocess.run([sys.executable, "-W", "error", "-c", script, *sorted(MODULES)],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    bad = json.loads(r.stdout.strip().splitlines()[-1])
    hint = ("" if not any(v.startswith("ModuleNotFoundError") for v in bad.values()) else
            "\n(a package listed in pyproject.toml but not importable: is the venv's "
            "editable install older than pyproject.toml? `make venv`)")
    assert not bad, "modules that do not import cleanly:\n" + "\n".join(
        f"  {m}: {e}" for m, e in sorted(bad.items())) + hint
    assert not r.stderr.strip(), f"output on stderr while importing:\n{r.stderr}"


def test_no_import_cycle():
    cycles = [" -> ".join(_cycle_through(c[0], set(c), EDGES))
              for c in _strongly_connected(EDGES)]
    assert not cycles, ("import cycles (imports inside functions count):\n  "
                        + "\n  ".join(cycles))


@pytest.mark.parametrize("pkg", [p for p in LAYERS if p in _package_dirs()])
def test_layering(pkg):
    above = LAYERS[LAYERS.index(pkg) + 1:]
    bad = [f"{m} imports {t}" for m, names in sorted(IMPORTS.items()) if _in(m, pkg)
           for t in sorted(names) if any(_in(t, a) for a in above)]
    assert not bad, (f"{pkg} may import nothing from {', '.join(above)}:\n  "
                     + "\n  ".join(bad))
