"""No built-in agent's name is compared as a string outside the registry and the agents' own modules.

Everything else asks the agent's spec (`needs_model`, `observations`, `run_flags`, its hooks), so
a plug-in agent is treated exactly as a built-in one.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "mapgpt_cli"
NAMES = {"mapgpt", "heuristic", "oracle", "random", "stop", "navgpt"}
# The registry declares the names; an agent's own modules may use its words. MapGPT's parse and
# agent and options modules compare "stop" as the stop action and the --image-overflow mode, not as an agent.
ALLOWED = {
    "plugins.py",
    "agent/registry.py",
    "agent/agent_spec.py",
    "agent/builtins.py",
    "agent/baselines.py",
    "agent/mapgpt.py",
    "agent/mapgpt_options.py",
    "agent/parse.py",
}
ALLOWED_DIRS = (
    "agent/heuristic/",
    "agent/navgpt/",
    "testing/",
)  # the heuristic and NavGPT packages; the loopback servers


def _strings(node: ast.AST) -> Iterator[str]:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        yield node.value
    elif isinstance(node, ast.Tuple | ast.List | ast.Set):
        for element in node.elts:
            yield from _strings(element)


def name_comparisons(source: str) -> list[tuple[int, str]]:
    """(line, name) of every `==`, `!=`, `in`, `startswith` test of a built-in agent's name in `source`."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare):
            sides: list[ast.AST] = [node.left, *node.comparators]
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr in ("startswith", "endswith")
        ):
            sides = list(node.args)
        else:
            continue
        found.extend((node.lineno, s) for side in sides for s in _strings(side) if s.strip().lower() in NAMES)
    return found


def test_the_scan_sees_each_form_of_comparison() -> None:
    source = 'a == "heuristic"\nb in ("oracle", "x")\nc.startswith("random")\n"stop" != d\ne = "mapgpt"\n'
    assert name_comparisons(source) == [(1, "heuristic"), (2, "oracle"), (3, "random"), (4, "stop")]


def test_no_agent_name_is_compared_outside_the_registry_and_the_agents_own_modules() -> None:
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        relative = path.relative_to(PACKAGE).as_posix()
        if relative in ALLOWED or relative.startswith(ALLOWED_DIRS):
            continue
        source = path.read_text(encoding="utf-8")
        offenders += [f"{relative}:{line}: {name!r}" for line, name in name_comparisons(source)]
        offenders += [f"{relative}: {word}" for word in ("BASELINE_LLMS", "is_baseline") if word in source]
    assert not offenders, "ask the agent's spec instead:\n" + "\n".join(offenders)


# MapGPT's own modules: its options, policy, prompt builder and wording, and the heuristic on top of them.
MAPGPT_MODULES = (
    "mapgpt_cli.agent.mapgpt",  # mapgpt.py and mapgpt_options.py
    "mapgpt_cli.agent.prompts",
    "mapgpt_cli.agent.prompt_parts",
    "mapgpt_cli.agent.task_description",
    "mapgpt_cli.agent.heuristic",
)


def mapgpt_imports(source: str) -> list[tuple[int, str]]:
    """(line, module) of every import of MapGPT's own modules in `source`, deferred imports included."""
    found = []
    for node in ast.walk(ast.parse(source)):
        names: list[str] = []
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        hits = [n for n in names if n.startswith(MAPGPT_MODULES)]
        if hits:
            found.append((node.lineno, hits[0]))
    return found


def test_the_import_scan_sees_each_form() -> None:
    source = (
        "from mapgpt_cli.agent.mapgpt_options import MapGPTOptions\n"
        "import mapgpt_cli.agent.prompts\n"
        "from mapgpt_cli.agent import mapgpt\n"
        "from mapgpt_cli.agent.agent_spec import OfflinePrompt\n"
        "def f():\n    from mapgpt_cli.agent.heuristic.reply import reply_to\n"
    )
    assert [line for line, _ in mapgpt_imports(source)] == [1, 2, 3, 6]


def test_runs_imports_nothing_of_mapgpt_and_asks_the_spec_instead() -> None:
    offenders = []
    for path in sorted((PACKAGE / "runs").rglob("*.py")):
        relative = path.relative_to(PACKAGE).as_posix()
        offenders += [f"{relative}:{line}: {module}" for line, module in mapgpt_imports(path.read_text("utf-8"))]
    assert not offenders, "go through the agent's spec (agent/spec.py) instead:\n" + "\n".join(offenders)
