"""The run's agent built offline on a local backend, through its spec's hook: for the dry run and `prompts show`."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from mapgpt_cli.agent.agent_spec import OfflineBuild, OfflineContext
from mapgpt_cli.agent.llm_setup import model_spec
from mapgpt_cli.agent.model import ChatBackend
from mapgpt_cli.agent.observations import ImageRef
from mapgpt_cli.agent.registry import options_of, spec_of
from mapgpt_cli.config import RunConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.models import ModelSpec


def offline_model(config: RunConfig, *, purpose: str) -> ModelSpec:
    """The run's model, once its agent is known to have an offline hook; a one-line error otherwise.

    `purpose` names the command in that error ("--dry-run estimates", "`prompts show` shows").
    """
    spec = spec_of(config.agent)
    if not spec.needs_model:
        raise ConfigError(f"{purpose} model runs; --agent {spec.name} calls no model and costs nothing")
    if spec.offline is None:
        raise ConfigError(f"{purpose} agents that build their prompts offline; --agent {spec.name} does not")
    return model_spec(config)


def offline_agent(
    config: RunConfig,
    model: ModelSpec,
    data_dir: Path,
    backend: ChatBackend,
    image_loader: Callable[[int, Path], ImageRef],
    *,
    read_images: bool,
) -> OfflineBuild:
    """The agent of `config` (checked by offline_model) on `model`, answering to `backend`."""
    spec = spec_of(config.agent)
    assert spec.offline is not None
    context = OfflineContext(config, options_of(config.agent), data_dir, model, backend, image_loader, read_images)
    return spec.offline(context)
