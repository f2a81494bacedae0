"""NavGPT's perception from mapgpt's pipeline: NavGPT's own views first, the obs_summarizer step, the offline hooks."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli.agent.loop import run_episode
from mapgpt_cli.agent.navgpt.options import NavGPTOptions
from mapgpt_cli.agent.navgpt.perception import CaptionPerception
from mapgpt_cli.agent.navgpt.policy import build
from mapgpt_cli.agent.navgpt.template import load_template
from mapgpt_cli.config import RunConfig
from mapgpt_cli.data.captions import SceneCaption
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.paths import DEMO_DATA_DIR, DEMO_SPLIT
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.models import resolve_model
from mapgpt_cli.llm.types import ChatRequest, ChatResponse
from mapgpt_cli.sim.geometry import navgpt_view_index
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.testing.navgpt_responder import is_summary_prompt, navgpt_reply

T = load_template(None)
SCAN = "demo_house"


class Recording:
    """Answers like the loopback responder (10 prompt tokens a call); keeps every request."""

    def __init__(self) -> None:
        self.requests: list[ChatRequest] = []

    async def complete(self, request: ChatRequest) -> ChatResponse:
        self.requests.append(request)
        text = navgpt_reply(str(request.messages[0]["content"]))
        return ChatResponse(text, 10, 5, False, 0.0, 0, "text", {})


def _captions() -> dict[str, SceneCaption]:
    """Every demo viewpoint: NavGPT's three views of each direction, distinct per viewpoint."""
    captions = {}
    for vp in load_scan(DEMO_DATA_DIR, SCAN).viewpoints:
        for direction in range(8):
            for row, level in enumerate(("floor", "wall", "ceiling")):
                view = navgpt_view_index(direction, row)
                captions[f"{SCAN}_{vp}_{view}"] = SceneCaption(f"the {level} at {vp[:5]}/{direction}", ("lamp",))
    return captions


def test_navgpt_views_describe_a_direction_before_the_horizon_views() -> None:
    vp = load_scan(DEMO_DATA_DIR, SCAN).viewpoints[0]
    captions = {
        f"{SCAN}_{vp}_{navgpt_view_index(0, 0)}": SceneCaption("a rug", ("rug",)),
        f"{SCAN}_{vp}_{navgpt_view_index(0, 2)}": SceneCaption("a ceiling light", ("light",)),
        f"{SCAN}_{vp}_12": SceneCaption("a horizon view ahead"),  # heading 0: replaced by NavGPT's own views
        f"{SCAN}_{vp}_15": SceneCaption("a sofa to the right", ("sofa",)),  # heading 90: direction 2
    }
    percept = CaptionPerception(DEMO_DATA_DIR, SCAN, captions, "captions").percept(vp)
    assert percept.directions[0] == "a ceiling light a rug"  # up first, then down
    assert percept.directions[2] == "a sofa to the right"
    assert set(percept.objects[0]) == {"rug", "light"} and percept.objects[0]["rug"].heading_deg == 0.0
    assert percept.objects[2]["sofa"].heading_deg == 90.0
    assert percept.summary == "a horizon view ahead"  # no place caption, no summary: the heading-0 horizon view


def _run(options: NavGPTOptions, backend: Recording, episodes: int = 1, **kw: Any) -> list[Any]:
    agent = build(options, model="gpt-4", data_dir=DEMO_DATA_DIR, backend=backend, **kw)
    agent.captions = _captions()

    async def go() -> list[Any]:
        found = []
        for episode in load_episodes(DEMO_DATA_DIR, "r2r", DEMO_SPLIT)[:episodes]:
            found.append(await run_episode(agent, episode, load_scan(DEMO_DATA_DIR, episode.scan), max_steps=15))
        return found

    return asyncio.run(go())


def test_the_summaries_replace_the_captions_once_per_viewpoint_and_are_paid_for() -> None:
    backend = Recording()
    (run,) = _run(NavGPTOptions(), backend)
    texts = [str(r.messages[0]["content"]) for r in backend.requests]
    first_step = next(i for i, t in enumerate(texts) if not is_summary_prompt(t))
    assert first_step == 9  # the start's 8 directions and the viewpoint, before the first ReAct turn
    assert "the ceiling at" in texts[0] and "the floor at" in texts[0]  # one direction's three views
    assert T.prompts["summary_viewpoint"].split("{")[0] in texts[8]
    assert "'This direction shows the ceiling at " in texts[first_step]  # the summary, not the captions
    assert "the scene here is a  place seen as" not in texts[first_step]
    # Each walked viewpoint was summarised once: 9 requests per viewpoint, ReAct turns besides.
    steps = [t for t in texts if not is_summary_prompt(t)]
    assert len(texts) - len(steps) == 9 * len(set(run.viewpoints))
    # The step that needed the summaries counts their tokens: the start's, its turn, the viewpoint it walked to.
    assert run.steps[0].prompt_tokens == 10 * (9 + 1 + 9)


def test_each_episode_asks_its_own_summaries_so_its_requests_do_not_depend_on_the_others() -> None:
    """A fork replays a step's logged calls: an episode must ask the same whichever episodes ran before."""
    episodes = load_episodes(DEMO_DATA_DIR, "r2r", DEMO_SPLIT)[:3]
    backend = Recording()
    agent = build(NavGPTOptions(), model="gpt-4", data_dir=DEMO_DATA_DIR, backend=backend)
    agent.captions = _captions()
    sent_before_each = []
    for episode in episodes:
        sent_before_each.append(len(backend.requests))
        asyncio.run(run_episode(agent, episode, load_scan(DEMO_DATA_DIR, episode.scan), max_steps=15))
    after_two = [r.messages for r in backend.requests[sent_before_each[2] :]]
    alone_backend = Recording()
    solo = build(NavGPTOptions(), model="gpt-4", data_dir=DEMO_DATA_DIR, backend=alone_backend)
    solo.captions = _captions()
    run = asyncio.run(run_episode(solo, episodes[2], load_scan(DEMO_DATA_DIR, episodes[2].scan), max_steps=15))
    assert [r.messages for r in alone_backend.requests] == after_two
    # Within the episode each viewpoint is summarised once: 9 requests (8 directions and the place).
    summaries = [t for r in alone_backend.requests if is_summary_prompt(t := str(r.messages[0]["content"]))]
    assert len(summaries) == len(set(summaries)) == 9 * len(set(run.viewpoints))


def test_summarize_false_sends_the_captions_and_summary_llm_names_its_model() -> None:
    plain = Recording()
    _run(NavGPTOptions(summarize=False), plain)
    assert not any(is_summary_prompt(str(r.messages[0]["content"])) for r in plain.requests)
    assert "'the ceiling at " in str(plain.requests[0].messages[0]["content"])
    other = Recording()
    spec = resolve_model("openai:small-summarizer")
    (run,) = _run(NavGPTOptions(summary_llm="openai:small-summarizer"), other, summary_spec=spec)
    models = {r.model for r in other.requests if is_summary_prompt(str(r.messages[0]["content"]))}
    assert models == {"small-summarizer"} and {r.model for r in other.requests} == {"small-summarizer", "gpt-4"}
    with pytest.raises(ConfigError, match="summary_llm .* needs summarize=true"):
        NavGPTOptions(summarize=False, summary_llm="openai:x")


def _config(tmp_path: Path, **flags: Any) -> RunConfig:
    captions = tmp_path / "captions.json"
    captions.write_text(json.dumps({k: v.to_json() for k, v in _captions().items()}))
    values: dict[str, Any] = {
        "agent": "navgpt",
        "llm": "openai:gpt-4o",
        "split": DEMO_SPLIT,
        "captions_file": captions,
        "observations": "text",
        "limit": 3,
    }
    return RunConfig.from_flags({**values, **flags})


def test_the_dry_run_counts_the_summaries_and_the_turns(tmp_path: Path) -> None:
    from mapgpt_cli.runs.dry_run import estimate_run

    with_summaries = estimate_run(_config(tmp_path))
    without = estimate_run(_config(tmp_path, agent_options=("summarize=false",)))
    assert without.steps_per_episode.high == 10  # max_iterations caps the turns below --max-steps
    assert without.calls.expected == pytest.approx(without.steps_per_episode.expected * 3, rel=0.35)
    # A move at every turn: 9 summary requests per turn's new viewpoint, the start's included.
    assert with_summaries.calls.expected == pytest.approx(10 * without.calls.expected, rel=0.15)
    assert any("navgpt summaries" in note for note in with_summaries.notes)
    assert any("max_iterations=10" in note for note in without.notes)


def test_prompts_show_prints_the_first_react_turn(tmp_path: Path) -> None:
    from mapgpt_cli.runs.prompt_preview import preview_prompt

    preview = preview_prompt(_config(tmp_path))
    text = str(preview.request.messages[0]["content"])
    assert len(preview.request.messages) == 1 and preview.requests_before == 9
    assert text.endswith("Thought: I will start by following the instruction, ")
    assert "'This direction shows " not in text  # the preview's backend answers nothing: captions stay
    assert "Front Left, range (" in text and isinstance(preview.prompt, str) and preview.prompt == text


def test_an_unknown_summary_model_is_a_one_line_error(tmp_path: Path) -> None:
    from mapgpt_cli.runs.dry_run import estimate_run

    with pytest.raises(ConfigError, match="^navgpt summary_llm: unknown model 'nonsense'"):
        estimate_run(_config(tmp_path, agent_options=("summary_llm=nonsense",)))
