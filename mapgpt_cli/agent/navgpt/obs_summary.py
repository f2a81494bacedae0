"""NavGPT's obs_summarizer step, asked of a model while the run goes instead of read from precomputed files.

The official pipeline (nav_src/scripts/obs_summarizer.py) runs once over every viewpoint before
navigation: each direction's three view captions become one sentence ("list" mode) and the whole
viewpoint one more ("single" mode), and the agent reads the results from files. Here a viewpoint
is summarised the first time an episode stands on it or walks to it: one request per captioned
direction, then one for the viewpoint unless the captions file has a place caption for it. Each
text is asked once per run (shared by the run's episodes, in-flight requests joined), through the
run's client: response cache, retries, rate limits, cost on the step that first needed it.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from mapgpt_cli.agent.navgpt.observation import DIRECTION_COUNT, DIRECTIONS
from mapgpt_cli.agent.navgpt.perception import CaptionPerception
from mapgpt_cli.agent.navgpt.template import NavGPTTemplate
from mapgpt_cli.llm.models import ModelSpec
from mapgpt_cli.llm.types import ChatResponse

Ask = Callable[[str], Awaitable[ChatResponse]]
# Called with each response the summariser received for the step that needed it (usage, cost).
Account = Callable[[ChatResponse, ModelSpec | None], None]


@dataclass(frozen=True)
class SummaryModel:
    """Who summarises: the model name sent and its table entry (prices), and how to ask it."""

    name: str
    spec: ModelSpec | None
    ask: Ask


def direction_description(scenes: list[str]) -> str:
    """A direction's captions, one per line, as the summary prompt lists them."""
    return "\n".join(scene.strip() for scene in scenes if scene.strip())


def viewpoint_description(directions: tuple[str, ...]) -> str:
    """The 8 directions' texts, labelled by absolute direction (0 = heading 0), as the viewpoint prompt lists them."""
    return "\n".join(f"{DIRECTIONS[i]} of heading 0: {text}" for i, text in enumerate(directions) if text.strip())


def clean_summary(text: str) -> str:
    """The reply as one line: whitespace collapsed; an empty reply stays empty (the caller falls back)."""
    return " ".join(text.split())


class ObsSummarizer:
    """One episode's summaries per (scan, viewpoint, direction), each asked of the model once."""

    def __init__(self, model: SummaryModel, template: NavGPTTemplate) -> None:
        self.model, self.template = model, template
        self._texts: dict[tuple[str, str, int], str] = {}
        self._pending: dict[tuple[str, str, int], asyncio.Future[str]] = {}
        self.requests = 0  # requests sent (each text once)

    async def _text(self, key: tuple[str, str, int], prompt: str, account: Account) -> str:
        done = self._texts.get(key)
        if done is not None:
            return done
        pending = self._pending.get(key)
        if pending is not None:  # another request of this viewpoint asked for it first: wait for that answer
            return await asyncio.shield(pending)
        future: asyncio.Future[str] = asyncio.get_running_loop().create_future()
        self._pending[key] = future
        try:
            response = await self.model.ask(prompt)
        except BaseException as exc:
            future.set_exception(exc)
            future.exception()  # retrieved here, so a future nobody else awaits logs nothing
            raise
        finally:
            self._pending.pop(key, None)
        self.requests += 1
        account(response, self.model.spec)
        text = clean_summary(response.text)
        self._texts[key] = text
        future.set_result(text)
        return text

    async def prepare(self, perception: CaptionPerception, viewpoint: str, account: Account) -> None:
        """Summarise the viewpoint's captioned directions (and the viewpoint) into `perception`, once."""
        if perception.has_summaries(viewpoint):
            return
        scan = perception.scan
        described = {d: perception.direction_views(viewpoint, d) for d in range(DIRECTION_COUNT)}
        prompts = {
            d: self.template.prompt("summary_direction", description=direction_description([c.scene for _, c in views]))
            for d, views in described.items()
            if views
        }
        # The directions of one viewpoint are independent requests: sent together, as the official script does.
        texts = await asyncio.gather(*(self._text((scan, viewpoint, d), p, account) for d, p in prompts.items()))
        by_direction: list[str | None] = [None] * DIRECTION_COUNT
        for d, text in zip(prompts, texts, strict=True):
            by_direction[d] = text or None
        summary: str | None = None
        if prompts and perception.place_caption(viewpoint) is None:
            perception.set_summaries(viewpoint, tuple(by_direction), None)
            current = perception.percept(viewpoint).directions
            prompt = self.template.prompt("summary_viewpoint", description=viewpoint_description(current))
            summary = await self._text((scan, viewpoint, -1), prompt, account) or None
        perception.set_summaries(viewpoint, tuple(by_direction), summary)
