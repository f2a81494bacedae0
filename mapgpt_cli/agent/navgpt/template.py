"""NavGPT's wording: every prompt, tool description and tool message, read from a TOML template.

The built-in template (templates/navgpt.toml) is mapgpt's own wording; `mapgpt prompts
import-official PATH --agent navgpt` writes one holding the official sentences. A file may give
only the parts it changes: its tables are laid over the built-in one key by key. Every key and
every format field is checked when the file is read, so a wrong template fails before any request.
"""

from __future__ import annotations

import string
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

from mapgpt_cli.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found,unused-ignore]

SCHEMA = 1
AGENT = "navgpt"
_REACT = frozenset({"tool_descriptions", "tool_names", "action_plan", "init_observation", "agent_scratchpad"})
# Each table's keys and the format fields each text may use (the required ones must appear).
FIELDS: dict[str, dict[str, tuple[frozenset[str], frozenset[str]]]] = {
    "prompts": {
        "gpt4": (_REACT, frozenset({"action_plan", "init_observation", "agent_scratchpad"})),
        "gpt35": (_REACT, frozenset({"action_plan", "init_observation", "agent_scratchpad"})),
        "orchestrator": (_REACT, frozenset({"action_plan", "init_observation", "agent_scratchpad"})),
        "planner": (frozenset({"instruction"}), frozenset({"instruction"})),
        "history": (frozenset({"history", "previous_action", "observation"}), frozenset({"observation"})),
        "back_trace": (frozenset({"action_plan", "history", "observation"}), frozenset({"observation"})),
        "action": (
            frozenset({"action_plan", "history", "observation", "navigable_viewpoints"}),
            frozenset({"observation"}),
        ),
        # The obs_summarizer step (nav_src/scripts/obs_summarizer.py): one direction's views, a viewpoint.
        "summary_direction": (frozenset({"description"}), frozenset({"description"})),
        "summary_viewpoint": (frozenset({"description"}), frozenset({"description"})),
    },
    "tools": {
        "action_maker": (frozenset(), frozenset()),
        "action_maker_description": (frozenset(), frozenset()),
        "back_tracer": (frozenset(), frozenset()),
        "back_tracer_description": (frozenset(), frozenset()),
    },
    "messages": {
        "start_history": (frozenset({"viewpoint", "summary"}), frozenset()),
        "step_history": (frozenset({"previous_action", "viewpoint", "summary"}), frozenset()),
        "turn": (frozenset({"turned", "from_side", "to_side"}), frozenset()),
        "invalid_history": (frozenset({"viewpoint"}), frozenset()),
        "invalid_observation": (frozenset({"viewpoint", "choices"}), frozenset()),
        "back_trace_history": (frozenset(), frozenset()),
        "back_trace_invalid": (frozenset({"viewpoint"}), frozenset()),
        "missing_action": (frozenset(), frozenset()),
        "missing_action_input": (frozenset(), frozenset()),
        "answer_and_action": (frozenset(), frozenset()),
        "unparsable": (frozenset({"text"}), frozenset()),
        "incomplete": (frozenset(), frozenset()),
        "invalid_tool": (frozenset({"tool"}), frozenset()),
    },
}


@dataclass(frozen=True)
class NavGPTTemplate:
    """The texts of one template, by table and key; `source` names where they came from."""

    prompts: Mapping[str, str]
    tools: Mapping[str, str]
    messages: Mapping[str, str]
    source: str = "built-in"

    def prompt(self, key: str, **values: Any) -> str:
        """One prompt filled in (str.format, as the official PromptTemplate does)."""
        return self.prompts[key].format(**values)

    def message(self, key: str, **values: Any) -> str:
        """One tool message filled in."""
        return self.messages[key].format(**values)


def _fields(text: str, where: str) -> set[str]:
    try:
        return {name.split(".")[0].split("[")[0] for _, name, _, _ in string.Formatter().parse(text) if name}
    except ValueError as exc:
        raise ConfigError(f"{where}: malformed format field ({exc})") from None


def _checked(data: Mapping[str, Any], source: str) -> NavGPTTemplate:
    if data.get("schema") != SCHEMA:
        raise ConfigError(f"{source}: schema must be {SCHEMA}, not {data.get('schema')!r}")
    if data.get("agent") != AGENT:
        raise ConfigError(f"{source}: agent must be {AGENT!r} (is it a MapGPT template?), not {data.get('agent')!r}")
    unknown = set(data) - {"schema", "agent", *FIELDS}
    if unknown:
        raise ConfigError(f"{source}: unknown table {sorted(unknown)[0]!r}")
    tables: dict[str, dict[str, str]] = {}
    for table, keys in FIELDS.items():
        given = data.get(table)
        if not isinstance(given, Mapping):
            raise ConfigError(f"{source}: [{table}] is missing")
        for key in given:
            if key not in keys:
                raise ConfigError(f"{source}: unknown key {table}.{key}")
        tables[table] = {}
        for key, (allowed, required) in keys.items():
            text = given.get(key)
            if not isinstance(text, str):
                raise ConfigError(f"{source}: {table}.{key} must be a string")
            used = _fields(text, f"{source}: {table}.{key}")
            if used - allowed:
                raise ConfigError(
                    f"{source}: {table}.{key} uses {{{sorted(used - allowed)[0]}}}; "
                    f"allowed: {', '.join(sorted(allowed)) or 'none'}"
                )
            if required - used:
                raise ConfigError(f"{source}: {table}.{key} lacks {{{sorted(required - used)[0]}}}")
            tables[table][key] = text
    return NavGPTTemplate(tables["prompts"], tables["tools"], tables["messages"], source)


@cache
def builtin_data() -> dict[str, Any]:
    """The built-in template's tables as read from its TOML file."""
    text = resources.files("mapgpt_cli.agent.navgpt").joinpath("templates/navgpt.toml").read_text("utf-8")
    data: dict[str, Any] = tomllib.loads(text)
    return data


def template_from_data(data: Mapping[str, Any], source: str) -> NavGPTTemplate:
    """The template of `data` laid over the built-in one, checked."""
    base = builtin_data()
    merged: dict[str, Any] = {k: v for k, v in base.items() if k not in FIELDS}
    merged.update({k: v for k, v in data.items() if k not in FIELDS})
    for table in FIELDS:
        over = data.get(table, {})
        if not isinstance(over, Mapping):
            raise ConfigError(f"{source}: {table} must be a table")
        merged[table] = {**base[table], **over}
    return _checked(merged, source)


def load_template(path: Path | None) -> NavGPTTemplate:
    """The template of a TOML file (None: the built-in one); a bad file raises ConfigError naming it."""
    if path is None:
        return template_from_data({}, "built-in")
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"prompt template {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"prompt template {path} cannot be read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"prompt template {path} is not TOML: {exc}") from None
    return template_from_data(data, str(path))
