"""tools/import_graph.py: the circles it finds, and none among the tools (bench → optimum →
energy_table → bench was one)."""

from __future__ import annotations

import grimp

from tools.import_graph import PACKAGES, circles, climbing_imports, tools_circles


def test_circles_are_the_strongly_connected_components() -> None:
    edges = {("a", "b"), ("b", "c"), ("c", "a"), ("c", "d"), ("d", "e"), ("e", "d"), ("f", "a")}
    assert circles(edges) == [["a", "b", "c"], ["d", "e"]]
    assert circles({("a", "b"), ("b", "c")}) == []


def test_no_tool_imports_another_that_leads_back_to_it() -> None:
    graph = grimp.build_graph(*PACKAGES)
    assert tools_circles(graph) == []
    assert not [u for u in climbing_imports(graph) if u.startswith(("drivers.", "sim.", "fmu."))]
