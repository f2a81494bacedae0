"""`mapgpt prompts show` as a function: the request the run's agent would send at step 0 of one episode.

Nothing is sent: the run's agent (its spec's offline hook) builds its first prompt against a
local backend that keeps the requests; the one shown is the step's last (for NavGPT the ReAct
turn, after the summaries and the plan that step asks first). Without `--images` the images are named, not read (as the dry run counts them).
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from pathlib import Path

from mapgpt_cli.agent.agent_spec import OfflinePrompt
from mapgpt_cli.agent.observations import load_image
from mapgpt_cli.agent.offline import offline_agent, offline_model
from mapgpt_cli.config import RunConfig
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.data.paths import resolve_data_dir
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.params import RequestShape
from mapgpt_cli.llm.types import ChatRequest, ChatResponse
from mapgpt_cli.runs.episode_source import resolve_episodes_file, select_run_episodes
from mapgpt_cli.runs.walks import dry_image
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import Simulator


@dataclass(frozen=True)
class PromptPreview:
    """One episode's first request: what the agent asks, and the prompt it was built from."""

    episode: Episode
    request: ChatRequest
    prompt: OfflinePrompt | str  # MapGPT's Prompt (its options), or a text-prompt agent's whole prompt
    images_read: bool  # False: image parts name their files instead of holding them
    image_root: Path  # the folder image paths start with
    response_format_sent: str  # what the run's first request asks for: the model's starting rung (llm/params.py)
    parameters_sent: dict[str, object]  # temperature and the completion-token field, as the first request sends them
    requests_before: int = 0  # what the step asked before it (NavGPT: summaries, the planner)


class _Keeper:
    """A chat backend that keeps the requests and answers nothing useful (the step is never taken)."""

    def __init__(self) -> None:
        self.requests: list[ChatRequest] = []

    @property
    def request(self) -> ChatRequest | None:
        return self.requests[-1] if self.requests else None

    async def complete(self, request: ChatRequest) -> ChatResponse:
        self.requests.append(request)
        return ChatResponse("", None, None, False, 0.0, 0, request.response_format, {})


def preview_prompt(config: RunConfig) -> PromptPreview:
    """The step-0 request of the first episode `config` selects, for its model and prompt settings."""
    spec = offline_model(config, purpose="`prompts show` shows the prompts of")
    config = resolve_episodes_file(config)
    data_dir = resolve_data_dir(config.data_dir, split=config.split)
    episodes, _ = select_run_episodes(config, data_dir)
    if not episodes:
        raise ConfigError("the selection holds no episode")
    episode = episodes[0]
    read_images = config.agent.images_dir is not None
    keeper = _Keeper()
    loader = load_image if read_images else dry_image
    built = offline_agent(config, spec, data_dir, keeper, loader, read_images=read_images)
    scan = load_scan(data_dir, episode.scan)
    policy = built.agent.start_episode(episode, scan)
    asyncio.run(policy.decide(Simulator(scan, episode.start_viewpoint, episode.start_heading_rad), 0))
    assert keeper.request is not None and policy.last_prompt is not None
    shape = RequestShape.starting_at(spec.first_response_format, reasoning_model=spec.reasoning)
    level = shape.level_for(keeper.request)
    body = shape.body(keeper.request, level)
    sent = {k: v for k, v in body.items() if k in ("temperature", "max_tokens", "max_completion_tokens")}
    return PromptPreview(
        episode=episode,
        request=keeper.request,
        prompt=policy.last_prompt,
        images_read=read_images,
        image_root=built.image_root,
        response_format_sent=level,
        parameters_sent=sent,
        requests_before=len(keeper.requests) - 1,
    )
