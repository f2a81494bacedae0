"""The package's shape: modules of one job (none over 450 lines) and no import cycles, deferred imports included."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "mapgpt_cli"
MAX_MODULE_LINES = 450


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE_DIR.rglob("*.py"))}


def _imports(name: str, path: Path) -> set[str]:
    """Modules of the package that `name` imports anywhere (module level, functions, TYPE_CHECKING)."""
    is_package = path.name == "__init__.py"
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this module's package
                base_parts = name.split(".") if is_package else name.split(".")[:-1]
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            found.add(base)
            # `from package import name` imports the submodule when `name` is one.
            found.update(f"{base}.{alias.name}" for alias in node.names if f"{base}.{alias.name}" in MODULES)
    return {m for m in found if m in MODULES and m != name}


def _graph() -> dict[str, set[str]]:
    return {name: _imports(name, path) for name, path in MODULES.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each as one cycle path."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph[node]):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return components


def _cycle_path(graph: dict[str, set[str]], members: list[str]) -> str:
    """One concrete cycle through the component's first member, as `a -> b -> a`."""
    start, inside = members[0], set(members)
    path, seen = [start], {start}
    while True:
        nxt = next(m for m in sorted(graph[path[-1]]) if m in inside)
        if nxt in seen:
            return " -> ".join(path[path.index(nxt) :] + [nxt])
        path.append(nxt)
        seen.add(nxt)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_module_is_over_450_lines(name: str) -> None:
    lines = len(MODULES[name].read_text(encoding="utf-8").splitlines())
    assert lines <= MAX_MODULE_LINES, f"{MODULES[name]} has {lines} lines; split it by responsibility"


def test_the_graph_sees_deferred_and_from_package_imports() -> None:
    graph = _graph()
    assert "mapgpt_cli.llm.types" in graph["mapgpt_cli.llm.cache"]
    assert "mapgpt_cli.agent.heuristic" in graph["mapgpt_cli.agent.builtins"]  # imported inside a function
    assert "mapgpt_cli.agent.heuristic.reply" in graph["mapgpt_cli.agent.heuristic"]


def test_a_cycle_is_found_and_printed() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    (component,) = _cycles(graph)
    assert component == ["a", "b", "c"] and _cycle_path(graph, component) == "a -> b -> c -> a"


def test_no_import_cycles() -> None:
    graph = _graph()
    cycles = _cycles(graph)
    assert not cycles, "import cycles:\n" + "\n".join(_cycle_path(graph, c) for c in cycles)


def test_the_package_never_imports_its_testing_servers() -> None:
    graph = _graph()
    users = sorted(
        f"{name} -> {dep}"
        for name, deps in graph.items()
        if not name.startswith("mapgpt_cli.testing")
        for dep in deps
        if dep.startswith("mapgpt_cli.testing")
    )
    assert not users, "mapgpt_cli.testing is for tests, benchmarks and examples only:\n" + "\n".join(users)
