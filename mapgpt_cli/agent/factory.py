"""Build the agent a `--llm` name asks for: a calibration baseline, the heuristic, or MapGPT on a model."""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mapgpt_cli.agent.base import Agent
from mapgpt_cli.agent.baselines import BASELINES, RandomAgent
from mapgpt_cli.errors import ConfigError

MAP_MODES = ("none", "coordinate", "topological")
PLANNING_MODES = ("none", "action", "adaptive")
CACHE_MODES = ("read-write", "read-only", "off")


@dataclass(frozen=True)
class AgentOptions:
    """The agent half of `mapgpt run`'s flags."""

    llm: str = "heuristic"
    observations: str | None = None  # images | text; None = the model's default
    output: str | None = None  # text | json; None = the model's default
    map_mode: str = "topological"
    planning: str = "adaptive"
    stop_after: int = 3
    max_tokens: int | None = 1000
    images_dir: Path | None = None
    captions_file: Path | None = None
    image_limit: int | None = None
    seed: int = 0
    base_url: str | None = None
    api_key_env: str = "OPENAI_API_KEY"
    cache_mode: str = "read-write"
    cache_dir: Path | None = None
    rpm: int | None = None
    tpm: int | None = None
    prices_file: Path | None = None
    reverie_spl: str = "annotated"
    timeout_s: float = 60.0
    max_attempts: int = 6  # per request, the first try included
    max_retry_time_s: float = 300.0  # per request, across its retries
    cache_refresh: bool = False  # ask the model even when a reply is cached (--retry-failed does)

    @property
    def is_baseline(self) -> bool:
        return self.llm in BASELINES

    def identity(self) -> dict[str, Any]:
        """What defines the agent's behaviour, for the run directory's configuration check."""
        if self.is_baseline:
            return {"llm": self.llm, **({"seed": self.seed} if self.llm == "random" else {})}
        return {
            "llm": self.llm,
            "observations": self.observations,
            "output": self.output,
            "map": self.map_mode,
            "planning": self.planning,
            "stop_after": self.stop_after,
            "max_tokens": self.max_tokens,
            "images_dir": str(self.images_dir) if self.images_dir else None,
            "captions_file": str(self.captions_file) if self.captions_file else None,
            "image_limit": self.image_limit,
        }

    def validate(self) -> None:
        if self.map_mode not in MAP_MODES:
            raise ConfigError(f"--map must be one of {', '.join(MAP_MODES)}, got {self.map_mode!r}")
        if self.planning not in PLANNING_MODES:
            raise ConfigError(f"--planning must be one of {', '.join(PLANNING_MODES)}, got {self.planning!r}")
        if self.cache_mode not in CACHE_MODES:
            raise ConfigError(f"--cache must be one of {', '.join(CACHE_MODES)}, got {self.cache_mode!r}")
        if self.reverie_spl not in ("annotated", "shortest"):
            raise ConfigError(f"--reverie-spl must be annotated or shortest, got {self.reverie_spl!r}")
        if self.stop_after < 0:
            raise ConfigError(f"--stop-after must be 0 or more, got {self.stop_after}")
        for name, value in (
            ("--max-tokens", self.max_tokens),
            ("--image-limit", self.image_limit),
            ("--rpm", self.rpm),
            ("--tpm", self.tpm),
        ):
            if value is not None and value <= 0:
                raise ConfigError(f"{name} must be a positive number, got {value}")
        if self.observations not in (None, "images", "text"):
            raise ConfigError(f"--observations must be images or text, got {self.observations!r}")
        if self.output not in (None, "text", "json"):
            raise ConfigError(f"--output must be text or json, got {self.output!r}")
        if self.max_attempts < 1:
            raise ConfigError(f"--max-attempts must be at least 1, got {self.max_attempts}")
        if self.max_retry_time_s < 0:
            raise ConfigError(f"--max-retry-time must be 0 or more seconds, got {self.max_retry_time_s:g}")
        if not self.timeout_s > 0:
            raise ConfigError(f"--timeout must be a positive number of seconds, got {self.timeout_s:g}")


@dataclass
class AgentHandle:
    """An agent, how to release what it holds (an HTTP client, a cache), and its counters."""

    agent: Agent
    aclose: Callable[[], Awaitable[None]] | None = None
    stats: Callable[[], dict[str, Any]] = field(default=lambda: {})
    model: str | None = None  # the model name sent to the server (a pinned snapshot for the aliases)


def build_agent(options: AgentOptions, *, data_dir: Path, dataset: str, max_concurrency: int = 8) -> AgentHandle:
    """The agent for these options, ready for the episode loop."""
    options.validate()
    if options.llm == "random":
        return AgentHandle(agent=RandomAgent(seed=options.seed))
    if options.is_baseline:
        return AgentHandle(agent=BASELINES[options.llm]())
    from mapgpt_cli.agent.llm_setup import build_model_agent  # the model stack loads only when needed

    return build_model_agent(options, data_dir=data_dir, dataset=dataset, max_concurrency=max_concurrency)
