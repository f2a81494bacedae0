"""Whole MapGPT episodes driven through a loopback Chat Completions server."""

from __future__ import annotations

import asyncio
import json
import re
from pathlib import Path

import pytest
from PIL import Image

from mapgpt_cli.agent.loop import run_episode
from mapgpt_cli.agent.mapgpt import MapGPTAgent
from mapgpt_cli.agent.mapgpt_options import MapGPTOptions
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.errors import ConfigError, LLMError
from mapgpt_cli.llm import ChatClient, ChatResponse, resolve_model
from mapgpt_cli.records import EpisodeStatus
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import Simulator, direction_phrase
from mapgpt_cli.testing import FaultPlan, ScriptedChatServer

OPTION = re.compile(r"^([A-Z]+)\. (.*)$", re.M)


def _user_text(request_json) -> str:
    content = request_json["messages"][-1]["content"]
    return content if isinstance(content, str) else content[-1]["text"]


def _options(request_json) -> list[tuple[str, str]]:
    text = _user_text(request_json)
    return OPTION.findall(text[text.index("Action options") :])


class OracleResponder:
    """Reads the options from the prompt and picks the one leading to the next annotated viewpoint.

    The prompt names places by id only; the responder maps ids to viewpoints with the policy's
    own map (`policies[-1]`), the way a test-side oracle may peek while the model may not.
    """

    def __init__(self, episode, output: str = "text") -> None:
        self.route = list(episode.gt_path)
        self.policies: list = []
        self.output = output
        self.seen: list[dict] = []

    def __call__(self, request_json) -> str:
        self.seen.append(request_json)
        topo = self.policies[-1].topo_map
        here = topo.current_viewpoint
        goal_index = self.route.index(here) + 1 if here in self.route else None
        label = None
        for lab, text in _options(request_json):
            if text == "stop" and goal_index == len(self.route):
                label = lab
            match = re.match(r"[a-z ]+ to Place (\d+)", text)
            if match and goal_index is not None and goal_index < len(self.route):
                if topo.viewpoint_of(int(match.group(1))) == self.route[goal_index]:
                    label = lab
        assert label is not None, _user_text(request_json)
        if self.output == "json":
            return json.dumps(
                {
                    "thought": f"next is {label}",
                    "distance": "3 m",
                    "new_planning": f"plan {len(self.seen)}",
                    "action": label,
                }
            )
        return f"Thought: next is {label}.\nDistance: 3 m\nNew Planning: plan {len(self.seen)}\nAction: {label}"


class Setup:
    """MapGPT's options with the agent's other arguments (data folder, model name sent)."""

    def __init__(self, data_dir: Path, model: str | None, **options) -> None:
        self.options = MapGPTOptions(**options)
        self.data_dir, self.model = data_dir, model

    @classmethod
    def for_model(cls, spec, data_dir: Path, **given) -> Setup:
        setup = cls(data_dir, None)
        setup.options = MapGPTOptions().for_model(spec, **given)
        return setup

    def agent(self, backend, spec=None, *, cls=MapGPTAgent, **kwargs):
        return cls(self.options, backend, spec, data_dir=self.data_dir, model=self.model, **kwargs)


class Recording(MapGPTAgent):
    """MapGPTAgent that hands each new policy to the responder."""

    def __init__(self, *args, responder, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.responder = responder

    def start_episode(self, episode, scan):
        policy = super().start_episode(episode, scan)
        self.responder.policies.append(policy)
        return policy


async def _run(base_url, config, episode, scan, responder, *, max_steps=10, spec=None, **client_kwargs):
    async with ChatClient(base_url, None, **client_kwargs) as client:
        agent = config.agent(client, spec, cls=Recording, responder=responder)
        return await run_episode(agent, episode, scan, max_steps=max_steps)


def test_full_episode_follows_the_oracle_and_logs_every_step(data_dir, episode, scan):
    responder = OracleResponder(episode)
    config = Setup(data_dir, "gpt-4", observations="text")
    spec = resolve_model("gpt-4")
    with ScriptedChatServer(responder) as server:
        run = asyncio.run(_run(server.base_url, config, episode, scan, responder, spec=spec))
        assert server.request_count == len(episode.gt_path)
    assert run.status == EpisodeStatus.OK
    assert run.viewpoints == list(episode.gt_path)
    assert len(run.steps) == len(episode.gt_path)  # three moves and the stop
    for k, record in enumerate(run.steps):
        assert record.step == k and record.parse_status == "ok"
        assert record.prompt["instruction"] == episode.instruction.strip()  # the built-in wording strips it
        assert record.prompt_tokens and record.completion_tokens and record.cost_usd > 0
        assert record.cache_hit is False and record.latency_s > 0
        assert record.plan == f"plan {k + 1}"
        assert record.raw_reply.endswith(f"Action: {record.action_label}")
    assert run.steps[-1].action == "stop" and run.steps[-1].moved_to == ()
    assert [r.moved_to[0] for r in run.steps[:-1]] == list(episode.gt_path[1:])
    # Each plan comes back as the next step's Previous Planning.
    assert run.steps[2].prompt["previous_planning"] == "plan 2"
    assert run.steps[0].prompt["history"] == "The navigation has just begun, with no history."
    assert run.steps[3].prompt["history"].count("step ") == 3
    first = responder.seen[0]
    assert first["model"] == "gpt-4" and first["temperature"] == 0 and first["max_tokens"] == 1000
    assert first["messages"][0]["role"] == "system" and "'Instruction'" in first["messages"][0]["content"]


def test_json_mode_sends_the_schema_and_parses_the_object(data_dir, episode, scan):
    responder = OracleResponder(episode, output="json")
    config = Setup(data_dir, "gpt-4o", observations="text", output="json")
    with ScriptedChatServer(responder) as server:
        run = asyncio.run(_run(server.base_url, config, episode, scan, responder))
        formats = [r.response_format for r in server.requests]
    assert formats == ["json_schema"] * len(episode.gt_path)
    schema = responder.seen[0]["response_format"]["json_schema"]["schema"]
    assert schema["properties"]["action"]["enum"] == [lab for lab, _ in _options(responder.seen[0])]
    assert run.viewpoints == list(episode.gt_path) and run.status == EpisodeStatus.OK
    assert all(r.parse_status == "ok" and r.thought.startswith("next is") for r in run.steps)


def test_json_mode_survives_a_server_without_json_schema(data_dir, episode, scan):
    responder = OracleResponder(episode, output="json")
    config = Setup(data_dir, "m", observations="text", output="json")
    with ScriptedChatServer(responder, faults=FaultPlan(reject_json_schema=True)) as server:
        run = asyncio.run(_run(server.base_url, config, episode, scan, responder))
        used = [r.response_format for r in server.requests if r.status == 200]
    assert used == ["json_object"] * len(episode.gt_path)
    assert run.viewpoints == list(episode.gt_path)


def test_unparseable_replies_fall_back_to_moving_then_stopping(data_dir, episode, scan):
    seen: list[dict] = []

    def mumble(request_json) -> str:
        seen.append(request_json)
        return "I am not sure where to go."

    config = Setup(data_dir, "m", observations="text", stop_after=2)
    with ScriptedChatServer(mumble) as server:

        async def go():
            async with ChatClient(server.base_url, None) as client:
                return await run_episode(config.agent(client), episode, scan, max_steps=10)

        run = asyncio.run(go())
    assert run.status == EpisodeStatus.PARSE_FALLBACK
    assert [r.parse_status for r in run.steps] == ["fallback:no-action"] * 3
    # Steps 0 and 1 take the first option that moves; at step 2 stop is offered and taken.
    first_options = [_options(r)[0] for r in seen]
    assert [r.action_label for r in run.steps] == ["A", "A", "A"]
    assert first_options[2] == ("A", "stop") and first_options[0][1] != "stop"
    assert run.steps[-1].action == "stop" and len(run.viewpoints) == 3


def test_planning_jump_walks_adjacent_viewpoints(data_dir, episode, scan):
    calls: list[dict] = []

    def jumper(request_json) -> str:
        calls.append(request_json)
        options = _options(request_json)
        jumps = [lab for lab, text in options if text.startswith("go to Place")]
        if jumps:
            return f"Thought: back.\nAction: {jumps[0]}"
        if len(calls) > 6:
            return "Action: A"
        moves = [lab for lab, text in options if text != "stop"]
        return f"Action: {moves[0]}"

    config = Setup(data_dir, "m", observations="text", planning="action")
    with ScriptedChatServer(jumper) as server:

        async def go():
            async with ChatClient(server.base_url, None) as client:
                agent = config.agent(client)
                sim = Simulator(scan, episode.start_viewpoint, episode.start_heading_rad)
                policy = agent.start_episode(episode, scan)
                decisions = []
                for step in range(5):
                    decision = await policy.decide(sim, step)
                    decisions.append(decision)
                    if decision.stop:
                        break
                    for vp in decision.path:
                        assert scan.is_edge(sim.state.viewpoint, vp)
                        sim.move_to(vp)
                return policy, decisions, sim

        policy, decisions, sim = asyncio.run(go())
    jumps = [d for d in decisions if len(d.path) > 1]
    assert jumps, "the map should offer a jump to an unexplored place within 5 steps"
    jump = jumps[0]
    assert jump.record.action.startswith("go to Place") and jump.record.moved_to == jump.path
    # Every viewpoint walked up to the last decision, intermediate ones included, is on the agent's trajectory.
    on_map = policy.topo_map.trajectory
    assert on_map == [vp for vp, _, _ in sim.trajectory][: len(on_map)]
    assert len(on_map) > len(decisions)
    later = decisions[decisions.index(jump) + 1].record.prompt["history"]
    assert re.search(r"step \d+: go to Place \d+ via Places? [\d, ]+", later)


def test_image_observations_respect_the_model_limit(data_dir, episode, scan, tmp_path):
    for vp in scan.viewpoints:
        for cand in Simulator(scan, vp, 0.0).candidates():
            path = tmp_path / scan.scan_id / vp / f"{cand.view_index}.jpg"
            if not path.exists():
                path.parent.mkdir(parents=True, exist_ok=True)
                Image.new("RGB", (2, 2), (10, 20, 30)).save(path, "JPEG")
    responder = OracleResponder(episode, output="json")
    spec = resolve_model("gpt-4o")
    config = Setup.for_model(spec, data_dir, images_dir=tmp_path, image_limit=4)
    assert (config.options.observations, config.options.output, config.options.image_limit) == ("images", "json", 4)
    with ScriptedChatServer(responder) as server:
        run = asyncio.run(_run(server.base_url, config, episode, scan, responder, spec=spec))
    counts = [sum(1 for p in r["messages"][1]["content"] if p["type"] == "image_url") for r in responder.seen]
    assert max(counts) == 4 and counts[0] == min(4, len(Simulator(scan, episode.start_viewpoint, 0).candidates()))
    assert run.viewpoints == list(episode.gt_path)
    assert all("base64" not in json.dumps(r.prompt) for r in run.steps)


def test_reverie_episode_prompts_carry_surroundings(data_dir):
    episode = load_episodes(data_dir, "reverie", "val_unseen")[0]
    scan = load_scan(data_dir, episode.scan)
    responder = OracleResponder(episode)
    config = Setup(data_dir, "m", dataset="reverie", observations="text")
    with ScriptedChatServer(responder) as server:
        run = asyncio.run(_run(server.base_url, config, episode, scan, responder))
    assert run.viewpoints == list(episode.gt_path)
    assert run.viewpoints[-1] in episode.goal_viewpoints
    for request, record in zip(responder.seen, run.steps, strict=False):
        assert f"Surroundings: {record.prompt['surroundings']}\n" in _user_text(request)
        assert "Distance" not in request["messages"][0]["content"]


def test_api_errors_propagate_to_the_loop(data_dir, episode, scan):
    config = Setup(data_dir, "m", observations="text")
    with ScriptedChatServer(faults=FaultPlan(rate=1.0, kinds=("500",))) as server:

        async def go():
            async with ChatClient(
                server.base_url, None, max_attempts=2, backoff_base_s=0.01, backoff_max_s=0.02
            ) as client:
                agent = config.agent(client)
                policy = agent.start_episode(episode, scan)
                with pytest.raises(LLMError):
                    await policy.decide(Simulator(scan, episode.start_viewpoint, episode.start_heading_rad), 0)
                return await run_episode(agent, episode, scan, max_steps=5)

        run = asyncio.run(go())
    assert run.status == EpisodeStatus.API_ERROR and run.steps[-1].error


def test_config_errors_are_one_line(data_dir, tmp_path):
    with pytest.raises(ConfigError, match="--images DIR"):
        Setup(data_dir, "m").agent(None)
    with pytest.raises(ConfigError, match="does not exist"):
        Setup(data_dir, "m", images_dir=tmp_path / "nope").agent(None)
    with pytest.raises(ConfigError, match="cannot read images"):
        Setup.for_model(resolve_model("gpt-3.5"), data_dir, observations="images", images_dir=tmp_path)
    with pytest.raises(ConfigError, match="planning"):
        Setup(data_dir, "m", observations="text", planning="lookahead")


class _Canned:
    """An in-process backend for checks that need no HTTP: always answers the same text."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.requests: list = []

    async def complete(self, request):
        self.requests.append(request)
        return ChatResponse(self.text, 100, 10, False, 0.001, 0, request.response_format, {})


@pytest.mark.parametrize("zero", [False, True])
def test_step0_directions_from_the_start_heading_or_the_official_zero(data_dir, episode, scan, zero):
    config = Setup(data_dir, "m", observations="text", start_heading_zero=zero)
    policy = config.agent(_Canned("Action: A")).start_episode(episode, scan)
    sim = Simulator(scan, episode.start_viewpoint, episode.start_heading_rad)
    decision = asyncio.run(policy.decide(sim, 0))
    reference = 0.0 if zero else sim.state.heading_rad
    expected = [direction_phrase(c.heading_rad, reference, c.elevation_rad) for c in sim.candidates()]
    assert [o.direction for o in policy.last_prompt.options] == expected
    assert decision.record.action == f"{expected[0]} Place 1" and decision.path == (sim.candidates()[0].viewpoint,)
    # This start heading (4.055 rad) makes the two conventions disagree.
    other = [
        direction_phrase(c.heading_rad, sim.state.heading_rad if zero else 0.0, c.elevation_rad)
        for c in sim.candidates()
    ]
    assert other != expected
