"""The run configuration: choices declared once, validation with the flags' messages, a stable identity."""

from __future__ import annotations

import ast
import json
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli import config as config_module
from mapgpt_cli.agent import task_description
from mapgpt_cli.agent.mapgpt_options import MapGPTOptions, run_flag_values
from mapgpt_cli.config import (
    AgentConfig,
    CacheMode,
    Choice,
    ClientConfig,
    Dataset,
    MapMode,
    Objects,
    Observations,
    Output,
    Planning,
    ReverieSpl,
    RunConfig,
    _flag,
    _identity,
)
from mapgpt_cli.data.episodes import DATASETS
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.eval.metrics import REVERIE_SPL_MODES
from mapgpt_cli.llm.cache import CACHE_MODES
from mapgpt_cli.plugins import legacy_agent_names
from mapgpt_cli.runs.manifest import config_digest

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "scripted-gpt"


def _recorded(name: str) -> dict[str, Any]:
    return json.loads((EXAMPLE / name / "manifest.json").read_text(encoding="utf-8"))


def test_choices_are_declared_once_and_every_layer_reads_them_from_the_enums() -> None:
    assert CACHE_MODES == ("read-write", "read-only", "off") == CacheMode.values()
    assert DATASETS == ("r2r", "reverie", "reverie-v2") == Dataset.values()
    assert REVERIE_SPL_MODES == ReverieSpl.values()
    assert task_description.MAP_MODES == MapMode.values() and task_description.PLANNING_MODES == Planning.values()
    assert (
        task_description.OBSERVATION_MODES == Observations.values() and task_description.OUTPUT_MODES == Output.values()
    )
    # The names an old-style --llm still takes are the registry's, not a second list.
    assert set(legacy_agent_names()) == {"heuristic", "oracle", "random", "stop"}


def test_a_choice_prints_and_compares_as_what_the_user_types() -> None:
    assert f"{MapMode.NONE}" == str(MapMode.NONE) == "none" == MapMode.NONE
    assert json.dumps({"cache": CacheMode.READ_ONLY}) == '{"cache": "read-only"}'
    assert Planning.parse("action") is Planning.ACTION and Planning.parse(Planning.ACTION) is Planning.ACTION


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: AgentConfig(map_mode="metric"), "--map must be one of none, coordinate, topological, got 'metric'"),
        (lambda: AgentConfig(planning="greedy"), "--planning must be one of none, action, adaptive, got 'greedy'"),
        (lambda: AgentConfig(observations="video"), "--observations must be images or text, got 'video'"),
        (lambda: AgentConfig(output="yaml"), "--output must be text or json, got 'yaml'"),
        (lambda: AgentConfig(stop_after=-1), "--stop-after must be 0 or more, got -1"),
        (lambda: AgentConfig(max_tokens=0), "--max-tokens must be a positive number, got 0"),
        (lambda: AgentConfig(image_limit=-2), "--image-limit must be a positive number, got -2"),
        (lambda: ClientConfig(cache_mode="sometimes"), "--cache must be one of read-write, read-only, off, got"),
        (lambda: ClientConfig(rpm=0), "--rpm must be a positive number, got 0"),
        (lambda: ClientConfig(tpm=-5), "--tpm must be a positive number, got -5"),
        (lambda: ClientConfig(timeout_s=0.0), "--timeout must be a positive number of seconds, got 0"),
        (lambda: ClientConfig(timeout_s=float("nan")), "--timeout must be a positive number of seconds, got nan"),
        (lambda: ClientConfig(max_attempts=0), "--max-attempts must be at least 1, got 0"),
        (lambda: ClientConfig(max_retry_time_s=-1.5), "--max-retry-time must be 0 or more seconds, got -1.5"),
        (lambda: RunConfig(dataset="r3r"), "unknown dataset 'r3r'; choose one of r2r, reverie, reverie-v2"),
        (lambda: RunConfig(limit=0), "--limit must be a positive number of episodes, got 0"),
        (lambda: RunConfig(max_concurrency=0), "--max-connections must be at least 1, got 0"),
        (lambda: RunConfig(max_steps=0), "--max-steps must be at least 1, got 0"),
        (lambda: RunConfig(cost_limit_usd=-1.0), "--cost-limit must be a positive number of US dollars, got -1.0"),
        (lambda: RunConfig(reverie_spl="nearest"), "--reverie-spl must be annotated or shortest, got 'nearest'"),
    ],
)
def test_bad_values_fail_with_the_flags_one_line_message(build: Any, message: str) -> None:
    with pytest.raises(ConfigError) as raised:
        build()
    assert message in str(raised.value) and "\n" not in str(raised.value)


def test_raw_values_become_the_fields_types() -> None:
    agent = AgentConfig(llm="gpt-4o", observations="text", map_mode="none", images_dir="imgs")  # type: ignore[arg-type]
    assert agent.observations is Observations.TEXT and agent.map_mode is MapMode.NONE
    assert agent.images_dir == Path("imgs")
    assert RunConfig(dataset="reverie-v2").dataset is Dataset.REVERIE_V2  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["run-r2r", "run-reverie"])
def test_the_identity_of_an_unchanged_configuration_matches_the_recorded_manifests(name: str) -> None:
    manifest = _recorded(name)
    config = RunConfig(
        dataset=Dataset.parse(manifest["dataset"]),
        split="demo",
        agent=AgentConfig(llm="openai:scripted-gpt"),
        client=ClientConfig(base_url="http://127.0.0.1:18571/v1", cache_mode=CacheMode.READ_ONLY),
        max_concurrency=4,
    )
    assert config.identity() == manifest["config"]
    assert config_digest(config.identity()) == manifest["config_digest"]


def test_baselines_are_identified_by_name_and_the_random_seed_only() -> None:
    assert AgentConfig(llm="stop", map_mode=MapMode.NONE).identity() == {"llm": "stop"}
    assert AgentConfig(llm="random", seed=7).identity() == {"llm": "random", "seed": 7}
    assert "seed" not in AgentConfig(llm="gpt-4o", seed=7).identity()


def test_what_a_resume_may_change_stays_out_of_the_identity() -> None:
    base = RunConfig(agent=AgentConfig(llm="gpt-4o"))
    paced = replace(
        base,
        limit=3,
        episode_ids=("9001_0",),
        out=Path("elsewhere"),
        max_concurrency=2,
        cost_limit_usd=1.0,
        reverie_spl=ReverieSpl.SHORTEST,
        client=ClientConfig(base_url="http://127.0.0.1:1/v1", rpm=10, cache_mode=CacheMode.OFF),
    )
    assert paced.identity() == base.identity()
    assert replace(base, max_steps=9).identity() != base.identity()
    assert replace(base, agent=replace(base.agent, planning=Planning.ACTION)).identity() != base.identity()


def test_from_json_restores_the_recorded_run_and_keeps_the_client_of_the_base() -> None:
    original = RunConfig(
        dataset=Dataset.REVERIE,
        split="val_unseen_500",
        subset_seed=3,
        max_steps=9,
        limit=5,
        agent=AgentConfig(
            llm="gpt-4o",
            observations=Observations.TEXT,
            map_mode=MapMode.COORDINATE,
            captions_file=Path("caps.json"),
            image_limit=4,
        ),
    )
    base = RunConfig(client=ClientConfig(base_url="http://127.0.0.1:9/v1", max_attempts=2), max_concurrency=3)
    restored = RunConfig.from_json(original.to_json(), base=base)
    assert restored.identity() == original.identity()
    assert restored.agent == original.agent and restored.limit == 5
    assert restored.client == base.client and restored.max_concurrency == 3
    # A limit or episode ids given now narrow the recorded selection.
    assert RunConfig.from_json(original.to_json(), base=replace(base, limit=2)).limit == 2


def test_from_json_of_a_random_baseline_restores_its_seed() -> None:
    recorded = RunConfig(agent=AgentConfig(llm="random", seed=11), episode_ids=("9001_0", "9003_1")).to_json()
    restored = RunConfig.from_json(recorded, base=RunConfig())
    assert restored.agent.llm == "random" and restored.agent.seed == 11
    assert restored.episode_ids == ("9001_0", "9003_1")


def test_from_json_checks_recorded_values_like_flags() -> None:
    manifest = _recorded("run-r2r")
    broken = {**manifest, "config": {**manifest["config"], "map": "metric"}}
    with pytest.raises(ConfigError, match="--map must be one of"):
        RunConfig.from_json(broken, base=RunConfig())


def test_a_new_identity_field_stays_out_of_the_identity_at_its_default() -> None:
    """The `new=True` rule that keeps recorded runs matching after a flag is added."""

    @dataclass(frozen=True)
    class Part:
        old: int = _flag(1, "--old", key="old")
        added: str = _flag("captions", "--added", key="added", new=True)

    assert _identity(Part()) == {"old": 1}
    assert _identity(Part(added="none")) == {"old": 1, "added": "none"}


def test_every_config_field_names_its_flag() -> None:
    for part in (AgentConfig, ClientConfig, RunConfig):
        for f in fields(part):
            if f.name not in ("agent", "client", "refresh_cache"):
                assert str(f.metadata.get("flag", "")).startswith("--"), (part.__name__, f.name)
    assert all(issubclass(c, Choice) and c.flag_name.startswith("--") for c in Choice.__subclasses__())


def test_mapgpt_options_take_the_run_flags_under_their_own_field_names() -> None:
    agent = AgentConfig(llm="gpt-4o", planning=Planning.NONE, captions_file=Path("c.json"), max_tokens=None)
    run = RunConfig(agent=agent)
    assert run.agent.objects is not None  # the run resolves the object source
    values = run_flag_values(run)
    assert {k: v for k, v in values.items() if v is not None} == {
        "objects": run.agent.objects.value,
        "dataset": "r2r",
        "map_mode": "topological",
        "planning": "none",
        "stop_after": 3,
        "image_overflow": "describe",
        "captions_file": Path("c.json"),
    }
    # Each flag field carries the flag of the run configuration field it is named after.
    for f in fields(MapGPTOptions):
        if "flag" in f.metadata:
            part = AgentConfig if f.name in {g.name for g in fields(AgentConfig)} else RunConfig
            assert {g.name: g.metadata.get("flag") for g in fields(part)}[f.name] == f.metadata["flag"], f.name


def _package_imports(path: Path) -> set[str]:
    """Every mapgpt_cli module a file imports, deferred imports included."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("mapgpt_cli"):
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("mapgpt_cli"))
    return found


def test_config_is_a_leaf_and_the_agent_factory_has_no_cycle() -> None:
    package = REPO / "mapgpt_cli"
    # Config is three files: the field machinery (config_flags), the agent's part (agent_config), which
    # reads the agent registry (entry points) and the agents' option checks, and the rest: leaves all.
    assert _package_imports(Path(config_module.__file__)) == {
        "mapgpt_cli.choices",
        "mapgpt_cli.config_flags",
        "mapgpt_cli.agent_config",
    }
    assert _package_imports(package / "config_flags.py") == {"mapgpt_cli.errors", "mapgpt_cli.choices"}
    assert _package_imports(package / "agent_config.py") == {
        "mapgpt_cli.errors",
        "mapgpt_cli.choices",
        "mapgpt_cli.config_flags",
        "mapgpt_cli.plugins",
        "mapgpt_cli.agent_options",
    }
    for leaf in ("choices.py", "agent_options.py"):
        assert _package_imports(package / leaf) == {"mapgpt_cli.errors"}
    # The registry also names the package's own version (mapgpt_cli/__init__.py holds nothing else).
    assert _package_imports(package / "plugins.py") == {"mapgpt_cli", "mapgpt_cli.errors"}
    assert "mapgpt_cli.agent.factory" not in _package_imports(package / "agent" / "llm_setup.py")


def test_the_run_commands_defaults_are_the_configs_defaults() -> None:
    """Every `mapgpt run` option is named after a config field and defaults to that field's default."""
    from typer.main import get_command

    from mapgpt_cli.cli.app import app
    from mapgpt_cli.cli.run import NOT_CONFIG_OPTIONS

    run = get_command(app).commands["run"]  # type: ignore[attr-defined]
    assert set(NOT_CONFIG_OPTIONS) == {
        "retry_failed",
        "quiet",
        "dry_run",
        "like",
        "latency_guess",
        "output_format",
        "name",
    }
    defaults = {p.name: p.default for p in run.params if p.name not in NOT_CONFIG_OPTIONS}
    assert RunConfig.from_flags(defaults) == RunConfig()
    known = {f.name for part in (AgentConfig, ClientConfig, RunConfig) for f in fields(part)}
    assert set(defaults) <= known


# -- the object source (--objects) ------------------------------------------------------------


def test_the_object_source_defaults_by_dataset_split_and_agent() -> None:
    def objects(dataset: str, split: str, llm: str) -> Objects | None:
        return RunConfig(dataset=dataset, split=split, agent=AgentConfig(llm=llm)).agent.objects

    assert objects("reverie", "val_unseen", "gpt-4") is Objects.ANNOTATIONS  # the benchmark's standard input
    assert objects("reverie-v2", "val_unseen", "gpt-4o") is Objects.ANNOTATIONS
    assert objects("r2r", "val_unseen", "gpt-4") is Objects.CAPTIONS  # privileged ground truth for R2R
    assert objects("r2r", "val_unseen", "heuristic") is Objects.ANNOTATIONS
    assert objects("r2r", "demo", "gpt-4") is Objects.ANNOTATIONS  # the demo house's own labels
    explicit = RunConfig(dataset="reverie", split="val_unseen", agent=AgentConfig(llm="gpt-4", objects="none"))
    assert explicit.agent.objects is Objects.NONE


def test_the_object_source_enters_the_identity_only_away_from_its_default() -> None:
    def identity(objects: str | None, dataset: str = "r2r") -> dict[str, object]:
        agent = AgentConfig(llm="gpt-4", objects=objects)
        return RunConfig(dataset=dataset, split="val_unseen", agent=agent).identity()

    assert "objects" not in identity(None) and identity("captions") == identity(None)
    assert identity("annotations")["objects"] == "annotations"
    assert "objects" not in identity("annotations", "reverie")
    assert identity("captions", "reverie")["objects"] == "captions"


def test_a_manifest_without_an_object_source_reads_back_as_its_dataset_default() -> None:
    reverie = RunConfig(dataset="reverie", split="val_unseen", agent=AgentConfig(llm="gpt-4"))
    base = RunConfig(agent=AgentConfig(llm="gpt-4"), split="val_unseen")  # an R2R default: captions
    assert RunConfig.from_json(reverie.to_json(), base=base).agent.objects is Objects.ANNOTATIONS
    none = RunConfig(split="val_unseen", agent=AgentConfig(llm="gpt-4", objects="none"))
    assert RunConfig.from_json(none.to_json(), base=base).agent.objects is Objects.NONE
