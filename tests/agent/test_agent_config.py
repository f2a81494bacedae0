"""`--agent` apart from `--llm`: how a run configuration names its agent, checks its options and records them."""

from __future__ import annotations

import pytest

from mapgpt_cli.agent.registry import options_of, spec_of
from mapgpt_cli.config import AgentConfig, RunConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.runs.execute import default_run_dir
from mapgpt_cli.sweep.sweep_spec import build_spec


def test_the_agent_comes_from_agent_else_from_an_old_style_llm_else_it_is_mapgpt() -> None:
    assert AgentConfig().agent_name == "heuristic"  # --llm's default names the heuristic, as before
    assert AgentConfig(llm="oracle").agent_name == "oracle" and AgentConfig(llm="oracle").model is None
    assert AgentConfig(llm="gpt-4o").agent_name == "mapgpt" and AgentConfig(llm="gpt-4o").model == "gpt-4o"
    assert AgentConfig(agent="stop", llm="gpt-4o").model is None  # needs none: the model is not used
    with pytest.raises(ConfigError, match=r"--agent mapgpt needs a model, and --llm random is an agent"):
        AgentConfig(agent="mapgpt", llm="random")
    with pytest.raises(ConfigError, match=r"unknown --agent 'orcale' \(did you mean oracle\?\); installed agents:"):
        AgentConfig(agent="orcale")


def test_options_are_typed_by_the_agents_class_and_enter_the_identity_off_their_defaults() -> None:
    agent = AgentConfig(agent="random", agent_options=("moves=2", "actions=30"))
    assert agent.agent_options == (("actions", 30), ("moves", 2))
    assert options_of(agent).moves == 2 and options_of(agent).actions == 30
    assert agent.identity() == {"llm": "random", "seed": 0, "agent_options": {"moves": 2}}
    assert AgentConfig(agent="random", agent_options={"moves": 5}).identity() == {"llm": "random", "seed": 0}
    mapgpt = AgentConfig(llm="gpt-4o", agent_options=("start_heading_zero=yes", "temperature=0.5"))
    assert mapgpt.options == {"temperature": 0.5, "start_heading_zero": True}
    assert mapgpt.identity()["agent_options"] == {"start_heading_zero": True, "temperature": 0.5}
    plain, tuned = RunConfig(agent=AgentConfig(llm="gpt-4o")), RunConfig(agent=mapgpt)
    assert default_run_dir(plain) != default_run_dir(tuned)  # its own folder; a resume with other options is refused


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (
            ("mvoes=1",),
            r"random has no option 'mvoes' \(did you mean moves\?\); its options: moves \(int\), actions \(int\)",
        ),
        (("moves=1.5",), r"random's moves takes int, got '1.5'"),
        (("moves=true",), r"random's moves takes int"),
        (("moves",), r"must look like KEY=VALUE"),
        ({"moves": None}, r"random's moves takes int"),
    ],
)
def test_a_bad_option_is_one_line_naming_the_valid_keys(options: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as caught:
        AgentConfig(agent="random", agent_options=options)  # type: ignore[arg-type]
    assert "\n" not in str(caught.value)


def test_an_agent_without_options_says_so() -> None:
    with pytest.raises(ConfigError, match="agent oracle has no option 'depth'; its options: none"):
        AgentConfig(agent="oracle", agent_options=("depth=2",))


def test_a_manifest_records_agent_and_options_and_reads_them_back() -> None:
    config = RunConfig(agent=AgentConfig(agent="random", seed=4, agent_options=("moves=3",)))
    restored = RunConfig.from_json(config.to_json(), base=RunConfig())
    assert restored.identity() == config.identity() and restored.agent.agent_name == "random"
    # A record without `agent` is the old format: its llm names the agent, whatever the base says.
    old = RunConfig.from_json({"config": {"llm": "stop", "dataset": "r2r", "split": "demo"}}, base=config)
    assert old.agent.agent_name == "stop" and old.agent.agent_options == ()


def test_spec_questions_replace_name_checks() -> None:
    assert spec_of(AgentConfig(llm="gpt-4o")).needs_model and spec_of(AgentConfig(llm="gpt-4o")).offline is not None
    assert not spec_of(AgentConfig()).needs_model and spec_of(AgentConfig()).observations == "text"
    assert spec_of(AgentConfig(llm="stop")).observations == "graph"


def test_a_sweep_grids_agents_and_their_options(tmp_path) -> None:
    spec = build_spec(
        {"agent": {"actions": 20}, "grid": {"agent.moves": [2, 3]}},
        {"out": tmp_path, "agent": "random"},
        grid=["seed=0,1"],
    )
    cells = spec.cells()
    assert [c.name for c in cells] == [
        "agent.moves-2__seed-0", "agent.moves-2__seed-1", "agent.moves-3__seed-0", "agent.moves-3__seed-1"
    ]  # fmt: skip
    assert cells[0].config.agent.options == {"moves": 2, "actions": 20}
    assert spec.to_json()["fixed"]["agent.actions"] == 20 and spec.to_json()["grid"]["agent.moves"] == [2, 3]
    both = build_spec(None, {"out": tmp_path, "llm": "gpt-4o"}, grid=["agent=mapgpt,heuristic"]).cells()
    assert [c.config.agent.agent_name for c in both] == ["mapgpt", "heuristic"]
    with pytest.raises(ConfigError, match="sweep cell agent.moves-x: --agent-option moves=x"):
        build_spec(None, {"out": tmp_path, "agent": "random"}, grid=["agent.moves=x"]).cells()


def test_mapgpt_takes_its_flag_fields_from_the_run_flags_and_not_from_agent_options() -> None:
    with pytest.raises(
        ConfigError, match=r"agent mapgpt takes map_mode from --map; its options: temperature"
    ) as caught:
        AgentConfig(llm="gpt-4o", agent_options=("map_mode=none",))
    assert "\n" not in str(caught.value)
    # The options instance holds the --agent-option values; the run's flags fill the rest when it is built.
    assert options_of(AgentConfig(llm="gpt-4o", agent_options=("temperature=0.5",))).temperature == 0.5


def test_mapgpt_options_are_the_model_defaults_then_the_run_flags_then_the_agent_options() -> None:
    from mapgpt_cli.agent.mapgpt_options import run_options
    from mapgpt_cli.choices import MapMode, Output
    from mapgpt_cli.llm.models import resolve_model

    spec = resolve_model("gpt-4o")
    agent = AgentConfig(llm="gpt-4o", map_mode=MapMode.NONE, output=Output.TEXT, agent_options=("temperature=0.3",))
    run = RunConfig(agent=agent)
    options = run_options(run, options_of(run.agent), spec)
    assert (options.map_mode, options.output, options.temperature) == ("none", "text", 0.3)
    assert (options.observations, options.image_limit) == (spec.observations, spec.image_limit)  # the model's
    assert options.dataset == "r2r" and options.planning == "adaptive" and options.max_tokens == 1000
