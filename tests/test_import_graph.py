"""No import circles between the packages of ``ladrc`` (issue 19, item 5).

Every import of every module counts, at the top of the file and inside functions (a function-level
import is a dependency too, only a later one). A package is a folder under ``src/ladrc`` (``simulation``,
``compiled``, ...), or a top-level module (``errors``, ``engines``); ``ladrc/__init__.py``, the façade
that imports the public names, is a node of its own. The packages must form a DAG: the layers of
``docs/controllers.md`` and the README, data flowing one way.
"""

from __future__ import annotations

import ast
import functools
from collections import defaultdict
from pathlib import Path

PACKAGE = Path(__file__).parents[1] / "src" / "ladrc"


def _modules() -> dict[str, Path]:
    out = {}
    for p in PACKAGE.rglob("*.py"):
        parts = list(p.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _node(module: str) -> str:
    """The package a module belongs to (``ladrc.compiled.kernel`` -> ``compiled``)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "ladrc"


@functools.lru_cache(maxsize=1)
def import_edges() -> dict[tuple[str, str], list[str]]:
    """``(from package, to package)`` -> the sites (``module:line``) of every import between two packages."""
    modules = _modules()
    edges: dict[tuple[str, str], list[str]] = defaultdict(list)
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = name.split(".") if is_package else name.split(".")[:-1]
                    base = base[:len(base) - (node.level - 1)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                # ``from pkg import sub``: the submodule if it is one, else the name is pkg's
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod for a in node.names]
            else:
                continue
            for target in targets:
                if target != "ladrc" and not target.startswith("ladrc."):
                    continue
                a, b = _node(name), _node(target)
                if a != b:
                    edges[a, b].append(f"{name}:{node.lineno}")
    return dict(edges)


def _cycles(edges) -> list[list[str]]:
    """The strongly connected components of more than one package (Tarjan)."""
    graph: dict[str, set[str]] = defaultdict(set)
    for a, b in edges:
        graph[a].add(b)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


def test_the_cycle_finder_finds_a_circle():
    """The check can fail: two packages importing each other are a circle."""
    assert _cycles({("a", "b"): [], ("b", "c"): [], ("c", "a"): [], ("c", "d"): []}) == [["a", "b", "c"]]
    assert _cycles({("a", "b"): [], ("b", "c"): []}) == []


def test_the_edges_see_function_level_imports():
    edges = import_edges()
    assert "ladrc.studies.batch:" in " ".join(edges["studies", "compiled"])  # (imported inside functions there)
    assert ("simulation", "compiled") not in edges, edges.get(("simulation", "compiled"))


def test_no_import_circle_between_the_packages():
    edges = import_edges()
    cycles = _cycles(edges)
    detail = [f"{a} -> {b}: {', '.join(sorted(set(sites))[:4])}" for c in cycles for (a, b), sites in
              sorted(edges.items()) if a in c and b in c]
    assert not cycles, f"import circles between packages {cycles}:\n" + "\n".join(detail)
