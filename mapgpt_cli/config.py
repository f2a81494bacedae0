"""The one configuration of `mapgpt run`: frozen, typed, validated once, serialised into the manifest.

A `RunConfig` holds what selects and paces the run, an `AgentConfig` (what defines the agent's
behaviour) and a `ClientConfig` (how the model server is reached). The CLI builds it once from
the flags; every layer receives it or the part it needs. This is a leaf module like errors.py:
it imports nothing of the package but errors and choices, so every layer may import it.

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
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from functools import cache
from pathlib import Path
from typing import Any

from mapgpt_cli.agent_options import check_options, non_default, parse_assignments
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
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.plugins import DEFAULT_AGENT, AgentTraits, agent_traits, legacy_agent


def default_objects(dataset: str, split: str, model_free: bool) -> Objects:
    """Where objects come from when --objects is not given.

    REVERIE's per-view annotations are that benchmark's standard input; the demo house's labels are the
    project's own; an agent without a model (the heuristic) reads them. For R2R they are privileged
    ground truth the paper did not use, so R2R takes its objects from the captions.
    """
    if str(dataset) != Dataset.R2R.value or str(split) == "demo" or model_free:
        return Objects.ANNOTATIONS
    return Objects.CAPTIONS


@dataclass(frozen=True)
class Check:
    """A condition on a number flag, with the one-line message when it fails."""

    holds: Callable[[Any], bool]
    message: str  # formatted with flag= and value=


POSITIVE = Check(lambda v: v > 0, "{flag} must be a positive number, got {value}")
AT_LEAST_ONE = Check(lambda v: v >= 1, "{flag} must be at least 1, got {value}")
ZERO_OR_MORE = Check(lambda v: v >= 0, "{flag} must be 0 or more, got {value}")


# `mapgpt run --help` (and `mapgpt sweep --help`) show the run flags in these panels, in this order.
DATA_PANEL = "Data and episodes"
AGENT_PANEL = "Agent and prompts"
MODEL_PANEL = "Model and server"
LIMITS_PANEL = "Limits and cost"
OUTPUT_PANEL = "Output and cache"
PANELS = (DATA_PANEL, AGENT_PANEL, MODEL_PANEL, LIMITS_PANEL, OUTPUT_PANEL)

# The client's defaults; llm/client.py's ChatClient takes its own library defaults from these too.
DEFAULT_TIMEOUT_S = (
    600.0  # an answer once connected: CPU servers, reasoning models are slow (the OpenAI SDK waits 600 s)
)
DEFAULT_CONNECT_TIMEOUT_S = 10.0
DEFAULT_MAX_ATTEMPTS = 6  # per request, the first try included
DEFAULT_MAX_RETRY_TIME_S = 300.0  # per request, across its retries


def _flag(
    default: Any,
    flag: str,
    *,
    help: str = "",
    panel: str = "",
    metavar: str | None = None,
    repeat: bool = False,
    cli: bool = True,
    key: str = "",
    check: Check | None = None,
    new: bool = False,
) -> Any:
    """A config field bound to its command-line flag (see the module docstring)."""
    metadata = {"flag": flag, "key": key, "check": check, "new": new}
    option = {"help": help, "panel": panel, "metavar": metavar, "repeat": repeat, "cli": cli}
    return field(default=default, metadata={**metadata, **option})


@cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _kinds(cls: type, name: str) -> tuple[type, ...]:
    """The non-None types a field's annotation allows (`Path | None` -> (Path,), `tuple[str, ...]` -> (tuple,))."""
    hint = _hints(cls)[name]
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        members = typing.get_args(hint)
    else:
        members = (hint,)
    return tuple(typing.get_origin(m) or m for m in members if m is not type(None))


def _normalise(part: Any) -> None:
    """Turn raw values (strings from a manifest, a script or a test) into the field's type, then check them."""
    cls = type(part)
    for f in fields(part):
        value = getattr(part, f.name)
        if value is None:
            continue
        kinds = _kinds(cls, f.name)
        choice = next((k for k in kinds if isinstance(k, type) and issubclass(k, Choice)), None)
        if choice is not None and not isinstance(value, choice):
            value = choice.parse(value)
        elif Path in kinds and isinstance(value, str):
            value = Path(value)
        elif tuple in kinds and isinstance(value, str):  # --episodes a,b,c
            value = tuple(item.strip() for item in value.split(",") if item.strip())
            if not value:
                # An empty $IDS in a script would otherwise select the whole split: refuse it.
                raise ConfigError(
                    f"{f.metadata['flag']} {getattr(part, f.name)!r} names no instruction id; give comma-separated "
                    f"ids (e.g. 4332_0,4332_1), or leave {f.metadata['flag']} out to run the whole split"
                )
        object.__setattr__(part, f.name, value)
        check: Check | None = f.metadata.get("check")
        if check is not None and not _holds(check, value):
            raise ConfigError(check.message.format(flag=f.metadata["flag"], value=value))


def _holds(check: Check, value: Any) -> bool:
    # A value read from a manifest may not even be a number; that fails the check, never the comparison.
    try:
        return bool(check.holds(value))
    except TypeError:
        return False


def _json_value(value: Any) -> Any:
    if isinstance(value, Choice):
        return value.value
    if isinstance(value, Path):
        return str(value)
    return value


def _identity(part: Any) -> dict[str, Any]:
    """The identity-keyed fields of one part, as JSON values; `new` fields only when not at their default."""
    out: dict[str, Any] = {}
    for f in fields(part):
        key, value = f.metadata.get("key"), getattr(part, f.name)
        if not key or (f.metadata.get("new") and value == f.default):
            continue
        out[key] = _json_value(value)
    return out


def _from_identity(part: Any, stored: Mapping[str, Any]) -> Any:
    """`part` with every identity field `stored` records (the rest kept); values are checked as flags are."""
    by_key = {f.metadata["key"]: f.name for f in fields(part) if f.metadata.get("key")}
    return replace(part, **{by_key[k]: v for k, v in stored.items() if k in by_key})


@dataclass(frozen=True)
class AgentConfig:
    """What defines the agent's behaviour; `None` for observations, output and image limit = the model's default.

    `agent` None means mapgpt, or the agent an old-style `--llm NAME` names (`--llm heuristic`, the
    default, is the heuristic agent); `llm` is the model, read only by agents that need one.
    """

    agent: str | None = _flag(
        None,
        "--agent",
        help="The agent: mapgpt (needs --llm), heuristic, oracle, random, stop, or an installed plug-in "
        "(`mapgpt agents`); default mapgpt, or the agent an old-style --llm NAME names.",
        panel=AGENT_PANEL,
        metavar="NAME",
        key="agent",
    )
    llm: str = _flag(
        "heuristic",
        "--llm",
        help="The model: an alias (gpt-4o, gpt-4v, gpt-4, gpt-4.1, gpt-5.1, o3, ...) or openai:<model>. "
        "heuristic (the default), oracle, random and stop still name those agents: use --agent.",
        panel=AGENT_PANEL,
        key="llm",
    )
    observations: Observations | None = _flag(
        None,
        "--observations",
        help="images (one-stage) or text (two-stage); default from --llm.",
        panel=AGENT_PANEL,
        key="observations",
    )
    output: Output | None = _flag(
        None, "--output", help="Reply format: text or json; default from --llm.", panel=AGENT_PANEL, key="output"
    )
    map_mode: MapMode = _flag(
        MapMode.TOPOLOGICAL,
        "--map",
        help="Map in the prompt: none, coordinate or topological.",
        panel=AGENT_PANEL,
        key="map",
    )
    planning: Planning = _flag(
        Planning.ADAPTIVE,
        "--planning",
        help="none, action (unexplored places join the actions) or adaptive.",
        panel=AGENT_PANEL,
        key="planning",
    )
    stop_after: int = _flag(
        3,
        "--stop-after",
        help="Offer the stop option only from this step on.",
        panel=AGENT_PANEL,
        key="stop_after",
        check=ZERO_OR_MORE,
    )
    max_tokens: int | None = _flag(
        1000,
        "--max-tokens",
        help="Completion token limit per call.",
        panel=MODEL_PANEL,
        key="max_tokens",
        check=POSITIVE,
    )
    images_dir: Path | None = _flag(
        None,
        "--images",
        help="Observation images DIR/<scan>/<viewpoint>/<view index>.jpg.",
        panel=AGENT_PANEL,
        key="images_dir",
    )
    captions_file: Path | None = _flag(
        None,
        "--captions",
        help="Scene captions JSON for text observations (format: docs/views.md).",
        panel=AGENT_PANEL,
        key="captions_file",
    )
    image_limit: int | None = _flag(
        None,
        "--image-limit",
        help="Most images per request (default from --llm).",
        panel=AGENT_PANEL,
        key="image_limit",
        check=POSITIVE,
    )
    image_overflow: ImageOverflow = _flag(
        ImageOverflow.DESCRIBE,
        "--image-overflow",
        help="Past --image-limit: describe the other places in text, or stop the episode (the official GPT-4o code).",
        panel=AGENT_PANEL,
        key="image_overflow",
        new=True,
    )
    # None until RunConfig resolves it with default_objects; in the identity only when not that default.
    objects: Objects | None = _flag(
        None,
        "--objects",
        help="Objects in the text: captions, annotations (REVERIE ground truth) or none; "
        "default annotations for REVERIE, --split demo and --llm heuristic, captions for R2R.",
        panel=AGENT_PANEL,
        key="objects",
        new=True,
    )
    # A prompt template (TOML); None = the built-in wording. The manifest also records its sha256.
    prompts_file: Path | None = _flag(
        None,
        "--prompts",
        help="Prompt template (TOML) for the wording; default mapgpt's own (see `mapgpt prompts`).",
        panel=AGENT_PANEL,
        key="prompts_file",
        new=True,
    )
    seed: int = _flag(  # in the identity of the random baseline only
        0, "--seed", help="Seed of the random agent.", panel=AGENT_PANEL, key="seed"
    )
    reasoning_effort: ReasoningEffort | None = _flag(
        None,
        "--reasoning-effort",
        help="minimal, low, medium or high: sent as reasoning_effort to a reasoning model (gpt-5.x, o-series).",
        panel=MODEL_PANEL,
        metavar="EFFORT",
        key="reasoning_effort",
        new=True,
    )
    # The agent's own options (its spec's options class), sorted (key, value) pairs; in the identity when not default.
    agent_options: tuple[tuple[str, Any], ...] = _flag(
        (),
        "--agent-option",
        help="One of the agent's own options (repeatable; `mapgpt agents show NAME` lists them).",
        panel=AGENT_PANEL,
        metavar="KEY=VALUE",
        repeat=True,
        key="agent_options",
    )

    def __post_init__(self) -> None:
        spec = self.spec  # an unknown agent fails here, in one line
        if spec.needs_model and legacy_agent(self.llm) is not None:
            raise ConfigError(
                f"--agent {spec.name} needs a model, and --llm {self.llm} is an agent, not a model; "
                "give --llm gpt-4o, openai:<model>, ..."
            )
        options = self.agent_options
        given = dict(options) if isinstance(options, Mapping) else _option_pairs(options)
        checked = check_options(spec.options, spec.name, given)
        object.__setattr__(self, "agent_options", tuple(sorted(checked.items())))
        _normalise(self)

    @property
    def agent_name(self) -> str:
        """The agent that runs: `--agent`, else the one a legacy `--llm NAME` names, else mapgpt."""
        if self.agent is not None:
            return self.agent.strip()
        return legacy_agent(self.llm) or DEFAULT_AGENT

    @property
    def spec(self) -> AgentTraits:
        """The agent's spec from the registry (mapgpt_cli/plugins.py)."""
        return agent_traits(self.agent_name)

    @property
    def model(self) -> str | None:
        """The `--llm` model the agent talks to; None for an agent that needs no model."""
        return self.llm if self.spec.needs_model else None

    @property
    def options(self) -> dict[str, Any]:
        """The agent's options: its options class's defaults with what `--agent-option` set."""
        return {**{f.name: f.default for f in fields(self.spec.options)}, **dict(self.agent_options)}

    def run_label(self) -> str:
        """What names the run (folders, progress): the model for mapgpt, `agent-model` or the agent otherwise."""
        spec = self.spec
        if not spec.needs_model:
            return spec.name
        return self.llm if spec.name == DEFAULT_AGENT else f"{spec.name}-{self.llm}"

    def identity(self) -> dict[str, Any]:
        """What defines the agent's behaviour, for the run directory's configuration check.

        The old format holds: `llm` is the model, or the name of a built-in agent that needs none;
        `agent` is there only when that does not imply it, `agent_options` only when not at their defaults.
        """
        spec = self.spec
        out: dict[str, Any] = {}
        if spec.needs_model:
            out["llm"] = self.llm
        elif spec.legacy_llm:
            out["llm"] = spec.name
        implied = (DEFAULT_AGENT if spec.needs_model else legacy_agent(out.get("llm"))) if out else None
        if spec.name != implied:
            out["agent"] = spec.name
        keys = {f.metadata["key"] for f in fields(self) if f.name in spec.run_flags}
        out.update({k: v for k, v in _identity(self).items() if k in keys})
        options = non_default(spec.options, dict(self.agent_options))
        if options:
            out["agent_options"] = options
        return out


def _option_pairs(options: Any) -> dict[str, Any]:
    """Agent options given as pairs, as KEY=VALUE texts (`--agent-option`) or as one such text."""
    if isinstance(options, str):
        options = [options]
    pairs: dict[str, Any] = {}
    texts = []
    for item in options or ():
        if isinstance(item, tuple | list) and len(item) == 2:
            pairs[str(item[0])] = item[1]
        else:
            texts.append(str(item))
    return {**pairs, **parse_assignments(texts)}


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
    # run (cli/run.py declares it: runs/retry.py sets this field and `out`), so no option is generated.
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
