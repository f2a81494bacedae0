"""MapGPT's grounding request (--grounding) against the loopback server, on real REVERIE val_unseen episodes."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from mapgpt_cli.agent.grounding_prompt import GROUNDING_TASK, best_view, grounding_options, grounding_prompt
from mapgpt_cli.agent.observations import ImageRef
from mapgpt_cli.config import AgentConfig, ClientConfig, Dataset, RunConfig
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.objects import visible_objects
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.runs.export import export_run
from mapgpt_cli.runs.scoring import ScoreOptions, score_path
from mapgpt_cli.testing import ScriptedChatServer
from mapgpt_cli.testing.responders import stop_and_ground_responder

LIMIT = 8
_TASK_START = GROUNDING_TASK[:40]


def _is_grounding(body: dict) -> bool:
    return str(body["messages"][0]["content"]).startswith(_TASK_START)


def _run(tmp_path: Path, data_dir: Path, name: str, responder, *, grounding: bool, output: str = "text"):
    with ScriptedChatServer(responder) as server:
        agent = AgentConfig(agent="mapgpt", llm="gpt-4o", observations="text", output=output, grounding=grounding)  # type: ignore[arg-type]
        config = RunConfig(
            dataset=Dataset.REVERIE,
            split="val_unseen",
            limit=LIMIT,
            data_dir=data_dir,
            out=tmp_path / name,
            agent=agent,
            client=ClientConfig(base_url=server.base_url, cache_dir=tmp_path / f"cache-{name}"),
        )
        result = execute_run(config)
        bodies = [r.body for r in server.requests if r.body is not None]
    return result, bodies


def test_mapgpt_grounds_every_stop_and_leaves_navigation_requests_as_they_were(tmp_path: Path, data_dir: Path) -> None:
    grounded, asked = _run(tmp_path, data_dir, "grounded", stop_and_ground_responder, grounding=True)
    plain, plain_asked = _run(tmp_path, data_dir, "plain", stop_and_ground_responder, grounding=False)
    lines = grounded.run.episodes
    stopped = [line for line in lines if any(s["action"] == "stop" for s in line["steps"])]
    assert len(stopped) == LIMIT
    named = 0
    for line in stopped:
        ground = line["steps"][-1]
        assert ground["action"] == "ground" and "pred_obj_id" in line
        visible = {o.obj_id for o in visible_objects(data_dir, line["scan"], line["trajectory"][-1][0])}
        if visible:  # a request was sent: the reply names one of the options shown
            named += 1
            assert str(line["pred_obj_id"]) in visible and ground["parse_status"] == "ok"
            assert ground["prompt_tokens"] > 0 and ground["cost_usd"] > 0 and ground["cache_hit"] is False
        else:
            assert line["pred_obj_id"] is None and ground["prompt_tokens"] is None
    assert named >= LIMIT // 2
    grounding_requests = [b for b in asked if _is_grounding(b)]
    assert len(grounding_requests) == named
    # Without --grounding the navigation requests are byte for byte the ones a grounding run sends.
    navigation = Counter(json.dumps(b, sort_keys=True) for b in asked if not _is_grounding(b))
    assert navigation == Counter(json.dumps(b, sort_keys=True) for b in plain_asked)
    assert not any(_is_grounding(b) for b in plain_asked) and "pred_obj_id" not in plain.run.episodes[0]

    summary = score_path(grounded.run_dir).summary
    assert "rgs" in summary and "rgs" not in score_path(plain.run_dir).summary
    out = export_run(grounded.run_dir, tmp_path / "submission.json", data_dir=data_dir)
    entries = {e["instr_id"]: e["predObjId"] for e in json.loads(out.path.read_text())}
    assert entries == {line["instr_id"]: line["pred_obj_id"] for line in lines}
    options = ScoreOptions(dataset="reverie", split="val_unseen", data_dir=data_dir, allow_partial=True)
    assert score_path(out.path, options).summary == pytest.approx(summary)


def _vague(request: dict) -> str:
    if _is_grounding(request):
        return "Thought: I cannot tell which object is meant.\nAction: none of them"
    return stop_and_ground_responder(request)


def test_a_reply_naming_no_object_grounds_nothing(tmp_path: Path, data_dir: Path) -> None:
    result, asked = _run(tmp_path, data_dir, "vague", _vague, grounding=True)
    asked_ground = [b for b in asked if _is_grounding(b)]
    assert asked_ground
    for line in result.run.episodes:
        ground = line["steps"][-1]
        assert line["pred_obj_id"] is None and ground["extra"]["pred_obj_id"] is None
        if ground["raw_reply"] is not None:
            assert ground["parse_status"].startswith("fallback") and line["status"] == "parse_fallback"


def test_the_json_reply_format_is_asked_and_read(tmp_path: Path, data_dir: Path) -> None:
    result, asked = _run(tmp_path, data_dir, "json", stop_and_ground_responder, grounding=True, output="json")
    ground = next(b for b in asked if _is_grounding(b))
    assert ground["response_format"]["type"] == "json_schema"
    assert any(line["pred_obj_id"] is not None for line in result.run.episodes)


def test_the_prompt_shows_each_object_with_its_direction_and_best_view(data_dir: Path) -> None:
    episode = load_episodes(data_dir, "reverie", "val_unseen")[0]
    objects = visible_objects(data_dir, episode.scan, episode.gt_path[-1])
    assert objects
    options = grounding_options(objects, 0.0)
    loaded: list[Path] = []

    def loader(index: int, path: Path) -> ImageRef:
        loaded.append(path)
        return ImageRef(index, path, "", f"data:image/jpeg;base64,{index}")

    prompt = grounding_prompt(
        episode.instruction, options, output="text", images=(Path("/img"), episode.scan, "vp"), image_loader=loader
    )
    text = prompt.messages[1]["content"][-1]["text"]
    assert text.startswith(f"Instruction: {episode.instruction}\nCandidate objects:\nA. ")
    assert all(f"{o.option.label}. {o.option.direction} {o.obj.name}" in text for o in options)
    assert loaded == [Path("/img") / episode.scan / "vp" / f"{best_view(o.obj)}.jpg" for o in options]
    assert "image of the view" in prompt.messages[0]["content"]
    text_only = grounding_prompt(episode.instruction, options, output="text")
    assert isinstance(text_only.messages[1]["content"], str) and "image" not in text_only.messages[0]["content"]
