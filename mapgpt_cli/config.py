"""The one configuration of `mapgpt run`: frozen, typed, validated once, serialised into the manifest.

A `RunConfig` holds what selects and paces the run, an `AgentConfig` (what defines the agent's
behaviour) and a `ClientConfig` (how the model server is reached). The CLI builds it once from
the flags; every layer receives it or the part it needs. This is a leaf module like errors.py
(with config_flags.py, the fields' machinery, and agent_config.py, the agent's part), so every layer
may import it.

Each field carries its flag in its metadata (`_flag`): the flag name, its help and help panel (from
which cli/config_options.py generates the Typer option: its type and default are the field's), an
optional check of its value, and `key`, the name under which it enters the run's identity (the
manifest's `config`, which a resumed run must repeat exactly and whose hash names the default run
directory). A field without `key` may change between a run and its resume (keys, pacing, paths).

How to add a run flag:
1. A choice flag gets an enum in choices.py: `class Objects(Choice, flag="--objects")` with one member per
   value (the value is what the user types and what the manifest stores).
2. Add one field to the part it belongs to, e.g. in `AgentConfig`
   `objects: Objects = _flag(Objects.CAPTIONS, "--objects", help="...", panel=AGENT_PANEL, key="objects", new=True)`;
   `check=` validates a number (see POSITIVE), `key=` makes it part of the run's identity, and
   `new=True` leaves it out of the identity while it has its default, so recorded runs (and their
   default directory names) made before the flag existed keep matching. `metavar=` names the value
   in the help, `repeat=True` makes a tuple field a repeatable flag, `cli=False` generates no option.
3. That is all the command line needs: `mapgpt run` and `mapgpt sweep` (and `mapgpt views caption`,
   for a ClientConfig field) now take the flag, and `RunConfig.from_flags` hands its value to the
   part with that field, which converts and checks it. Use `config.agent.objects` where it takes effect.
A default that depends on other flags (`objects`: by dataset, split and agent) is `None` in the field
and resolved in `RunConfig.__post_init__`; the identity leaves it out while it equals that default.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from mapgpt_cli.agent_config import AgentConfig
from mapgpt_cli.choices import (
    CacheMode,
    Choice,
    Dataset,
    ImageOverflow,
    MapMode,
    Objects,
    Observations,
    Output,
    Planning,
    ReasoningEffort,
    ReverieSpl,
    SystemMessage,
)
from mapgpt_cli.config_flags import (
    AGENT_PANEL,
    AT_LEAST_ONE,
    DATA_PANEL,
    LIMITS_PANEL,
    MODEL_PANEL,
    OUTPUT_PANEL,
    PANELS,
    POSITIVE,
    Check,
    _flag,
    _from_identity,
    _identity,
    _normalise,
    require,
)


def default_objects(dataset: str, split: str, model_free: bool) -> Objects:
    """Where objects come from when --objects is not given.

    REVERIE's per-view annotations are that benchmark's standard input; the demo house's labels are the
    project's own; an agent without a model (the heuristic) reads them. For R2R they are privileged
    ground truth the paper did not use, so R2R takes its objects from the captions.
    """
    if str(dataset) != Dataset.R2R.value or str(split) == "demo" or model_free:
        return Objects.ANNOTATIONS
    return Objects.CAPTIONS


# The client's defaults; llm/client.py's ChatClient takes its own library defaults from these too.
DEFAULT_TIMEOUT_S = (
    600.0  # an answer once connected: CPU servers, reasoning models are slow (the OpenAI SDK waits 600 s)
)
DEFAULT_CONNECT_TIMEOUT_S = 10.0
DEFAULT_MAX_ATTEMPTS = 6  # per request, the first try included
DEFAULT_MAX_RETRY_TIME_S = 300.0  # per request, across its retries


@dataclass(frozen=True)
class ClientConfig:
    """How the model server is reached: address, key variable, response cache, limits and retry budget."""

    base_url: str | None = _flag(  # None: $OPENAI_BASE_URL, else OpenAI
        None,
        "--base-url",
        help="OpenAI-compatible server, e.g. http://127.0.0.1:8000/v1 (default: $OPENAI_BASE_URL, else OpenAI).",
        panel=MODEL_PANEL,
    )
    api_key_env: str = _flag(
        "OPENAI_API_KEY", "--api-key-env", help="Environment variable that holds the API key.", panel=MODEL_PANEL
    )
    cache_mode: CacheMode = _flag(
        CacheMode.READ_WRITE,
        "--cache",
        help="Response cache: read-write, read-only (misses fail) or off.",
        panel=OUTPUT_PANEL,
    )
    cache_dir: Path | None = _flag(
        None, "--cache-dir", help="Folder of the response cache (default: the user cache folder).", panel=OUTPUT_PANEL
    )
    rpm: int | None = _flag(
        None,
        "--rpm",
        help="Requests per minute to stay under (besides the server's x-ratelimit headers).",
        panel=LIMITS_PANEL,
        check=POSITIVE,
    )
    tpm: int | None = _flag(
        None,
        "--tpm",
        help="Tokens per minute to stay under (besides the server's x-ratelimit headers).",
        panel=LIMITS_PANEL,
        check=POSITIVE,
    )
    # Seconds a run may spend waiting out 429s in all before it stops (resumable); pacing waits are not counted.
    rate_limit_wait_s: float = _flag(
        3600.0,
        "--rate-limit-wait",
        help="Seconds the run may spend waiting out 429s in all before it stops (resumable).",
        panel=LIMITS_PANEL,
        check=Check(lambda v: v >= 0, "{flag} must be 0 or more seconds, got {value:g}"),
    )
    prices_file: Path | None = _flag(
        None, "--prices", help="JSON price table overriding the built-in one.", panel=LIMITS_PANEL
    )
    timeout_s: float = _flag(
        DEFAULT_TIMEOUT_S,
        "--timeout",
        help="Seconds to wait for one answer once connected (then it is retried); CPU servers and reasoning "
        "models can take minutes.",
        panel=MODEL_PANEL,
        check=Check(lambda v: v > 0, "{flag} must be a positive number of seconds, got {value:g}"),
    )
    connect_timeout_s: float = _flag(
        DEFAULT_CONNECT_TIMEOUT_S,
        "--connect-timeout",
        help="Seconds to wait for the server to accept a connection.",
        panel=MODEL_PANEL,
        check=Check(lambda v: v > 0, "{flag} must be a positive number of seconds, got {value:g}"),
    )
    max_attempts: int = _flag(
        DEFAULT_MAX_ATTEMPTS,
        "--max-attempts",
        help="Tries per request on 429, 5xx, timeouts and dropped connections.",
        panel=MODEL_PANEL,
        check=AT_LEAST_ONE,
    )
    max_retry_time_s: float = _flag(
        DEFAULT_MAX_RETRY_TIME_S,
        "--max-retry-time",
        help="Seconds one request may spend retrying before it counts as failed.",
        panel=MODEL_PANEL,
        check=Check(lambda v: v >= 0, "{flag} must be 0 or more seconds, got {value:g}"),
    )
    # Servers whose chat template has no system role get MapGPT's system message in the first user
    # message; it changes every request, so it is part of the run's identity.
    system_message: SystemMessage = _flag(
        SystemMessage.SYSTEM,
        "--system-message",
        help="system (as the paper's agent sends it) or as-user: folded into the first user message, for "
        "servers whose chat template has no system role.",
        panel=MODEL_PANEL,
        key="system_message",
        new=True,
    )
    refresh_cache: bool = False  # ask the model even when a reply is cached (--retry-failed does)

    def __post_init__(self) -> None:
        _normalise(self)


@dataclass(frozen=True)
class RunConfig:
    """Everything `mapgpt run` takes: the episode selection, pacing and limits, the agent and its client."""

    dataset: Dataset = _flag(
        Dataset.R2R, "--dataset", help="r2r, reverie (original release) or reverie-v2.", panel=DATA_PANEL, key="dataset"
    )
    split: str = _flag(  # its choices depend on the dataset (data/episodes.py)
        "demo",
        "--split",
        help="train, val_seen, val_unseen, test, 72scenes (R2R), val_unseen_500 (REVERIE), demo.",
        panel=DATA_PANEL,
        key="split",
    )
    data_dir: Path | None = _flag(
        None, "--data-dir", help="Data folder (default: $MAPGPT_DATA, else the per-user data folder).", panel=DATA_PANEL
    )
    subset_seed: int = _flag(
        0, "--subset-seed", help="Seed of the 72scenes / val_unseen_500 sampling.", panel=DATA_PANEL, key="subset_seed"
    )
    limit: int | None = _flag(
        None,
        "--limit",
        help="Run only the first N episodes of the split.",
        panel=DATA_PANEL,
        check=Check(lambda v: v > 0, "{flag} must be a positive number of episodes, got {value}"),
    )
    episode_ids: tuple[str, ...] = _flag(
        (), "--episodes", help="Comma-separated instruction ids to run.", panel=DATA_PANEL
    )
    # An annotation file's own episodes (the run's split is then runs/episode_source.FILE_SPLIT), or a
    # list of ids that becomes `episode_ids`; the manifest also records the file's sha256.
    episodes_file: Path | None = _flag(
        None,
        "--episodes-file",
        help="R2R-format annotation file whose episodes to run (scored against its paths), or a JSON list of ids.",
        panel=DATA_PANEL,
        key="episodes_file",
        new=True,
    )
    shard: str | None = _flag(
        None,
        "--shard",
        help="Run part I of N of the selected episodes (disjoint, balanced; combine with `mapgpt score --merge`).",
        panel=DATA_PANEL,
        metavar="I/N",
        check=Check(
            lambda v: re.fullmatch(r"\s*\d+\s*/\s*\d+\s*", v) is not None,
            "{flag} must look like I/N (e.g. 2/8), got {value!r}",
        ),
    )
    out: Path | None = _flag(
        None,
        "--out",
        help="Run directory (default: runs/<dataset>-<split>-<llm>[-seed<N>]-<config hash>[-<selection>]).",
        panel=OUTPUT_PANEL,
    )
    max_concurrency: int = _flag(
        8,
        "--max-connections",
        help="Episodes (and so requests) in flight at once.",
        panel=LIMITS_PANEL,
        check=AT_LEAST_ONE,
    )
    max_steps: int = _flag(
        15,
        "--max-steps",
        help="Decisions per episode before it ends.",
        panel=AGENT_PANEL,
        key="max_steps",
        check=AT_LEAST_ONE,
    )
    cost_limit_usd: float | None = _flag(
        None,
        "--cost-limit",
        help="Stop starting new episodes once this many USD are spent.",
        panel=LIMITS_PANEL,
        check=Check(lambda v: v > 0, "{flag} must be a positive number of US dollars, got {value}"),
    )
    reverie_spl: ReverieSpl = _flag(  # scoring only: never part of the identity
        ReverieSpl.ANNOTATED,
        "--reverie-spl",
        help="REVERIE SPL against the annotated path (DUET) or the shortest distance.",
        panel=DATA_PANEL,
    )
    # Re-run the episodes `out` holds as failed. On the command line `--retry-failed RUN` names that
    # run (cli/run.py declares it: runs/retry_failed.py sets this field and `out`), so no option is generated.
    retry_failed: bool = _flag(False, "--retry-failed", cli=False)
    # The Batch API changes how replies are fetched and priced, not which: never part of the identity.
    batch: bool = _flag(
        False,
        "--batch",
        help="Send the model calls through the OpenAI Batch API (half price, lockstep rounds).",
        panel=MODEL_PANEL,
    )
    batch_poll_s: float = _flag(
        30.0,
        "--batch-poll",
        help="Seconds between two looks at a batch in flight.",
        panel=MODEL_PANEL,
        check=Check(lambda v: v > 0, "{flag} must be a positive number of seconds, got {value:g}"),
    )
    agent: AgentConfig = field(default_factory=AgentConfig)
    client: ClientConfig = field(default_factory=ClientConfig)

    def __post_init__(self) -> None:
        _normalise(self)
        if self.agent.objects is None:
            object.__setattr__(self, "agent", replace(self.agent, objects=self.default_objects()))
        require(
            not (self.agent.grounding and self.dataset == Dataset.R2R),
            "--grounding needs --dataset reverie or reverie-v2: R2R episodes name no target object",
        )

    def default_objects(self) -> Objects:
        """The object source of this dataset, split and agent when --objects is not given."""
        return default_objects(self.dataset.value, self.split, not self.agent.spec.needs_model)

    @classmethod
    def from_flags(cls, flags: Mapping[str, Any]) -> RunConfig:
        """The configuration of command-line values named after their fields (None = the field's default).

        Each name goes to the part that has a field of that name: AgentConfig, ClientConfig or this one.
        """
        given = {name: value for name, value in flags.items() if value is not None}
        agent_names, client_names = ({f.name for f in fields(part)} for part in (AgentConfig, ClientConfig))
        return cls(
            agent=AgentConfig(**{k: v for k, v in given.items() if k in agent_names}),
            client=ClientConfig(**{k: v for k, v in given.items() if k in client_names}),
            **{k: v for k, v in given.items() if k not in agent_names | client_names},
        )

    def identity(self) -> dict[str, Any]:
        """The part a resumed run must repeat exactly (never a key, never a selection): the manifest's `config`."""
        agent = self.agent.identity()
        # At its default for this dataset the object source stays out, so runs recorded before it existed match.
        if self.agent.objects == self.default_objects():
            agent.pop("objects", None)
        return {**_identity(self), **agent, **_identity(self.client)}

    def selection(self) -> dict[str, Any]:
        """Which episodes of the split were asked for (the manifest's `selection`, without its count)."""
        selection: dict[str, Any] = {"limit": self.limit, "episodes": list(self.episode_ids)}
        if self.shard is not None:
            selection["shard"] = self.shard.replace(" ", "")
        return selection

    def to_json(self) -> dict[str, Any]:
        """What a run directory's manifest records of this configuration."""
        return {"config": self.identity(), "selection": self.selection()}

    @classmethod
    def from_json(cls, manifest: Mapping[str, Any], *, base: RunConfig) -> RunConfig:
        """The configuration a manifest records; what it does not record (client, pacing, paths) comes from `base`.

        The selection is the recorded one unless `base` narrows it (a limit or episode ids of its own).
        """
        stored = manifest.get("config") or {}
        selection = manifest.get("selection") or {}
        # The record names its agent and options whole: absent, they are what the old format implies.
        whole = {"agent": stored.get("agent"), "agent_options": stored.get("agent_options") or (), **stored}
        parts = replace(base, agent=_from_identity(base.agent, whole), client=_from_identity(base.client, stored))
        config: RunConfig = _from_identity(parts, stored)
        if "objects" not in stored:  # recorded at its default: the default of the recorded dataset, split and agent
            config = replace(config, agent=replace(config.agent, objects=config.default_objects()))
        if base.limit is None and isinstance(selection.get("limit"), int):
            config = replace(config, limit=selection["limit"])
        if not base.episode_ids and selection.get("episodes"):
            config = replace(config, episode_ids=tuple(str(e) for e in selection["episodes"]))
        if base.shard is None and selection.get("shard"):
            config = replace(config, shard=str(selection["shard"]))
        return config


__all__ = [
    "AGENT_PANEL",
    "DATA_PANEL",
    "DEFAULT_CONNECT_TIMEOUT_S",
    "DEFAULT_MAX_ATTEMPTS",
    "DEFAULT_MAX_RETRY_TIME_S",
    "DEFAULT_TIMEOUT_S",
    "LIMITS_PANEL",
    "MODEL_PANEL",
    "OUTPUT_PANEL",
    "PANELS",
    "AgentConfig",
    "CacheMode",
    "Choice",
    "ClientConfig",
    "Dataset",
    "ImageOverflow",
    "MapMode",
    "Objects",
    "Observations",
    "Output",
    "Planning",
    "ReasoningEffort",
    "ReverieSpl",
    "RunConfig",
    "SystemMessage",
    "default_objects",
]
