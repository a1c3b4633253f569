#!/usr/bin/env python3
"""Import cycles among the modules under ``src/`` (static: ``ast``, nothing is imported).

Every ``import`` and ``from ... import`` of a module that lives under ``src/<package>/<package>/``
is an edge, wherever it stands: at module level, inside a function (a "lazy" import, the usual way
to hide a cycle) or under ``if TYPE_CHECKING:`` (left out unless ``--typing``: such an import never
runs). ``from pkg import name`` is an edge to ``pkg.name`` when that is a module, else to ``pkg``.

Prints the cycles (one per strongly connected component, Tarjan), the lazy in-tree imports, and
the imports of another package's node module (``*_node``); exits 1 if there is a cycle.

    python tools/import_cycles.py [--src src] [--typing]
"""
from __future__ import annotations

import argparse
import ast
import sys
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Edge:
    source: str
    target: str
    line: int
    lazy: bool      # inside a function or method
    typing: bool    # under ``if TYPE_CHECKING:``


def modules(src: Path) -> dict[str, Path]:
    """``{"pkg.sub.mod": path}`` of every module of every ``src/<package>/<package>`` tree."""
    found: dict[str, Path] = {}
    for root in sorted(p for p in src.glob("*/*") if p.is_dir() and (p / "__init__.py").is_file()):
        for path in sorted(root.rglob("*.py")):
            parts = list(path.relative_to(root.parent).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def edges_of(name: str, path: Path, known: dict[str, Path]) -> list[Edge]:
    """The in-tree imports of module ``name`` (its file ``path``)."""
    is_package = path.name == "__init__.py"
    out: list[Edge] = []

    def resolve(module: str | None, level: int) -> str:
        if level == 0:
            return module or ""
        base = name.split(".") if is_package else name.split(".")[:-1]
        base = base[: len(base) - (level - 1)]
        return ".".join(base + ([module] if module else []))

    def add(target: str, node: ast.stmt, lazy: bool, typing: bool) -> None:
        while target and target not in known:  # ``import a.b.c`` of a name inside a.b
            target = target.rpartition(".")[0]
        if target and target != name:
            out.append(Edge(name, target, node.lineno, lazy, typing))

    def visit(body: list[ast.stmt], lazy: bool, typing: bool) -> None:
        for node in body:
            if isinstance(node, ast.Import):
                for alias in node.names:
                    add(alias.name, node, lazy, typing)
            elif isinstance(node, ast.ImportFrom):
                base = resolve(node.module, node.level)
                for alias in node.names:
                    sub = f"{base}.{alias.name}" if base else alias.name
                    add(sub if sub in known else base, node, lazy, typing)
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                visit(node.body, True, typing)
            elif isinstance(node, ast.If):
                visit(node.body, lazy, typing or _is_type_checking(node.test))
                visit(node.orelse, lazy, typing)
            else:
                for field in ("body", "orelse", "finalbody", "handlers"):
                    inner = getattr(node, field, None)
                    if isinstance(inner, list):
                        visit([n for n in inner if isinstance(n, ast.stmt)] +
                              [s for h in inner if isinstance(h, ast.ExceptHandler) for s in h.body], lazy, typing)

    visit(ast.parse(path.read_text(encoding="utf-8"), str(path)).body, False, False)
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), each as one cycle path."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def connect(v: str) -> None:  # recursion depth is bounded by the module count (~100)
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                connect(w)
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
                components.append(comp)

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return [_path_through(sorted(c), graph) for c in components]


def _path_through(component: list[str], graph: dict[str, set[str]]) -> list[str]:
    """A shortest cycle from the component's first module back to it (breadth first)."""
    start, members = component[0], set(component)
    parents: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph.get(v, set()) & members):
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(parents[path[-1]])
                    return [start, *reversed(path[:-1]), start]
                if w not in parents:
                    parents[w] = v
                    nxt.append(w)
        frontier = nxt
    return component


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--src", type=Path, default=Path(__file__).resolve().parents[1] / "src")
    parser.add_argument("--typing", action="store_true", help="count imports under TYPE_CHECKING too")
    args = parser.parse_args(argv)
    known = modules(args.src)
    edges = [e for name, path in known.items() for e in edges_of(name, path, known)]
    used = [e for e in edges if args.typing or not e.typing]
    graph: dict[str, set[str]] = {}
    for e in used:
        graph.setdefault(e.source, set()).add(e.target)
    found = cycles(graph)
    print(f"{len(known)} modules, {len({(e.source, e.target) for e in used})} in-tree import edges "
          f"under {args.src}" + (" (TYPE_CHECKING imports included)" if args.typing else ""))
    print(f"cycles: {len(found)}")
    for cycle in found:
        print("  " + " -> ".join(cycle))
    lazy = sorted({(e.source, e.line, e.target): e for e in used if e.lazy}.values(), key=lambda e: (e.source, e.line))
    print(f"lazy in-tree imports (inside a function): {len(lazy)}")
    for e in lazy:
        print(f"  {e.source}:{e.line} imports {e.target}")
    node_imports = sorted({(e.source, e.line, e.target): e for e in used
                           if e.target.rpartition(".")[2].endswith("_node")
                           and e.target.partition(".")[0] != e.source.partition(".")[0]}.values(),
                          key=lambda e: (e.source, e.line))
    print(f"imports of another package's node module: {len(node_imports)}")
    for e in node_imports:
        print(f"  {e.source}:{e.line} imports {e.target}")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
