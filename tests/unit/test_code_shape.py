"""The shape of the code base: module and function sizes, and no import circles anywhere.

The layer rules themselves are import-linter contracts in ``pyproject.toml`` (``lint-imports``);
import-linter has no rule against a circle between modules of one layer, so that is checked here
on the same import graph (grimp, import-linter's own graph builder): imports inside functions count,
imports made only for type checking (``if TYPE_CHECKING:``) do not, as they never run.
"""

from __future__ import annotations

import ast
from pathlib import Path

import grimp
import pytest

from tests.support import ROOT

PACKAGES = ("heliform", "fcs", "sitl", "gcs_tools")
GENERATED = {Path("heliform/mavlink/heliform_dialect.py")}
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80


def _sources() -> list[Path]:
    files = [p.relative_to(ROOT) for pkg in (*PACKAGES, "bench", "tests") for p in sorted((ROOT / pkg).rglob("*.py"))]
    return [p for p in files if p not in GENERATED]


def test_no_module_is_over_600_lines() -> None:
    long = {str(p): n for p in _sources() if (n := (ROOT / p).read_text().count("\n")) > MAX_MODULE_LINES}
    assert long == {}


def test_no_function_is_over_80_lines() -> None:
    long = {}
    for path in _sources():
        for node in ast.walk(ast.parse((ROOT / path).read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long[f"{path}:{node.lineno} {node.name}"] = lines
    assert long == {}


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


@pytest.mark.parametrize(("edges", "expected"), [
    ({"a": {"b"}, "b": {"c"}, "c": set()}, []),
    ({"a": {"b"}, "b": {"a"}}, [["a", "b"]]),
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}, [["a", "b", "c"]]),
])
def test_the_cycle_finder_finds_exactly_the_circles(edges, expected) -> None:
    assert _cycles(edges) == expected


def test_no_module_imports_itself_back_through_others() -> None:
    graph = grimp.build_graph(*PACKAGES, cache_dir=None, exclude_type_checking_imports=True)
    edges = {m: graph.find_modules_directly_imported_by(m) & graph.modules for m in graph.modules}
    assert _cycles(edges) == []
