"""Every model call of a step, logged and replayed at the model handle, so any agent can be forked.

The episode loop opens a `CallJournal` around each `policy.decide`: `Model.complete` notes each
request's fingerprint and reply in it, and the loop logs them as the step's `model_calls`. A fork
(runs/fork.py) opens a `StepReplay` instead for the steps it takes from the parent run: the
handle then answers from the parent's log, sends nothing, and refuses a request the log did not
answer. Both live in context variables, so each episode task (K in flight) has its own.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from mapgpt_cli.errors import ConfigError

if TYPE_CHECKING:
    from mapgpt_cli.llm.types import ChatRequest, ChatResponse


class ReplayMismatch(ConfigError):
    """A forked agent asked, before the fork step, something the parent run's log does not answer."""


def request_sha256(request: ChatRequest) -> str:
    """The fingerprint of what a request asks: its messages and reply format, not the model or sampling.

    So the same agent state asked of another model or server has the same fingerprint.
    """
    payload = {"messages": list(request.messages), "format": request.response_format, "schema": request.json_schema}
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass
class CallJournal:
    """The model calls of one step in the order they were made: (request fingerprint, reply text, temperature).

    A call takes its place when it is made and is filled in when answered: calls a step makes
    concurrently (NavGPT's summaries) are answered in any order, and a fork replays them in the
    order they are made.
    """

    _slots: list[dict[str, Any] | None] = field(default_factory=list)

    @property
    def calls(self) -> list[dict[str, Any]]:
        """The answered calls (a call that failed leaves no entry)."""
        return [call for call in self._slots if call is not None]

    def reserve(self) -> int:
        """The place of a call being made now."""
        self._slots.append(None)
        return len(self._slots) - 1

    def fill(self, slot: int, request: ChatRequest, response: ChatResponse) -> None:
        call: dict[str, Any] = {"request_sha256": request_sha256(request), "reply": response.text}
        if request.temperature:  # only when sampled, so greedy lines stay short
            call["temperature"] = request.temperature
        self._slots[slot] = call


@dataclass
class StepReplay:
    """The parent's calls of one step, answered in order; `check` says whether fingerprints must match.

    `check` is False when the fork changed a flag that shapes prompts: the requests then differ by
    design, and the loop checks instead that the parent's replies lead the agent where they led the parent.
    """

    where: str  # "episode X step N", for the error
    calls: Sequence[dict[str, Any]]
    check: bool = True
    used: int = 0

    def answer(self, request: ChatRequest) -> ChatResponse:
        """The logged reply to the next call; ReplayMismatch when there is none or the request differs."""
        from mapgpt_cli.llm.types import ChatResponse

        if self.used >= len(self.calls):
            raise ReplayMismatch(
                f"fork: {self.where} made more model calls than the parent run's log holds ({len(self.calls)}); "
                "the agent does not repeat its parent's steps (another agent or agent version?)"
            )
        call = self.calls[self.used]
        self.used += 1
        if self.check and call.get("request_sha256") != request_sha256(request):
            raise ReplayMismatch(
                f"fork: {self.where} asks the model something the parent run did not (call {self.used}); "
                "the agent does not rebuild its parent's state: same agent, data and prompt flags are needed before --at"
            )
        return ChatResponse(
            text=str(call.get("reply", "")),
            prompt_tokens=0,
            completion_tokens=0,
            cache_hit=True,  # answered without a request, like a cache hit: costs nothing
            latency_s=0.0,
            retries=0,
            response_format_used=request.response_format,
            raw={"replayed": True},
        )


_JOURNAL: ContextVar[CallJournal | None] = ContextVar("mapgpt_call_journal", default=None)
_REPLAY: ContextVar[StepReplay | None] = ContextVar("mapgpt_step_replay", default=None)


@contextmanager
def journal_calls() -> Iterator[CallJournal]:
    """Note every model call made inside the block (one step's decide)."""
    journal = CallJournal()
    token = _JOURNAL.set(journal)
    try:
        yield journal
    finally:
        _JOURNAL.reset(token)


@contextmanager
def replaying(replay: StepReplay) -> Iterator[StepReplay]:
    """Answer every model call made inside the block from `replay`, sending nothing."""
    token = _REPLAY.set(replay)
    try:
        yield replay
    finally:
        _REPLAY.reset(token)


def active_replay() -> StepReplay | None:
    """The replay answering this task's calls now, if any."""
    return _REPLAY.get()


def reserve_call() -> Callable[[ChatRequest, ChatResponse], None]:
    """A call's place in this task's journal, taken as the call is made; the function records its answer."""
    journal = _JOURNAL.get()
    if journal is None:
        return lambda request, response: None
    slot = journal.reserve()
    return lambda request, response: journal.fill(slot, request, response)
