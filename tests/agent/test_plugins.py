"""Agents from other packages: an entry point in a dist-info folder on sys.path is found, listed and run.

No pip: each test writes a tiny package (a module and its `*.dist-info` with entry_points.txt)
into a temporary folder on sys.path, the way an installed distribution looks to importlib.metadata.
"""

from __future__ import annotations

import json
import textwrap
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from mapgpt_cli.agent.registry import agent_spec, installed_agents
from mapgpt_cli.cli.app import app
from mapgpt_cli.config import AgentConfig, ClientConfig, RunConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.plugins import forget_agents
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.testing import ScriptedChatServer

TOY = """
from dataclasses import dataclass, field

from mapgpt_cli.agent.api import AgentSpec, ChatRequest, Decision, StepRecord


@dataclass(frozen=True)
class ToyOptions:
    hops: int = field(default=1, metadata={"help": "moves before it stops"})
    greeting: str = field(default="hi", metadata={"help": "what it asks the model"})


class ToyPolicy:
    def __init__(self, options, model):
        self.options, self.model = options, model

    async def decide(self, sim, step):
        here = sim.state.viewpoint
        usage, extra = {}, {"hops": self.options.hops}
        if self.model is not None:
            response = await self.model.complete(
                ChatRequest(model=self.model.name, messages=({"role": "user", "content": f"{self.options.greeting} {here}"},))
            )
            usage, extra["said"] = self.model.usage(response), response.text
        if step >= self.options.hops or not sim.candidates():
            return Decision(stop=True, record=StepRecord(step=step, viewpoint=here, action="stop", extra=extra, **usage))
        nxt = sim.candidates()[0].viewpoint
        record = StepRecord(step=step, viewpoint=here, action=f"go to {nxt}", moved_to=(nxt,), extra=extra, **usage)
        return Decision(stop=False, path=(nxt,), record=record)


class ToyAgent:
    name = "toy"

    def __init__(self, options, model):
        self.options, self.model = options, model

    def start_episode(self, episode, scan):
        return ToyPolicy(self.options, self.model)


TOY = AgentSpec(
    name="toy",
    description="moves `hops` times to the first candidate, then stops",
    build=lambda ctx: ToyAgent(ctx.options, None),
    options=ToyOptions,
)
TOY_MODEL = AgentSpec(
    name="toy-model",
    description="the toy, asking the model at every step",
    build=lambda ctx: ToyAgent(ctx.options, ctx.model),
    options=ToyOptions,
    needs_model=True,
)
NOT_A_SPEC = object()
"""

ENTRY_POINTS = """
[mapgpt.agents]
toy = toy_agents:TOY
toy-model = toy_agents:TOY_MODEL
broken = toy_broken:SPEC
wrong = toy_agents:NOT_A_SPEC
"""


@pytest.fixture
def plugin_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    root = tmp_path / "site"
    (root / "toy_agents-1.2.dist-info").mkdir(parents=True)
    (root / "toy_agents.py").write_text(textwrap.dedent(TOY), encoding="utf-8")
    (root / "toy_broken.py").write_text("raise RuntimeError('the toy plug-in is broken')\n", encoding="utf-8")
    info = root / "toy_agents-1.2.dist-info"
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-agents\nVersion: 1.2\n", encoding="utf-8")
    (info / "entry_points.txt").write_text(ENTRY_POINTS, encoding="utf-8")
    monkeypatch.syspath_prepend(str(root))
    forget_agents()
    yield root
    forget_agents()


def test_an_installed_plugin_is_listed_beside_the_built_ins_and_a_broken_one_is_named(plugin_dir: Path) -> None:
    agents, warnings = installed_agents()
    packages = {a.spec.name: (a.package, a.version) for a in agents}
    assert packages["toy"] == ("toy-agents", "1.2") and packages["mapgpt"][0] == "mapgpt-cli"
    assert {"heuristic", "navgpt", "oracle", "random", "stop", "toy-model"} <= set(packages)
    assert len(warnings) == 2 and all("\n" not in w for w in warnings)
    assert any("'broken'" in w and "toy-agents" in w and "the toy plug-in is broken" in w for w in warnings)
    assert any("'wrong'" in w and "not an agent spec" in w for w in warnings)
    with pytest.raises(ConfigError, match="'broken'.*failed to load"):
        agent_spec("broken")


def test_mapgpt_agents_lists_the_plugin_and_warns_about_the_broken_one(plugin_dir: Path) -> None:
    result = CliRunner().invoke(app, ["agents"])
    assert result.exit_code == 0, result.output
    assert "toy-agents" in result.stdout and "1.2" in result.stdout and "toy-model" in result.stdout
    shown = CliRunner().invoke(app, ["agents", "show", "toy"])
    assert shown.exit_code == 0, shown.output
    assert "hops" in shown.stdout and "moves before it stops" in shown.stdout and "greeting" in shown.stdout


def test_a_plugin_runs_through_the_harness_with_its_options_and_extra_fields(plugin_dir: Path, tmp_path: Path) -> None:
    config = RunConfig(limit=2, out=tmp_path / "run", agent=AgentConfig(agent="toy", agent_options=("hops=2",)))
    assert config.identity()["agent"] == "toy" and config.identity()["agent_options"] == {"hops": 2}
    assert "llm" not in config.identity()  # it needs no model
    result = execute_run(config)
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["agent"] == {
        "name": "toy",
        "options": {"hops": 2, "greeting": "hi"},
        "package": "toy-agents",
        "version": "1.2",
    }
    line = result.run.episodes[0]
    assert len(line["trajectory"]) == 3 and [s["extra"] for s in line["steps"]] == [{"hops": 2}] * 3
    shown = CliRunner().invoke(app, ["replay", line["instr_id"], "--run", str(tmp_path / "run")])
    assert shown.exit_code == 0, shown.output
    assert "hops" in shown.stdout and "toy" in shown.stdout  # the agent's own step fields, and what ran


def _echo(request: dict[str, Any]) -> str:
    return "echo: " + str(request["messages"][-1]["content"])


def test_a_plugin_with_a_model_gets_the_cached_client(plugin_dir: Path, tmp_path: Path) -> None:
    with ScriptedChatServer(_echo) as server:
        client = ClientConfig(base_url=server.base_url, cache_dir=tmp_path / "cache")
        agent = AgentConfig(agent="toy-model", llm="openai:toy", agent_options={"greeting": "hello"})
        first = execute_run(RunConfig(limit=2, out=tmp_path / "a", agent=agent, client=client))
        asked = len(server.requests)
        again = execute_run(RunConfig(limit=2, out=tmp_path / "b", agent=agent, client=client))
        assert len(server.requests) == asked > 0  # the second run is served by the response cache
    steps = first.run.episodes[0]["steps"]
    assert steps[0]["extra"]["said"].startswith("echo: hello ") and steps[0]["cache_hit"] is False
    assert again.run.episodes[0]["steps"][0]["cache_hit"] is True
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert manifest["model"] == "toy" and manifest["config"]["agent"] == "toy-model"
    assert manifest["config"]["llm"] == "openai:toy"


def test_an_install_that_predates_the_entry_points_reads_the_built_ins_from_pyproject(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import mapgpt_cli.plugins as plugins

    monkeypatch.setattr(plugins.metadata, "entry_points", lambda group: [])  # metadata without the group
    forget_agents()
    try:
        entries = plugins.agent_entries()
        assert set(entries) == {"heuristic", "mapgpt", "navgpt", "oracle", "random", "stop"}
        assert entries["stop"].value == "mapgpt_cli.agent.builtins:STOP" and entries["stop"].package == "mapgpt-cli"
        assert agent_spec("stop").name == "stop"
    finally:
        forget_agents()
