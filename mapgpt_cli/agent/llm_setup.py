"""Wire the MapGPT agent to its backend: a Chat Completions client with cache and limits, or the heuristic."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from mapgpt_cli.agent.handle import AgentHandle
from mapgpt_cli.agent.mapgpt import MapGPTAgent, MapGPTConfig
from mapgpt_cli.config import BASELINE_LLMS, RunConfig
from mapgpt_cli.llm.connect import chat_client
from mapgpt_cli.llm.models import load_prices, resolve_model


def build_model_agent(config: RunConfig, *, data_dir: Path) -> AgentHandle:
    """MapGPT on the model `config.agent.llm` names, or on the no-model heuristic backend."""
    agent = config.agent
    if agent.llm == "heuristic":
        from mapgpt_cli.agent.heuristic import heuristic_agent  # its tables load only for this agent

        # The heuristic reads text and writes text; of the prompt flags it follows these.
        followed = ("map_mode", "planning", "stop_after", "output", "captions")
        overrides = {k: v for k, v in MapGPTConfig.overrides_from(agent).items() if k in followed}
        return AgentHandle(agent=heuristic_agent(data_dir, config.dataset.value, **overrides))

    prices = load_prices(config.client.prices_file) if config.client.prices_file else None
    spec = resolve_model(agent.llm, prices, agents=(*BASELINE_LLMS, "heuristic"))
    mapgpt = MapGPTConfig.for_model(spec, data_dir, dataset=config.dataset.value, **MapGPTConfig.overrides_from(agent))
    client, cache = chat_client(config.client, max_connections=config.max_concurrency)

    async def aclose() -> None:
        await client.aclose()
        if cache is not None:
            cache.close()

    return AgentHandle(
        agent=MapGPTAgent(mapgpt, client, spec), aclose=aclose, stats=lambda: {"llm": asdict(client.stats)}
    )
