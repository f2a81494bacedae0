"""NavGPT's AgentSpec: what `mapgpt run --agent navgpt --llm MODEL` builds (pyproject.toml names it)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from mapgpt_cli.agent.agent_spec import AgentSpec, BuildContext, OfflineBuild, OfflineContext
from mapgpt_cli.agent.base import Agent
from mapgpt_cli.agent.navgpt.options import NavGPTOptions
from mapgpt_cli.errors import ConfigError

if TYPE_CHECKING:
    from mapgpt_cli.llm.models import ModelSpec


def summary_model(ctx: BuildContext[NavGPTOptions] | OfflineContext[NavGPTOptions]) -> ModelSpec | None:
    """The table entry of `summary_llm` (with the run's --prices), or None for the run's own model."""
    if ctx.options.summary_llm is None:
        return None
    from mapgpt_cli.llm.models import load_prices, resolve_model

    prices = load_prices(ctx.config.client.prices_file) if ctx.config.client.prices_file else None
    try:
        return resolve_model(ctx.options.summary_llm, prices)
    except ConfigError as exc:  # the model table's message names --llm; this name came from the option
        raise ConfigError(f"navgpt summary_llm: {exc}".replace("unknown --llm ", "unknown model ")) from None


def _checked_objects(ctx: BuildContext[NavGPTOptions] | OfflineContext[NavGPTOptions]) -> str:
    """The object source, once the run's flags are known to suit NavGPT; a one-line error otherwise."""
    agent = ctx.config.agent
    if agent.observations is not None and agent.observations.value != "text":
        raise ConfigError("--agent navgpt reads text descriptions; use --observations text (or leave it out)")
    objects = agent.objects.value if agent.objects is not None else "annotations"
    if objects == "captions" and agent.captions_file is None:
        raise ConfigError(
            "--agent navgpt with --objects captions needs --captions FILE (scene and objects per view); "
            "or use --objects annotations"
        )
    return objects


def build_navgpt(ctx: BuildContext[NavGPTOptions]) -> Agent:
    """NavGPT on the run's model, reading the run's captions file and object source."""
    from mapgpt_cli.agent.navgpt.policy import build

    assert ctx.model is not None  # needs_model: the run always hands one
    agent = ctx.config.agent
    return build(
        ctx.options,
        summary_spec=summary_model(ctx),
        model=ctx.model.name,
        data_dir=ctx.data_dir,
        backend=ctx.model,
        model_spec=ctx.model.spec,
        captions=agent.captions_file,
        objects=_checked_objects(ctx),
        prompts_file=agent.prompts_file,
        max_tokens=agent.max_tokens,
    )


def offline_navgpt(ctx: OfflineContext[NavGPTOptions]) -> OfflineBuild:
    """NavGPT on a local backend: the dry run's walks (agent/navgpt/dry_run.py) and `prompts show`."""
    from mapgpt_cli.agent.navgpt.navgpt_dry_run import DryNavGPT, dry_notes, dry_reply
    from mapgpt_cli.agent.navgpt.policy import build

    agent = ctx.config.agent
    built = build(
        ctx.options,
        summary_spec=summary_model(ctx),
        model=ctx.model.model,
        data_dir=ctx.data_dir,
        backend=ctx.backend,
        model_spec=ctx.model,
        captions=agent.captions_file,
        objects=_checked_objects(ctx),
        prompts_file=agent.prompts_file,
        max_tokens=agent.max_tokens,
    )
    return OfflineBuild(
        DryNavGPT(built),
        stop_after=0,  # 'Final Answer' may come at the first turn
        image_root=ctx.data_dir,  # NavGPT reads no image
        notes=dry_notes(built),
        dry_reply=dry_reply,
        step_limit=ctx.options.max_iterations,
    )


NAVGPT: AgentSpec[NavGPTOptions] = AgentSpec(
    name="navgpt",
    description="NavGPT (Zhou et al., AAAI 2024): ReAct reasoning over text descriptions of 8 directions",
    build=build_navgpt,
    options=NavGPTOptions,
    needs_model=True,
    observations="text",
    data=("connectivity", "captions", "objects"),
    run_flags=("observations", "captions_file", "objects", "prompts_file", "max_tokens"),
    offline=offline_navgpt,
    captions_cover="directions",
)
