"""Wire the MapGPT agent to its backend: a Chat Completions client with cache and limits, or the heuristic."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from mapgpt_cli.agent.handle import AgentHandle
from mapgpt_cli.agent.mapgpt import MapGPTAgent, MapGPTConfig
from mapgpt_cli.config import BASELINE_LLMS, RunConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.batching import BatchSettings, LockstepBackend
from mapgpt_cli.llm.client import resolve_api_key
from mapgpt_cli.llm.connect import chat_client
from mapgpt_cli.llm.models import batch_priced, load_prices, resolve_model
from mapgpt_cli.llm.pool import ClientPool


def build_model_agent(
    config: RunConfig, *, data_dir: Path, batch: BatchSettings | None = None, pool: ClientPool | None = None
) -> AgentHandle:
    """MapGPT on the model `config.agent.llm` names (through the Batch API with `batch`), or on the heuristic.

    With `pool`, the agent talks to the pool's shared client for its server and model, which the pool closes.
    """
    agent = config.agent
    if agent.llm == "heuristic":
        if agent.prompts_file is not None:
            # It reads the prompt's text back, and knows only mapgpt's own wording.
            raise ConfigError("--prompts applies to model agents; --llm heuristic reads mapgpt's own wording only")
        from mapgpt_cli.agent.heuristic import heuristic_agent  # its tables load only for this agent

        # The heuristic reads text and writes text; of the prompt flags it follows these.
        followed = ("map_mode", "planning", "stop_after", "output", "captions", "objects")
        overrides = {k: v for k, v in MapGPTConfig.overrides_from(agent).items() if k in followed}
        return AgentHandle(agent=heuristic_agent(data_dir, config.dataset.value, **overrides))

    prices = load_prices(config.client.prices_file) if config.client.prices_file else None
    spec = resolve_model(agent.llm, prices, agents=(*BASELINE_LLMS, "heuristic"))
    mapgpt = MapGPTConfig.for_model(spec, data_dir, dataset=config.dataset.value, **MapGPTConfig.overrides_from(agent))
    if pool is not None:
        pooled = pool.get(config.client, spec)
        return AgentHandle(
            agent=MapGPTAgent(mapgpt, pooled.backend, spec),
            # Shared by every run of the pool: its counters are the whole process's.
            stats=lambda: {"llm": asdict(pooled.client.stats), "llm_shared": True},
            model=spec.model,
            request_shape=pooled.client.shape.to_json,
            pending=pooled.client.pending,
        )
    client, cache = chat_client(config.client, max_connections=config.max_concurrency, spec=spec)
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

    if lockstep is not None:
        # Costs at the Batch API rate; the direct client only serves the response cache.
        return AgentHandle(
            agent=MapGPTAgent(mapgpt, lockstep, batch_priced(spec)),
            aclose=aclose,
            stats=lambda: {"llm": asdict(client.stats), "batch": lockstep.stats_dict()},
            tracker=lockstep,
            model=spec.model,
            request_shape=client.shape.to_json,
            rate_limiter=client.rate_limiter,
        )
    return AgentHandle(
        agent=MapGPTAgent(mapgpt, client, spec),
        aclose=aclose,
        stats=lambda: {"llm": asdict(client.stats)},
        model=spec.model,
        request_shape=client.shape.to_json,
        pending=client.pending,
        rate_limiter=client.rate_limiter,
    )
