"""The model handle an agent that needs a model is built with: `await model.complete(request)`.

Behind `complete` is the run's client: the response cache, retries, rate limits and, with
`--batch`, the Batch API (or a sweep's shared client). The handle is connected after the agent is
built and before the first episode, so an agent's builder may keep it but not call it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:  # the model stack loads only when a model agent runs
    from mapgpt_cli.llm.models import ModelSpec
    from mapgpt_cli.llm.types import ChatRequest, ChatResponse


class ChatBackend(Protocol):
    """Anything that answers a Chat Completions request (the client, the Batch API backend, a test's fake)."""

    async def complete(self, request: ChatRequest) -> ChatResponse: ...


class Model:
    """The model `--llm` names: its table entry (`spec`), the name sent (`name`), and `complete` through the run's client."""

    def __init__(self, spec: ModelSpec, backend: ChatBackend | None = None) -> None:
        self.spec = spec  # prices, image support, default observations and output of this model
        self._backend = backend

    @property
    def name(self) -> str:
        """The `model` field sent to the server (a pinned snapshot for the aliases)."""
        return self.spec.model

    def connect(self, backend: ChatBackend) -> None:
        """Route `complete` to `backend` (done by the run once the agent is built)."""
        self._backend = backend

    async def complete(self, request: ChatRequest) -> ChatResponse:
        """The model's answer to `request`; an LLMError ends the episode (FatalLLMError the run)."""
        from mapgpt_cli.agent.call_replay import active_replay, reserve_call

        noted = reserve_call()
        replay = active_replay()  # a fork's steps before --at: answered from the parent's log, nothing sent
        if replay is not None:
            response = replay.answer(request)
        else:
            if self._backend is None:
                raise RuntimeError("the model is connected when the run starts, not while the agent is built")
            response = await self._backend.complete(request)
        noted(request, response)
        return response

    def cost_usd(self, response: ChatResponse) -> float:
        """What `response` cost at this model's price (0 for a cached reply)."""
        from mapgpt_cli.llm.cost import response_cost_usd

        return response_cost_usd(self.spec, response)

    def usage(self, response: ChatResponse) -> dict[str, Any]:
        """The StepRecord fields of one reply: tokens, cost, latency, cache hit and retries."""
        return reply_usage(self.spec, response)


def reply_usage(spec: ModelSpec | None, response: ChatResponse) -> dict[str, Any]:
    """The StepRecord fields of one reply at `spec`'s price (cost 0 without a spec)."""
    from mapgpt_cli.llm.cost import response_cost_usd

    return {
        "prompt_tokens": response.prompt_tokens,
        "completion_tokens": response.completion_tokens,
        "cached_prompt_tokens": response.cached_prompt_tokens,
        "reasoning_tokens": response.reasoning_tokens,
        "cost_usd": response_cost_usd(spec, response) if spec is not None else 0.0,
        "latency_s": response.latency_s,
        "cache_hit": response.cache_hit,
        "retries": response.retries,
    }
