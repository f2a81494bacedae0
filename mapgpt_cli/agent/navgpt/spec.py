"""NavGPT's AgentSpec: what `mapgpt run --agent navgpt --llm MODEL` builds (pyproject.toml names it)."""

from __future__ import annotations

from mapgpt_cli.agent.agent_spec import AgentSpec, BuildContext
from mapgpt_cli.agent.base import Agent
from mapgpt_cli.agent.navgpt.options import NavGPTOptions
from mapgpt_cli.errors import ConfigError


def build_navgpt(ctx: BuildContext[NavGPTOptions]) -> Agent:
    """NavGPT on the run's model, reading the run's captions file and object source."""
    from mapgpt_cli.agent.navgpt.policy import build

    assert ctx.model is not None  # needs_model: the run always hands one
    agent = ctx.config.agent
    if agent.observations is not None and agent.observations.value != "text":
        raise ConfigError("--agent navgpt reads text descriptions; use --observations text (or leave it out)")
    objects = agent.objects.value if agent.objects is not None else "annotations"
    if objects == "captions" and agent.captions_file is None:
        raise ConfigError(
            "--agent navgpt with --objects captions needs --captions FILE (scene and objects per view); "
            "or use --objects annotations"
        )
    return build(
        ctx.options,
        model=ctx.model.name,
        data_dir=ctx.data_dir,
        backend=ctx.model,
        model_spec=ctx.model.spec,
        captions=agent.captions_file,
        objects=objects,
        prompts_file=agent.prompts_file,
        max_tokens=agent.max_tokens,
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
)
