"""Build the agent a run configuration names, through its registry spec: options, model handle, then the agent."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from mapgpt_cli.agent.agent_spec import BuildContext
from mapgpt_cli.agent.handle import AgentHandle
from mapgpt_cli.agent.registry import options_of, spec_of
from mapgpt_cli.config import RunConfig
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
    spec = spec_of(config.agent)
    options = options_of(config.agent)
    if not spec.needs_model:
        if batch is not None:
            raise ConfigError(f"--batch needs a model agent (--agent mapgpt --llm gpt-4o, ...), not {spec.name}")
        return AgentHandle(agent=spec.build(BuildContext(config, options, data_dir, None)))
    # Deferred for start-up time only: an agent without a model never loads httpx, sqlite or the model table.
    from mapgpt_cli.agent.llm_setup import connect_model, model_for

    model = model_for(config, batch=batch is not None)
    # Built before the client opens: a configuration error leaves nothing to close.
    agent = spec.build(BuildContext(config, options, data_dir, model))
    return connect_model(agent, model, config, batch=batch, pool=pool)


def text_captions_file(config: RunConfig) -> Path | None:
    """The captions file the agent will read its text observations from; None for graph-only agents, image runs, no file."""
    agent = config.agent
    spec = spec_of(agent)
    if spec.observations in ("graph", "images") or agent.captions_file is None:
        return None
    if spec.observations == "text":
        return agent.captions_file
    observations = agent.observations.value if agent.observations is not None else None
    if observations is None:  # the model's default, as MapGPTOptions.for_model resolves it
        from mapgpt_cli.agent.llm_setup import model_spec

        observations = model_spec(config).observations
    return agent.captions_file if observations == "text" else None
