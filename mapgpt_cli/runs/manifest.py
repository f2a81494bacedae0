"""What a run directory's manifest.json records: configuration, data checksums, times."""

from __future__ import annotations

import hashlib
import json
import platform
from datetime import datetime, timezone
from functools import lru_cache
from pathlib import Path
from typing import Any

from mapgpt_cli import __version__
from mapgpt_cli.agent.agent_spec import AgentSpec
from mapgpt_cli.agent.registry import agent_spec
from mapgpt_cli.config import Objects, RunConfig, default_objects
from mapgpt_cli.data.episodes import Episode, split_file
from mapgpt_cli.data.paths import bbox_file, connectivity_file
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.plugins import DEFAULT_AGENT, agent_entries, legacy_agent
from mapgpt_cli.records import SCHEMA_VERSION, AgentRecord, Manifest, RunIdentity, Selection


def now_iso() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def config_digest(config: RunIdentity | dict[str, Any]) -> str:
    """A short stable hash of a run configuration (names the default run directory)."""
    blob = json.dumps(config, sort_keys=True, separators=(",", ":")).encode()
    return hashlib.sha256(blob).hexdigest()[:8]


@lru_cache(maxsize=512)
def _sha256(path: str, mtime_ns: int, size: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def file_sha256(path: Path) -> str:
    stat = path.stat()
    return _sha256(str(path), stat.st_mtime_ns, stat.st_size)


def data_checksums(data_dir: Path, dataset: str, splits: list[str], episodes: list[Episode]) -> dict[str, str]:
    """sha256 of every data file the run reads: annotations, connectivity and object files."""
    files: list[Path] = []
    for split in splits:
        files.append(split_file(data_dir, dataset, split))
    for scan in sorted({ep.scan for ep in episodes}):
        files.append(connectivity_file(data_dir, scan))
        if dataset.startswith("reverie") or bbox_file(data_dir, scan).exists():
            files.append(bbox_file(data_dir, scan))
    return {str(p.relative_to(data_dir)): file_sha256(p) for p in files if p.exists()}


def build_manifest(config: RunIdentity, selection: Selection, data_dir: Path, data_files: dict[str, str]) -> Manifest:
    """The manifest of a new run. `config` is what must match to resume; it never holds a key."""
    return {
        "schema_version": SCHEMA_VERSION,
        "toolkit": "mapgpt",
        "toolkit_version": __version__,
        "python": platform.python_version(),
        "config": config,
        "config_digest": config_digest(config),
        "selection": selection,
        "dataset": config["dataset"],
        "split": config["split"],
        "data_dir": str(data_dir),
        "data_files": data_files,
        "started_at": now_iso(),
    }


def agent_record(config: RunConfig) -> AgentRecord:
    """What the manifest records of the agent apart from the model: its name, all its options, its package."""
    name = config.agent.agent_name
    entry = agent_entries().get(name)
    return {
        "name": name,
        "options": dict(config.agent.options),
        "package": entry.package if entry is not None else "?",
        "version": entry.version if entry is not None else "?",
    }


def recorded_agent(manifest: Manifest) -> str:
    """The agent a manifest's configuration names: `agent`, else the one an old-style `llm` names, else mapgpt."""
    config = manifest.get("config") or {}
    if config.get("agent"):
        return str(config["agent"])
    llm = str(config.get("llm") or "")
    return legacy_agent(llm) or (DEFAULT_AGENT if llm else "?")


def recorded_spec(manifest: Manifest) -> AgentSpec[Any] | None:
    """The spec of the agent a manifest names; None when that agent is no longer installed."""
    try:
        return agent_spec(recorded_agent(manifest))
    except ConfigError:  # an agent no longer installed: its run still scores and replays
        return None


def object_source_label(manifest: Manifest) -> str | None:
    """The run's object source as `mapgpt run` showed it; None for agents that observe nothing but the graph."""
    config = manifest.get("config") or {}
    spec = recorded_spec(manifest)
    if spec is None or "objects" not in spec.run_flags:
        return None
    recorded = config.get("objects")
    split = str(manifest.get("split") or config.get("split") or "")
    try:
        objects = (
            Objects.parse(str(recorded))
            if recorded is not None
            else default_objects(
                str(manifest.get("dataset") or config.get("dataset") or ""), split, not spec.needs_model
            )
        )
    except ConfigError:
        return str(recorded)  # a value this version does not know: shown as recorded
    return objects.describe(config.get("captions_file"), split=split)


def agent_label(manifest: Manifest) -> str:
    """What ran, as titles and headers name it: 'heuristic (no model)', 'random (seed 3)', 'mapgpt on gpt-4o-...'.

    Episode lines say `agent: mapgpt` for the heuristic too (it answers MapGPT's prompts by rule), so
    the label comes from the configuration and the model the run recorded.
    """
    config = manifest.get("config") or {}
    name = recorded_agent(manifest)
    spec = recorded_spec(manifest)
    if spec is None:
        return name if not config.get("llm") or name == config.get("llm") else f"{name} on {config['llm']}"
    if spec.needs_model:
        return f"{name} on {manifest.get('model') or config.get('llm')}"
    if "seed" in spec.run_flags:
        return f"{name} (seed {config.get('seed', 0)})"
    return f"{name} (no model)" if spec.observations != "graph" else name
