"""The heuristic reads the parts a prompt is built from, so any template's wording drives it alike."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from mapgpt_cli.agent.heuristic import MODEL_NAME, HeuristicAgent, HeuristicBackend, heuristic_agent, read_prompt
from mapgpt_cli.agent.heuristic.prompt_reader import PromptView, view_of
from mapgpt_cli.agent.loop import run_episode
from mapgpt_cli.agent.mapgpt_options import MapGPTOptions
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.llm import ChatRequest, ChatResponse
from mapgpt_cli.sim.scan import load_scan

MAX_STEPS = 15

# Every phrase the text reader keys on is worded otherwise: headers, options, moves, map, history.
REWORDED = """\
schema = 1
name = "reworded"

[user]
layout = [
  ["instruction", "Your task: {instruction}"],
  ["history", "So far: {history}"],
  ["trajectory", "Route so far: {trajectory}"],
  ["map", "Known links:\\n{map}"],
  ["supplementary", "Seen elsewhere:\\n{supplementary}"],
  ["surroundings", "Around you: {surroundings}"],
  ["previous_planning", "Your last plan:\\n{previous_planning}"],
  ["action_options", "Choices at step {step}:\\n{action_options}"],
]

[lists]
option = "({label}) {text}"

[phrases]
jump = "walk back to"
history_item = "#{step} {action}"
history_join = "; "
place_text = "spot {place} ({description})"
move_text = "{direction} spot {place}{via} ({description})"
move_plain = "{direction} spot {place}{via}"
via_one = " passing spot {places}"
via_many = " passing spots {places}"
via_join = " and "
trajectory = "spots {places}"
trajectory_join = " > "
connectivity = "spot {place} links to {places}"
connectivity_join = " / "
"""


@pytest.fixture()
def reworded(tmp_path: Path) -> Path:
    path = tmp_path / "reworded.toml"
    path.write_text(REWORDED, encoding="utf-8")
    return path


def _spread(episodes: list, count: int) -> list:
    return episodes[:: len(episodes) // count][:count]


class _BothReaders(HeuristicBackend):
    """The heuristic backend that also keeps, per request, the parts' view and the text reader's view."""

    def __init__(self, prompt_of, seen: list[tuple[PromptView | None, PromptView]]) -> None:
        super().__init__(prompt_of)
        self.seen = seen

    async def complete(self, request: ChatRequest) -> ChatResponse:
        prompt = self.prompt_of() if self.prompt_of is not None else None
        self.seen.append((view_of(prompt) if prompt is not None else None, read_prompt(request.messages)))
        return await super().complete(request)


class _Comparing(HeuristicAgent):
    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.seen: list[tuple[PromptView | None, PromptView]] = []

    def start_episode(self, episode, scan):
        policy = super().start_episode(episode, scan)
        policy.backend = _BothReaders(lambda: policy.last_prompt, self.seen)
        return policy


def _runs(agent, episodes, data_dir):
    async def go():
        return [await run_episode(agent, e, load_scan(data_dir, e.scan), max_steps=MAX_STEPS) for e in episodes]

    return asyncio.run(go())


@pytest.mark.parametrize(
    ("dataset", "overrides"),
    [
        ("r2r", {}),
        ("reverie", {}),
        ("r2r", {"planning": "action"}),
        ("reverie", {"map_mode": "none", "planning": "none", "output": "json"}),
    ],
)
def test_the_parts_give_the_view_the_text_reader_gets_from_the_built_in_wording(data_dir, dataset, overrides):
    episodes = _spread(load_episodes(data_dir, dataset, "val_unseen"), 4)
    options = MapGPTOptions(dataset=dataset, **{"observations": "text", "output": "text", **overrides})
    agent = _Comparing(options, HeuristicBackend(), data_dir=data_dir, model=MODEL_NAME)
    _runs(agent, episodes, data_dir)
    assert len(agent.seen) > 4 * 3
    for from_parts, from_text in agent.seen:
        assert from_parts == from_text
    if overrides.get("planning") == "action":  # planning jumps were offered and read as jumps
        assert any(o.via or o.direction == "go" for view, _ in agent.seen for o in view.options if view)


@pytest.mark.parametrize("dataset", ["r2r", "reverie"])
def test_a_reworded_template_drives_the_heuristic_to_the_same_decisions(data_dir, reworded, dataset):
    episodes = _spread(load_episodes(data_dir, dataset, "val_unseen"), 8)
    builtin = _runs(heuristic_agent(data_dir, dataset), episodes, data_dir)
    other = _runs(heuristic_agent(data_dir, dataset, prompts_file=reworded), episodes, data_dir)
    for ours, theirs in zip(builtin, other, strict=True):
        assert theirs.trajectory == ours.trajectory
        assert [s.action_label for s in theirs.steps] == [s.action_label for s in ours.steps]
        assert [s.raw_reply for s in theirs.steps] == [s.raw_reply for s in ours.steps]
    # The wording did change, and the text reader cannot read it: the parts drove the decisions.
    step = other[0].steps[1]
    assert "Choices at step 1:" in step.prompt["action_options"] or "(A)" in step.prompt["action_options"]
    user = "\n".join(v for k, v in step.prompt.items() if k != "task")
    assert "spot " in user and "Place " not in user
    assert not read_prompt([{"role": "system", "content": ""}, {"role": "user", "content": user}]).options


def test_the_heuristic_run_takes_prompts_through_its_spec(data_dir, reworded):
    from mapgpt_cli.agent.factory import build_agent
    from mapgpt_cli.config import AgentConfig, RunConfig

    config = RunConfig(agent=AgentConfig(agent="heuristic", prompts_file=reworded), data_dir=data_dir)
    agent = build_agent(config, data_dir=data_dir).agent
    assert isinstance(agent, HeuristicAgent)
    assert agent.template.name == "reworded" and agent.options.prompts_file == reworded
