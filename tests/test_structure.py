"""The package's shape: unique module names, every module in docs/architecture.md, no import cycles.

Module sizes are a report (`python scripts/module_sizes.py`), not a cap: cohesion comes first, and
only a module past HARD_LIMIT lines, far beyond any in the package, fails here.
"""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "mapgpt_cli"
ARCHITECTURE = PACKAGE_DIR.parent / "docs" / "architecture.md"
HARD_LIMIT = 900  # twice the largest module today: a backstop against a dumping ground, not a style rule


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
def test_no_module_is_past_the_hard_limit(name: str) -> None:
    lines = len(MODULES[name].read_text(encoding="utf-8").splitlines())
    assert lines <= HARD_LIMIT, f"{MODULES[name]} has {lines} lines; does it hold more than one job?"


def _name_clashes(paths: list[Path]) -> dict[str, list[str]]:
    """File names shared by two or more modules outside cli/ (whose modules are named after commands)."""
    by_name: dict[str, list[str]] = defaultdict(list)
    for path in paths:
        relative = path.relative_to(PACKAGE_DIR)
        if path.name != "__init__.py" and relative.parts[0] != "cli":
            by_name[path.name].append(relative.as_posix())
    return {name: sorted(where) for name, where in by_name.items() if len(where) > 1}


def test_a_name_clash_is_found() -> None:
    paths = [PACKAGE_DIR / p for p in ("runs/retry.py", "llm/retry.py", "cli/run.py", "runs/run.py", "a/__init__.py")]
    assert _name_clashes(paths) == {"retry.py": ["llm/retry.py", "runs/retry.py"]}


def test_no_two_modules_outside_cli_share_a_file_name() -> None:
    clashes = _name_clashes(list(MODULES.values()))
    assert not clashes, "rename one of each (say what it holds):\n" + "\n".join(
        f"{name}: {', '.join(where)}" for name, where in sorted(clashes.items())
    )


# docs/architecture.md's tree: a line `  pkg/` or `  pkg/sub/` (two spaces) opens a package's entry,
# a line `  name.py` one of the top-level modules; deeper-indented lines continue the entry above.
_PACKAGE_LINE = re.compile(r"^  ([a-z_]+(?:/[a-z_]+)*)/(?:\s|$)")
_MODULE_LINE = re.compile(r"^  [a-z_]+\.py\b")


def _doc_entries(doc: str) -> dict[str, str]:
    """Package path ("" for the top level) -> the text of its entries in the doc's first code block."""
    tree = doc.split("```", 2)[1]
    entries: dict[str, str] = defaultdict(str)
    current: str | None = None
    for line in tree.splitlines():
        if match := _PACKAGE_LINE.match(line):
            current = match.group(1)
        elif _MODULE_LINE.match(line):
            current = ""
        if current is not None:
            entries[current] += line + "\n"
    return dict(entries)


def _undocumented(paths: list[Path], doc: str) -> list[str]:
    """Modules the doc's tree does not name: a package's by bare name in its entry, a top-level one as `name.py`."""
    entries = _doc_entries(doc)
    missing = []
    for path in paths:
        relative = path.relative_to(PACKAGE_DIR)
        if path.name == "__init__.py" or path.name == "__main__.py":
            continue
        package = relative.parent.as_posix() if relative.parent.parts else ""
        word = path.name if not package else path.stem
        if not re.search(rf"(?<![\w/.]){re.escape(word)}(?!\w)", entries.get(package, "")):
            missing.append(relative.as_posix())
    return sorted(missing)


def test_an_undocumented_module_is_found() -> None:
    doc = "```\nmapgpt_cli/\n  config.py the configuration; choices.py\n  llm/      types, client\n            (cache)\n```\n"
    paths = [PACKAGE_DIR / p for p in ("config.py", "choices.py", "errors.py", "llm/types.py", "llm/cache.py")]
    paths += [PACKAGE_DIR / p for p in ("llm/retry_policy.py", "sim/types.py", "llm/__init__.py")]
    assert _undocumented(paths, doc) == ["errors.py", "llm/retry_policy.py", "sim/types.py"]


def test_the_architecture_doc_names_every_module() -> None:
    doc = ARCHITECTURE.read_text(encoding="utf-8")
    missing = _undocumented(list(MODULES.values()), doc)
    assert not missing, "docs/architecture.md's tree misses:\n" + "\n".join(missing)
    stale = sorted(p for p in _doc_entries(doc) if p and not (PACKAGE_DIR / p / "__init__.py").is_file())
    assert not stale, f"docs/architecture.md names packages that do not exist: {stale}"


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


def test_the_size_report_lists_modules_largest_first_with_the_total(tmp_path: Path) -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location("module_sizes", PACKAGE_DIR.parent / "scripts" / "module_sizes.py")
    assert spec is not None and spec.loader is not None
    sizes_script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sizes_script)
    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    (package / "a.py").write_text("x = 1\n")
    (package / "sub" / "b.py").write_text("x = 1\ny = 2\nz = 3\n")
    sizes = sizes_script.module_sizes(package)
    assert [(n, p.as_posix()) for n, p in sizes] == [(3, "pkg/sub/b.py"), (1, "pkg/a.py")]
    assert sizes_script.report(sizes, top=1).splitlines() == [
        "     3   75.0%  pkg/sub/b.py",
        "     4  100.0%  2 modules",
    ]


def test_only_cli_imports_the_sweep_package() -> None:
    # sweep/ sits between cli/ and report/: a layer below that imports it would close a loop of layers
    graph = _graph()
    users = sorted(
        f"{name} -> {dep}"
        for name, deps in graph.items()
        if not name.startswith(("mapgpt_cli.sweep", "mapgpt_cli.cli"))
        for dep in deps
        if dep.startswith("mapgpt_cli.sweep")
    )
    assert not users, "only cli/ uses mapgpt_cli.sweep:\n" + "\n".join(users)
