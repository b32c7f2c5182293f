"""The package's layers as a checked contract (pyproject.toml [tool.importlinter]): every
subpackage and top-level module has its layer, the contracts are kept (import-linter, every
import counted: a function's own and a TYPE_CHECKING one too), and the import graph has no
circle, between modules of one layer included."""

from __future__ import annotations

import pkgutil
import subprocess
import sys
import tomllib
from pathlib import Path

import grimp

import descloc

REPO = Path(__file__).resolve().parents[1]
CONTRACTS = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["importlinter"]
LINT_IMPORTS = Path(sys.executable).parent / "lint-imports"


def _layered() -> set[str]:
    (layers,) = [c["layers"] for c in CONTRACTS["contracts"] if c["type"] == "layers"]
    return {m.strip() for layer in layers for m in layer.replace(":", "|").split("|")}


def test_every_part_of_the_package_has_its_layer() -> None:
    parts = {f"descloc.{m.name}" for m in pkgutil.iter_modules(descloc.__path__)}
    assert parts == _layered()


def test_the_import_contracts_are_kept() -> None:
    done = subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=REPO, capture_output=True,
                          text=True, check=False)  # fmt: skip
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert "0 broken" in done.stdout


def _cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """The import graph's strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.find_modules_directly_imported_by(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while True:
                w = stack.pop()
                on.discard(w)
                part.append(w)
                if w == v:
                    break
            if len(part) > 1:
                out.append(sorted(part))

    for v in sorted(graph.modules):
        if v not in index:
            visit(v)
    return out


def test_no_module_imports_itself_through_others() -> None:
    graph = grimp.build_graph("descloc", cache_dir=None)
    assert "descloc.localization.methods" in graph.modules  # the graph is the package's
    assert _cycles(graph) == []
    # the test can fail: a circle made in a copy of the graph is found
    graph.add_import(importer="descloc.errors", imported="descloc.utils.io")
    assert ["descloc.errors", "descloc.utils.io"] in _cycles(graph)
