"""Build the agent a `--llm` name asks for: a calibration baseline, the heuristic, or MapGPT on a model."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from mapgpt_cli.agent.baselines import BASELINES, RandomAgent
from mapgpt_cli.agent.handle import AgentHandle
from mapgpt_cli.config import BASELINE_LLMS, RunConfig
from mapgpt_cli.errors import ConfigError

if TYPE_CHECKING:
    from mapgpt_cli.llm.batching import BatchSettings
    from mapgpt_cli.llm.pool import ClientPool


def build_agent(
    config: RunConfig, *, data_dir: Path, batch: BatchSettings | None = None, pool: ClientPool | None = None
) -> AgentHandle:
    """The agent `config.agent` describes, ready for the episode loop (its model calls batched with `batch`).

    `pool`: the clients a sweep's runs share (one per server and model); without it the agent has its own.
    """
    agent = config.agent
    if batch is not None and (agent.is_baseline or agent.llm == "heuristic"):
        raise ConfigError(f"--batch needs a model agent (--llm gpt-4o, openai:<model>, ...), not {agent.llm}")
    if agent.llm == "random":
        return AgentHandle(agent=RandomAgent(seed=agent.seed))
    if agent.is_baseline:
        return AgentHandle(agent=BASELINES[agent.llm]())
    # Deferred for start-up time only: a baseline run never loads httpx, sqlite or the prompt stack.
    from mapgpt_cli.agent.llm_setup import build_model_agent

    return build_model_agent(config, data_dir=data_dir, batch=batch, pool=pool)


def text_captions_file(config: RunConfig) -> Path | None:
    """The captions file the agent will read its text observations from; None for baselines, image runs, no file."""
    agent = config.agent
    if agent.is_baseline or agent.captions_file is None:
        return None
    if agent.llm == "heuristic":
        return agent.captions_file  # it reads text observations only
    observations = agent.observations.value if agent.observations is not None else None
    if observations is None:  # the model's default, as MapGPTConfig.for_model resolves it
        from mapgpt_cli.llm.models import resolve_model

        observations = resolve_model(agent.llm, agents=(*BASELINE_LLMS, "heuristic")).observations
    return agent.captions_file if observations == "text" else None
