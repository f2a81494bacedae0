"""The installed agents: the `mapgpt.agents` entry points, read with importlib.metadata and loaded on first use.

A leaf module like config.py (it imports nothing of the package but errors.py): config.py asks it
which agent a run names and what that agent reads, so every layer sees the same registry. Each
entry point names an agent spec object (mapgpt_cli/agent/agent_spec.py `AgentSpec`); the built-in agents
are declared in pyproject.toml exactly as a third-party package declares its own:

    [project.entry-points."mapgpt.agents"]
    my-agent = "my_package.spec:SPEC"

Only the named agent's module is imported when a run starts; `mapgpt agents` imports them all, and
a plug-in that fails to load is reported in one line naming it, never as a crash.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any, Protocol

from mapgpt_cli import __version__
from mapgpt_cli.errors import ConfigError, did_you_mean

GROUP = "mapgpt.agents"
DISTRIBUTION = "mapgpt-cli"  # the package's own distribution: its entry points are the built-in agents
DEFAULT_AGENT = "mapgpt"  # what `--agent` means when neither it nor a legacy `--llm NAME` says otherwise


class AgentTraits(Protocol):
    """What the run configuration reads of an agent spec (mapgpt_cli.agent.agent_spec.AgentSpec has all of it)."""

    @property
    def name(self) -> str: ...
    @property
    def needs_model(self) -> bool: ...
    @property
    def run_flags(self) -> tuple[str, ...]: ...
    @property
    def legacy_llm(self) -> bool: ...
    @property
    def options(self) -> type[Any]: ...
    @property
    def grounds(self) -> bool: ...


@dataclass(frozen=True)
class AgentEntry:
    """One entry point of the group: the agent's name, the object it names, and the package that declares it."""

    name: str
    value: str  # "module:attribute"
    package: str
    version: str


def _own_source_entries() -> dict[str, AgentEntry]:
    """The built-ins as pyproject.toml declares them, for a source tree whose installed metadata predates them."""
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    if not pyproject.is_file():
        return {}
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib  # type: ignore[import-not-found,unused-ignore]
    try:
        project = tomllib.loads(pyproject.read_text(encoding="utf-8")).get("project", {})
    except (OSError, tomllib.TOMLDecodeError):
        return {}
    table = project.get("entry-points", {}).get(GROUP, {})
    version = __version__  # the source tree's own (pyproject.toml takes it from there)
    return {str(k): AgentEntry(str(k), str(v), DISTRIBUTION, version) for k, v in table.items()}


@cache
def agent_entries() -> Mapping[str, AgentEntry]:
    """Every agent entry point installed, by name; the first declaration of a name wins."""
    found: dict[str, AgentEntry] = {}
    for point in metadata.entry_points(group=GROUP):
        dist = point.dist
        package = dist.metadata["Name"] if dist is not None else "?"
        version = dist.version if dist is not None else "?"
        found.setdefault(point.name, AgentEntry(point.name, point.value, package, version))
    if not any(entry.package == DISTRIBUTION for entry in found.values()):
        # An editable install made before the entry points existed: read them from the source tree.
        for name, entry in _own_source_entries().items():
            found.setdefault(name, entry)
    return dict(sorted(found.items()))


def _load(entry: AgentEntry) -> Any:
    module_name, _, attribute = entry.value.partition(":")
    try:
        target: Any = importlib.import_module(module_name.strip())
        for part in attribute.strip().split(".") if attribute.strip() else ():
            target = getattr(target, part)
    except Exception as exc:  # a plug-in's own bug: named in one line, never a traceback
        raise ConfigError(
            f"agent plug-in {entry.name!r} ({entry.package} {entry.version}, {entry.value}) failed to load: "
            f"{type(exc).__name__}: {exc}"
        ) from None
    if getattr(target, "name", None) != entry.name:
        raise ConfigError(
            f"agent plug-in {entry.name!r} ({entry.package}, {entry.value}) is not an agent spec named {entry.name!r}"
        )
    return target


@cache
def load_agent(name: str) -> Any:
    """The spec object the entry point `name` names; a one-line error with did-you-mean for an unknown name."""
    entries = agent_entries()
    entry = entries.get(name.strip())
    if entry is None:
        known = ", ".join(entries) or "none (reinstall mapgpt-cli: pip install -e .)"
        raise ConfigError(f"unknown --agent {name!r}{did_you_mean(name, entries)}; installed agents: {known}")
    return _load(entry)


def agent_traits(name: str) -> AgentTraits:
    """The spec of agent `name`, as the run configuration reads it."""
    traits: AgentTraits = load_agent(name)
    return traits


def legacy_agent(llm: str | None) -> str | None:
    """The agent an old-style `--llm NAME` named (the built-ins that had no model), else None."""
    if llm is None or llm.strip() not in agent_entries():
        return None
    try:
        traits = agent_traits(llm.strip())
    except ConfigError:
        return None
    return traits.name if traits.legacy_llm and not traits.needs_model else None


def legacy_agent_names() -> tuple[str, ...]:
    """The agents an old-style `--llm NAME` may still name (listed beside the models in an unknown --llm error)."""
    return tuple(name for name in agent_entries() if legacy_agent(name) is not None)


def load_all_agents() -> tuple[list[tuple[AgentEntry, Any]], list[str]]:
    """Every installed agent that loads, with its entry; and one warning line per plug-in that does not."""
    loaded, warnings = [], []
    for entry in agent_entries().values():
        try:
            loaded.append((entry, load_agent(entry.name)))
        except ConfigError as exc:
            warnings.append(f"warning: {exc}")
    return loaded, warnings


def forget_agents() -> None:
    """Read the entry points afresh (a test that adds a plug-in to sys.path calls this)."""
    agent_entries.cache_clear()
    load_agent.cache_clear()
