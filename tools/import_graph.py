"""The project's import graph as floors (grimp, the engine of import-linter): imports that climb
back up the layers, and circles.

    python -m tools.import_graph [EXTRA_PACKAGE ...]

The floors are those of docs/architecture.md: ``tools > fmu > sim > controller > drivers`` (an
``ebplan`` package, if given, above them all). Printed: every direct import from a module to one
on a higher floor; the circles (strongly connected components) among the packages two levels
deep (``controller.service``, ``tools.bench``); the pairs of ``tools`` modules that import each
other, directly or through others. Lazy imports inside functions count: grimp reads them too.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # grimp is a dev tool: imported when the report runs
    from grimp import ImportGraph

FLOORS = {"drivers": 0, "controller": 1, "sim": 2, "fmu": 3, "tools": 4, "ebplan": 5}
PACKAGES = ("controller", "drivers", "sim", "fmu", "tools")


def _depth(module: str, depth: int) -> str:
    return ".".join(module.split(".")[:depth])


def climbing_imports(graph: ImportGraph) -> list[str]:
    """``importer -> imported`` where the imported module's floor is above the importer's."""
    up = []
    for importer in sorted(graph.modules):
        for imported in sorted(graph.find_modules_directly_imported_by(importer)):
            a, b = importer.split(".")[0], imported.split(".")[0]
            if a in FLOORS and b in FLOORS and FLOORS[b] > FLOORS[a]:
                up.append(f"{importer} -> {imported}")
    return up


def circles(edges: Iterable[tuple[str, str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan, iterative)."""
    adj: dict[str, set[str]] = defaultdict(set)
    nodes: set[str] = set()
    for a, b in edges:
        adj[a].add(b)
        nodes.update((a, b))
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0
    for root in sorted(nodes):
        if root in index:
            continue
        work = [(root, iter(sorted(adj[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(adj[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    x = stack.pop()
                    on_stack.discard(x)
                    comp.append(x)
                    if x == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return sorted(found)


def package_edges(graph: ImportGraph, depth: int = 2) -> set[tuple[str, str]]:
    """Imports between the packages ``depth`` levels deep (a module's own package excluded)."""
    packages = {_depth(m, depth) for m in graph.modules}
    edges = set()
    for m in graph.modules:
        for t in graph.find_modules_directly_imported_by(m):
            a, b = _depth(m, depth), _depth(t, depth)
            if a != b and b in packages:
                edges.add((a, b))
    return edges


def tools_circles(graph: ImportGraph) -> list[tuple[str, str]]:
    """Pairs (a, b) of tools modules where a imports b and b leads back to a."""
    return [
        (m, t)
        for m in sorted(graph.modules)
        if m.startswith("tools.")
        for t in sorted(graph.find_modules_directly_imported_by(m))
        if t.startswith("tools.") and graph.chain_exists(importer=t, imported=m)
    ]


def report(extra: Sequence[str] = ()) -> str:
    import grimp

    graph = grimp.build_graph(*PACKAGES, *extra)
    up = climbing_imports(graph)
    lines = [f"imports that climb up the layers: {len(up)}", *(f"   {u}" for u in up)]
    comps = circles(package_edges(graph))
    lines.append(f"circles among modules/packages at depth 2: {len(comps)}")
    lines.extend(f"   {' <-> '.join(c)}" for c in comps)
    lines.append(f"module circles inside tools: {tools_circles(graph)}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.import_graph", description=__doc__.splitlines()[0])
    ap.add_argument("extra", nargs="*", help="further top-level packages to include (e.g. ebplan)")
    args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    print(report(args.extra))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
