"""NavGPT's settings, named after the switches of the official `nav_src/parser.py`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mapgpt_cli.errors import ConfigError

TEMPLATE_VARIANTS = ("gpt4", "gpt35")
OBJECT_SOURCES = ("annotations", "captions", "none")


@dataclass(frozen=True)
class NavGPTOptions:
    """How NavGPT prompts and steps; the defaults are the official GPT-4 setting."""

    max_iterations: int = field(default=10, metadata={"help": "model calls per episode (the executor's limit)"})
    use_relative_angle: bool = field(
        default=True, metadata={"help": "describe the 8 directions relative to the agent's heading"}
    )
    use_navigable: bool = field(
        default=False, metadata={"help": "list navigable viewpoints in a block of their own, not per direction"}
    )
    template: str = field(default="gpt4", metadata={"help": "prompt variant: gpt4 or gpt35"})
    planner: bool = field(
        default=False, metadata={"help": "turn the instruction into an action plan first (one extra call)"}
    )
    back_tracer: bool = field(
        default=False, metadata={"help": "offer the back_tracer tool beside action_maker (orchestrator prompt)"}
    )
    tool_chain: bool = field(
        default=False,
        metadata={"help": "the tools ask the model themselves (ACTION_PROMPT, BACK_TRACE_PROMPT); both tools offered"},
    )
    history_chain: bool = field(
        default=False, metadata={"help": "have the model rewrite the history after every move (one extra call)"}
    )
    # The official formatting bins a candidate's unwrapped heading; headings below -22.5 or from
    # 337.5 degrees fall in no direction there. True wraps them first (not the official behaviour).
    wrap_headings: bool = field(
        default=False, metadata={"help": "wrap candidate headings before binning (the official code drops some)"}
    )
    temperature: float = field(default=0.0, metadata={"help": "sampling temperature sent with every request"})
    # The official agent reads LLM summaries of its views (obs_summarizer.py, run beforehand with
    # gpt-3.5-turbo), so its GPT-4 setting sees summaries: on by default, false sends the captions.
    summarize: bool = field(
        default=True,
        metadata={"help": "summarise each direction's captions and each viewpoint with the model (obs_summarizer)"},
    )
    summary_llm: str | None = field(
        default=None,
        metadata={"help": "the model that summarises (e.g. openai:gpt-3.5-turbo), on the run's server; default --llm"},
    )

    def __post_init__(self) -> None:
        if self.max_iterations < 1:
            raise ConfigError(f"navgpt max_iterations must be at least 1, not {self.max_iterations}")
        if self.template not in TEMPLATE_VARIANTS:
            raise ConfigError(f"navgpt template must be one of {', '.join(TEMPLATE_VARIANTS)}, not {self.template!r}")
        if (self.back_tracer or self.tool_chain) and self.template == "gpt35":
            # The official code offers back_tracer only with its orchestrator prompt.
            raise ConfigError("navgpt back_tracer and tool_chain use the orchestrator prompt, not gpt35")
        if self.summary_llm is not None and not self.summary_llm.strip():
            raise ConfigError("navgpt summary_llm must name a model, e.g. summary_llm=openai:gpt-3.5-turbo")
        if self.summary_llm is not None and not self.summarize:
            raise ConfigError("navgpt summary_llm is the model of the summaries; it needs summarize=true")


@dataclass(frozen=True)
class NavGPTSettings:
    """What the run adds to the options: model, data, perception files and the prompt template."""

    model: str
    data_dir: Path
    captions: Path | None = None
    objects: str = "annotations"
    prompts_file: Path | None = None
    max_tokens: int | None = None

    def __post_init__(self) -> None:
        if self.objects not in OBJECT_SOURCES:
            raise ConfigError(f"--objects must be one of {', '.join(OBJECT_SOURCES)} for navgpt, got {self.objects!r}")
        if self.max_tokens is not None and self.max_tokens <= 0:
            raise ConfigError(f"max tokens must be positive, not {self.max_tokens}")
