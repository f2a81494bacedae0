"""Connect an agent's model handle to the run's client: cache, limits and retries, the Batch API, or a sweep's pool."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from mapgpt_cli.agent.base import Agent
from mapgpt_cli.agent.handle import AgentHandle
from mapgpt_cli.agent.model import Model
from mapgpt_cli.config import RunConfig
from mapgpt_cli.llm.batching import BatchSettings, LockstepBackend
from mapgpt_cli.llm.client import resolve_api_key
from mapgpt_cli.llm.connect import chat_client
from mapgpt_cli.llm.models import ModelSpec, batch_priced, load_prices, resolve_model
from mapgpt_cli.llm.pool import ClientPool
from mapgpt_cli.plugins import legacy_agent_names


def model_for(config: RunConfig, *, batch: bool = False) -> Model:
    """The (not yet connected) handle of the model `--llm` names, priced at the Batch API rate with `batch`."""
    spec = model_spec(config)
    return Model(batch_priced(spec) if batch else spec)


def model_spec(config: RunConfig) -> ModelSpec:
    """The model table's entry for `--llm` (with `--prices`); a one-line error naming the agents for an unknown name."""
    prices = load_prices(config.client.prices_file) if config.client.prices_file else None
    # The agents an old-style --llm still names are listed beside the model aliases.
    return resolve_model(config.agent.llm, prices, agents=legacy_agent_names())


def connect_model(
    agent: Agent, model: Model, config: RunConfig, *, batch: BatchSettings | None = None, pool: ClientPool | None = None
) -> AgentHandle:
    """Connect `model` to the run's client and hand back `agent` with what releases the client and counts its calls.

    With `pool`, the agent talks to the pool's shared client for its server and model, which the pool closes.
    """
    if pool is not None:
        pooled = pool.get(config.client, model.spec)
        model.connect(pooled.backend)
        return AgentHandle(
            agent=agent,
            # Shared by every run of the pool: its counters are the whole process's.
            stats=lambda: {"llm": asdict(pooled.client.stats), "llm_shared": True},
            model=model.name,
            request_shape=pooled.client.shape.to_json,
            pending=pooled.client.pending,
        )
    client, cache = chat_client(config.client, max_connections=config.max_concurrency, spec=model.spec)
    lockstep = None
    if batch is not None:
        api_key = resolve_api_key(config.client.api_key_env, base_url=client.base_url)
        lockstep = LockstepBackend.over(client, api_key, batch)

    async def aclose() -> None:
        if lockstep is not None:
            await lockstep.aclose()
        await client.aclose()
        if cache is not None:
            cache.close()

    common: dict[str, Any] = {
        "agent": agent,
        "aclose": aclose,
        "model": model.name,
        "request_shape": client.shape.to_json,
    }
    if lockstep is not None:
        # Costs at the Batch API rate; the direct client only serves the response cache.
        model.connect(lockstep)
        return AgentHandle(
            **common,
            stats=lambda: {"llm": asdict(client.stats), "batch": lockstep.stats_dict()},
            tracker=lockstep,
            rate_limiter=client.rate_limiter,
        )
    model.connect(client)
    return AgentHandle(
        **common, stats=lambda: {"llm": asdict(client.stats)}, pending=client.pending, rate_limiter=client.rate_limiter
    )
