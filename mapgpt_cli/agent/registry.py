"""The agent registry as the agent layer sees it: typed specs of the installed agents (entry points, plugins.py)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from mapgpt_cli.agent.agent_spec import AgentSpec
from mapgpt_cli.config import AgentConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.plugins import AgentEntry, agent_entries, legacy_agent, load_agent, load_all_agents


@dataclass(frozen=True)
class InstalledAgent:
    """An agent spec and the package that declares it."""

    spec: AgentSpec[Any]
    package: str
    version: str


def _checked(entry: AgentEntry, found: Any) -> AgentSpec[Any]:
    if not isinstance(found, AgentSpec):
        raise ConfigError(
            f"agent plug-in {entry.name!r} ({entry.package}, {entry.value}) names a {type(found).__name__}, "
            "not a mapgpt_cli.agent.api.AgentSpec"
        )
    return found


def agent_spec(name: str) -> AgentSpec[Any]:
    """The spec of the installed agent `name`; a one-line error (with did-you-mean) for an unknown one."""
    found = load_agent(name)
    return _checked(agent_entries()[name.strip()], found)


def spec_of(agent: AgentConfig) -> AgentSpec[Any]:
    """The spec of the agent a run configuration names."""
    return agent_spec(agent.agent_name)


def options_of(agent: AgentConfig) -> Any:
    """The agent's options instance (its class's defaults with the run's --agent-option values)."""
    return spec_of(agent).make_options(agent.options)


def installed_agents() -> tuple[list[InstalledAgent], list[str]]:
    """Every installed agent, by name; one warning line per plug-in that fails to load or is no spec."""
    loaded, warnings = load_all_agents()
    out = []
    for entry, found in loaded:
        try:
            out.append(InstalledAgent(_checked(entry, found), entry.package, entry.version))
        except ConfigError as exc:
            warnings.append(f"warning: {exc}")
    return out, warnings


def legacy_llm_note(llm: str) -> str | None:
    """The note for an old-style `--llm NAME` that names an agent; None for a model."""
    name = legacy_agent(llm)
    if name is None:
        return None
    return f"note: --llm {name} is an agent; use --agent {name} (it needs no model)"
