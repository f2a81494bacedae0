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
# agent modules compare "stop" as the stop action and the --image-overflow mode, not as an agent.
ALLOWED = {
    "plugins.py",
    "agent/registry.py",
    "agent/agent_spec.py",
    "agent/builtins.py",
    "agent/baselines.py",
    "agent/mapgpt.py",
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
