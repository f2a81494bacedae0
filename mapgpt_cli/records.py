"""The run directory's records as types: manifest.json, one episodes.jsonl line, summary.json.

They stay JSON dicts (TypedDicts), because they are read and written as JSON and episodes.jsonl
can hold thousands of lines; the types say which keys each holds. Every field carries its
description (`Annotated[type, "..."]`): `mapgpt_cli.records_schema` turns these types into the
JSON Schema published in docs/schema/, and docs/records.md lists them field by field.

Versions: 1 is the format before `schema_version` existed (no such field); 2 adds the field to
all three files and changes nothing else. Readers take both. Like config.py, this module imports
nothing of the package, so every layer may use it.
"""

from __future__ import annotations

from enum import Enum
from typing import Annotated, Any, TypedDict

SCHEMA_VERSION = 2  # what this release writes
READABLE_VERSIONS = (1, 2)  # 1: no schema_version field


class EpisodeStatus(str, Enum):
    """How an episode ended, as episodes.jsonl's `status` records it."""

    OK = "ok"  # the agent stopped or used up its steps
    PARSE_FALLBACK = "parse_fallback"  # a reply had no valid action and the paper's fallback was taken
    API_ERROR = "api_error"  # an API error ended the episode (`--retry-failed` runs it again)

    def __str__(self) -> str:
        return self.value


# The statuses `--retry-failed` runs again and `mapgpt export` counts as failed.
FAILED_STATUSES = frozenset({EpisodeStatus.API_ERROR, EpisodeStatus.PARSE_FALLBACK})
STOP_ACTION = "stop"  # a step's `action` when the agent stopped there
GROUND_ACTION = "ground"  # a step's `action` when --grounding named an object after the stop
ENDED_BY_IMAGE_LIMIT = "image_limit"  # the episode line's `ended_by`: --image-overflow stop ended it


def record_version(record: object) -> int:
    """The schema version a record was written with: its `schema_version`, 1 when it has none."""
    version = record.get("schema_version", 1) if isinstance(record, dict) else 1
    return version if isinstance(version, int) and not isinstance(version, bool) else -1


def unreadable_version(record: object) -> str | None:
    """Why a record's version cannot be read by this release (None when it can), for a one-line error."""
    version = record_version(record)
    if version in READABLE_VERSIONS:
        return None
    got = record.get("schema_version") if isinstance(record, dict) else None
    if version > SCHEMA_VERSION:
        return f"schema_version {version} is newer than this mapgpt reads ({SCHEMA_VERSION}); upgrade mapgpt"
    return f"schema_version {got!r} is not a version mapgpt wrote (it reads {', '.join(map(str, READABLE_VERSIONS))})"


# -- episodes.jsonl -------------------------------------------------------------------------------

JsonObject = dict[str, Any]  # an object whose keys are open (prompt sections, an agent's own fields)


class _StepLineRequired(TypedDict):
    step: Annotated[int, "the step's number, from 0"]
    viewpoint: Annotated[str, "the viewpoint the agent stood on when it decided"]
    action: Annotated[str, 'the chosen option without its label, e.g. "turn left to Place 3" or "stop"']
    action_label: Annotated[str | None, '"A", "B", ... when the agent chose among lettered options']
    moved_to: Annotated[list[str], "the viewpoints walked this step (several when planning jumps)"]
    parse_status: Annotated[
        str,
        '"ok"; "fallback:<reason>" when the reply had no valid action; "n/a" for agents without a model; '
        '"image_limit" when --image-overflow stop ended the episode; NavGPT: "max_iterations" when its limit '
        'stopped it, "invalid_id" / "invalid_tool" when its tool answered an unknown viewpoint ID or tool name',
    ]
    prompt: Annotated[JsonObject | None, "the prompt's sections by name (images referenced, not embedded)"]
    raw_reply: Annotated[str | None, "the model's reply as received"]
    thought: Annotated[str | None, "the reply's Thought"]
    plan: Annotated[str | None, "the reply's New Planning"]
    prompt_tokens: Annotated[int | None, "input tokens of the request"]
    completion_tokens: Annotated[int | None, "output tokens of the reply"]
    cost_usd: Annotated[float, "the request's cost in US dollars"]
    latency_s: Annotated[float, "seconds the request took"]
    cache_hit: Annotated[bool | None, "whether the response cache answered; null without a model"]
    retries: Annotated[int, "retries the request needed"]
    error: Annotated[str | None, "the API error that ended the episode"]


class _ModelCallRequired(TypedDict):
    request_sha256: Annotated[str, "sha256 of what the request asked (its messages and reply format, not the model)"]
    reply: Annotated[str, "the reply's text as received"]


class ModelCall(_ModelCallRequired, total=False):
    """One model call of a step, in order: what `mapgpt fork` answers the agent's calls with."""

    temperature: Annotated[float, "the sampling temperature; only when above 0"]


class StepLine(_StepLineRequired, total=False):
    """One StepRecord (agent/base.py) as an episode line holds it."""

    cached_prompt_tokens: Annotated[int | None, "of prompt_tokens, served from the provider's prompt cache"]
    reasoning_tokens: Annotated[int, "of completion_tokens, a reasoning model's hidden thinking; only when reported"]
    extra: Annotated[JsonObject, "the agent's own fields of this step (JSON values); only when it set some"]
    model_calls: Annotated[list[ModelCall], "every model call of the step, in order; absent when it asked none"]
    replayed: Annotated[bool, "true for a fork's step replayed from its parent's log (nothing was sent); only then"]


class _MetricsLineRequired(TypedDict):
    instr_id: Annotated[str, "the episode's id"]
    scan: Annotated[str, "the Matterport3D scan"]
    dataset: Annotated[str, "r2r or reverie"]
    nav_error: Annotated[float, "metres from the final viewpoint to the goal"]
    oracle_error: Annotated[float, "metres from the nearest viewpoint of the walk to the goal"]
    success: Annotated[int, "1 when the episode succeeded, else 0"]
    oracle_success: Annotated[int, "1 when the walk passed within the success distance, else 0"]
    spl: Annotated[float, "success weighted by path length, in [0, 1]"]
    trajectory_length: Annotated[float, "metres walked"]
    shortest_path_length: Annotated[float, "the reference length SPL divides by, in metres"]
    steps: Annotated[int, "moves between distinct viewpoints"]
    ndtw: Annotated[float, "normalized dynamic time warping, in [0, 1]"]
    sdtw: Annotated[float, "success weighted nDTW, in [0, 1]"]
    cls: Annotated[float, "coverage weighted by length score, in [0, 1]"]
    backtracked: Annotated[bool, "whether the walk returned to a viewpoint farther from the goal"]
    backtrack_corrected: Annotated[bool | None, "whether a backtracking walk then got closer; null otherwise"]
    final_viewpoint: Annotated[str, "where the agent stopped"]


class MetricsLine(_MetricsLineRequired, total=False):
    """The scores of one episode (eval/metrics.py's EpisodeMetrics)."""

    rgs: Annotated[int, "REVERIE remote grounding success: 1 when predObjId is the target; only for --grounding runs"]
    rgspl: Annotated[float, "RGS weighted by path length as SPL is, in [0, 1]; only for --grounding runs"]


class _TokensRequired(TypedDict):
    prompt: Annotated[int, "input tokens of the episode's requests"]
    completion: Annotated[int, "output tokens of its replies"]


class Tokens(_TokensRequired, total=False):
    """The token totals of one episode."""

    cached_prompt: Annotated[int, "of prompt, served from the provider's prompt cache"]
    reasoning: Annotated[int, "of completion, hidden reasoning; only when a model reported some"]


class ForkNote(TypedDict):
    """The run a forked episode branched from, and where."""

    parent_run: Annotated[str, "the parent run directory, as given to `mapgpt fork`"]
    parent_config_digest: Annotated[str, "the parent's config_digest"]
    at_step: Annotated[int, "the steps replayed from the parent before the fork's configuration decided (--at)"]


class _EpisodeRecordRequired(TypedDict):
    instr_id: Annotated[str, "the episode's id (path id and instruction index)"]
    scan: Annotated[str, "the Matterport3D scan"]
    dataset: Annotated[str, "r2r or reverie"]
    instruction: Annotated[str, "the instruction the agent followed"]
    agent: Annotated[str, "the agent's own name (the heuristic answers MapGPT's prompts, so it says mapgpt)"]
    status: Annotated[EpisodeStatus, "how the episode ended"]
    error: Annotated[str | None, "the API error that ended it"]
    trajectory: Annotated[
        list[tuple[str, float, float]], "[viewpoint, heading, elevation] of every position, radians, start first"
    ]
    metrics: Annotated[MetricsLine | None, "its scores; null when it could not be scored"]
    tokens: Annotated[Tokens, "token totals"]
    cost_usd: Annotated[float, "its requests' cost in US dollars"]
    retries: Annotated[int, "retries its requests needed"]
    duration_s: Annotated[float, "seconds the episode took"]
    steps: Annotated[list[StepLine], "its decisions, in order"]


class EpisodeRecord(_EpisodeRecordRequired, total=False):
    """One line of episodes.jsonl: a finished episode; the last line of an episode counts."""

    schema_version: Annotated[int, "the record's format; absent in version 1"]
    ended_by: Annotated[str, '"image_limit" when --image-overflow stop ended the episode; only then']
    fork: Annotated[ForkNote, "the parent run and fork step of a `mapgpt fork` episode; only then"]
    pred_obj_id: Annotated[
        int | None, "the object the agent named where it stopped (predObjId); null: none; only in --grounding runs"
    ]


# -- manifest.json --------------------------------------------------------------------------------


class _SelectionRequired(TypedDict):
    limit: Annotated[int | None, "--limit"]
    episodes: Annotated[list[str], "--episodes: the ids asked for"]


class Selection(_SelectionRequired, total=False):
    """Which episodes of the split the run was asked for."""

    count: Annotated[int, "how many episodes that selects"]
    shard: Annotated[str, "--shard, e.g. 2/4"]
    merged_shards: Annotated[list[str], "the shards `score --merge` read together (in memory, never written)"]


class AgentRecord(TypedDict):
    """The agent that ran, from the agent registry."""

    name: Annotated[str, "what --agent took"]
    options: Annotated[JsonObject, "all its options (--agent-option), defaults included"]
    package: Annotated[str, "the package that provided it"]
    version: Annotated[str, "that package's version"]


class ServerRecord(TypedDict):
    """The server a model run talked to (what --retry-failed reconnects to); never a key."""

    base_url: Annotated[str, "the Chat Completions base URL, without credentials"]
    api_key_env: Annotated[str, "the name of the environment variable holding the key"]


class FileRecord(TypedDict):
    """A file the run read, by path and content."""

    path: Annotated[str, "as given"]
    sha256: Annotated[str, "of its bytes"]


class CaptionsRecord(TypedDict):
    """How much of what a text agent is shown the captions file describes."""

    file: Annotated[str, "the captions file"]
    scans: Annotated[int, "scans of the run"]
    views: Annotated[int, "candidate views of their viewpoints"]
    covered: Annotated[int, "of those, the views the file describes"]


class RunIdentity(TypedDict, total=False):
    """The run's configuration: what a resume must repeat exactly; its hash names the default folder.

    Only the flags the agent reads are recorded; other keys may follow from new flags.
    """

    llm: Annotated[str, "the model, or the name of a built-in agent that needs none (the old format)"]
    agent: Annotated[str, "the agent, only when llm does not imply it"]
    agent_options: Annotated[JsonObject, "the agent's options that differ from their defaults; only then"]
    dataset: Annotated[str, "r2r or reverie"]
    split: Annotated[str, "the split"]
    max_steps: Annotated[int, "--max-steps"]
    seed: Annotated[int, "--seed"]
    grounding: Annotated[bool, "--grounding (REVERIE: name the target object at the stop); only when on"]
    objects: Annotated[str, "--objects, only when not the default of the dataset and split"]
    captions_file: Annotated[str | None, "--captions-file"]
    episodes_file_sha256: Annotated[str, "sha256 of --episodes-file, so other contents under one path are refused"]
    prompts_sha256: Annotated[str, "sha256 of --prompts-file, so an edited template is refused"]
    fork: Annotated[JsonObject, "a fork's parent_config_digest and at_step, so a resume forks the same way"]


class _ManifestRequired(TypedDict):
    toolkit: Annotated[str, 'always "mapgpt"']
    toolkit_version: Annotated[str, "the mapgpt version that started the run"]
    python: Annotated[str, "the Python version"]
    config: Annotated[RunIdentity, "the configuration a resume must repeat"]
    config_digest: Annotated[str, "a short hash of config"]
    selection: Annotated[Selection, "the episodes asked for"]
    dataset: Annotated[str, "r2r or reverie"]
    split: Annotated[str, "the split"]
    data_dir: Annotated[str, "the data folder the run read"]
    data_files: Annotated[dict[str, str], "sha256 of every data file read, by its path in the data folder"]
    started_at: Annotated[str, "when the run started (ISO 8601, UTC)"]


class Manifest(_ManifestRequired, total=False):
    """manifest.json: what ran, on which data, when."""

    schema_version: Annotated[int, "the file's format; absent in version 1"]
    model: Annotated[str | None, "the model name sent (a pinned snapshot), null for agents without a model"]
    agent: Annotated[AgentRecord, "the agent: name, all its options, package and version"]
    server: Annotated[ServerRecord, "the server of a model run"]
    finished_at: Annotated[str, "when the run finished; absent while unfinished or interrupted"]
    resumed_at: Annotated[list[str | None], "when each resume started"]
    captions: Annotated[CaptionsRecord, "captions coverage of a text run"]
    episodes_file: Annotated[FileRecord, "--episodes-file"]
    prompts: Annotated[FileRecord, "--prompts-file"]
    request: Annotated[JsonObject, "where each request parameter's fallback ladder ended"]
    fork: Annotated[ForkNote, "the run `mapgpt fork` branched from and the step it branched at; only for a fork"]


# -- summary.json ---------------------------------------------------------------------------------


class RetryRecord(TypedDict):
    """What a `--retry-failed` session did."""

    failed: Annotated[int, "episodes whose record had failed when the session started"]
    re_ran: Annotated[int, "of those, re-run and their new record written"]
    failed_again: Annotated[int, "of the re-run ones, those that failed again"]
    left: Annotated[int, "failed episodes not re-run yet"]
    unfinished_run: Annotated[int, "unfinished episodes the session ran"]


class _RunTotalsRequired(TypedDict):
    episodes_requested: Annotated[int, "episodes of the selection"]
    episodes_finished: Annotated[int, "of those, the finished ones"]
    stopped_by_cost_limit: Annotated[bool, "whether --cost-limit stopped new episodes"]
    api_errors: Annotated[int, "episodes ended by an API error"]
    parse_fallbacks: Annotated[int, "steps that took the paper's fallback"]
    parse_fallback_episodes: Annotated[int, "episodes with such a step"]
    retries: Annotated[int, "request retries"]
    prompt_tokens: Annotated[int, "input tokens"]
    completion_tokens: Annotated[int, "output tokens"]
    cost_usd: Annotated[float, "US dollars"]


class RunTotals(_RunTotalsRequired, total=False):
    """The run's own totals (summary.json's `run`)."""

    image_limit_episodes: Annotated[int, "episodes --image-overflow stop ended"]
    cached_prompt_tokens: Annotated[int, "of prompt_tokens, from the provider's prompt cache"]
    reasoning_tokens: Annotated[int, "of completion_tokens, hidden reasoning"]
    wall_time_s: Annotated[float, "seconds of the last session"]
    interrupted: Annotated[bool, "the session was interrupted (Ctrl-C); only then"]
    llm: Annotated[dict[str, int], "the client's counters: http_calls, cache_hits, rate_limited, ..."]
    retry: Annotated[RetryRecord, "what a --retry-failed session did"]
    request: Annotated[JsonObject, "where each request parameter's fallback ladder ended"]
    sweep: Annotated[str, "the sweep folder that ran it"]
    merged_shards: Annotated[list[str], "the shard run directories merged into it"]


class _RunSummaryRequired(TypedDict):
    episodes: Annotated[int, "scored episodes"]
    ne: Annotated[float | None, "navigation error, metres"]
    osr: Annotated[float | None, "oracle success rate, %"]
    sr: Annotated[float | None, "success rate, %"]
    spl: Annotated[float | None, "success weighted by path length, %"]
    ndtw: Annotated[float | None, "nDTW, %"]
    sdtw: Annotated[float | None, "SDTW, %"]
    cls: Annotated[float | None, "CLS, %"]
    tl: Annotated[float | None, "trajectory length, metres"]
    steps: Annotated[float | None, "moves per episode"]
    backtrack_ratio: Annotated[float | None, "episodes that backtracked, %"]
    backtrack_corrected_ratio: Annotated[float | None, "of those, the ones that corrected, %; null when none did"]
    run: Annotated[RunTotals, "the run's own totals"]


class RunSummary(_RunSummaryRequired, total=False):
    """summary.json: the benchmark scores of the finished episodes and the run's totals."""

    schema_version: Annotated[int, "the file's format; absent in version 1"]
    rgs: Annotated[float | None, "REVERIE remote grounding success, %; only for --grounding runs"]
    rgspl: Annotated[float | None, "RGS weighted by path length, %; only for --grounding runs"]
