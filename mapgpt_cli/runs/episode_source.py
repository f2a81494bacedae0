"""Which episodes a run is over: a split (narrowed by --episodes / --limit / --shard) or an --episodes-file."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from mapgpt_cli.config import Dataset, RunConfig
from mapgpt_cli.data.episodes import Episode, load_episodes, select_episodes
from mapgpt_cli.data.episodes_file import FILE_SPLIT, EpisodesFile, read_episodes_file
from mapgpt_cli.data.jsonio import read_json
from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.runs.shards import parse_shard

DEFAULT_SPLIT = "demo"  # RunConfig.split's default: what `--split` is when not given


def _json_kind(value: object) -> str:
    return {dict: "object", str: "string", bool: "boolean", type(None): "null"}.get(type(value), "number")


def resolve_episodes_file(config: RunConfig) -> RunConfig:
    """--episodes-file made explicit: a list of ids becomes `episode_ids`; an annotation file sets the split.

    An annotation file holds the run's episodes, so a `--split` of its own would have no meaning: it
    is refused. Applying this twice changes nothing (a resumed or retried run passes through again).
    """
    if config.episodes_file is None:
        return config
    path = Path(config.episodes_file).expanduser()
    if path.is_dir():
        raise ConfigError(f"--episodes-file {path} is a folder; give an R2R-format annotation file or a list of ids")
    if not path.is_file():
        raise ConfigError(f"--episodes-file {path} does not exist; give an R2R-format annotation file or a list of ids")
    records = read_json(path, "--episodes-file")
    if isinstance(records, list) and not records:
        # Checked before anything else: an empty list must never fall back to the whole split.
        raise DataError(
            f"--episodes-file {path} is an empty list; give instruction ids or episodes, "
            "or leave --episodes-file out to run the whole split"
        )
    if not isinstance(records, list) or not isinstance(records[0], (str, dict)):
        found = (
            f"a list of {type(records[0]).__name__}" if isinstance(records, list) else f"a JSON {_json_kind(records)}"
        )
        raise DataError(
            f"--episodes-file {path} holds {found}; give a JSON list of instruction ids or an R2R-format "
            "annotation file (a list of episodes with scan, path_id, path, heading, instructions)"
        )
    if isinstance(records[0], str):
        records = read_episodes_file(path, Path()).instr_ids  # checks that every item is an id
        if config.episode_ids:
            raise ConfigError("--episodes-file holds instruction ids; give them there or in --episodes, not both")
        return replace(config, episode_ids=tuple(records), episodes_file=None)
    if config.split not in (DEFAULT_SPLIT, FILE_SPLIT):
        raise ConfigError(
            f"--episodes-file {path} holds its own episodes; drop --split {config.split} "
            "(a JSON list of instruction ids selects within --split instead)"
        )
    if config.dataset is not Dataset.R2R:
        raise ConfigError(f"--episodes-file {path} holds R2R-format episodes; drop --dataset {config.dataset}")
    # Absolute, so the run's identity names one file wherever the command is run from.
    return replace(config, split=FILE_SPLIT, episodes_file=path.resolve())


def select_run_episodes(config: RunConfig, data_dir: Path) -> tuple[list[Episode], EpisodesFile | None]:
    """The episodes `config` selects (after resolve_episodes_file), and the annotation file they come from."""
    source = None
    if config.episodes_file is not None:
        source = read_episodes_file(config.episodes_file, data_dir)
        if not source.is_annotations:
            raise DataError(f"--episodes-file {config.episodes_file} changed while the run was starting; run again")
        episodes = list(source.episodes)
    else:
        episodes = load_episodes(data_dir, config.dataset.value, config.split, seed=config.subset_seed)
    episodes = select_episodes(episodes, list(config.episode_ids) or None, config.limit)
    if config.shard is not None:
        episodes = parse_shard(config.shard).select(episodes)
    return episodes, source
