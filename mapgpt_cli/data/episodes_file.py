"""`--episodes-file FILE`: the episodes of an R2R-format annotation file, or instruction ids selecting within a split.

An annotation file is a JSON list of trajectories laid out as R2R's and DUET's processed files
(and MapGPT's released `MapGPT_72_scenes_processed.json`): `scan`, `path_id`, `path`, `heading`,
`instructions` (`instr_encodings` and other keys are ignored). Each instruction j becomes the
episode `<path_id>_<j>`, as the official loader names it, with the last viewpoint of `path` as
its goal. A JSON list of strings is a list of instruction ids instead (`["4332_0", ...]`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mapgpt_cli.data.episodes import DEFAULT_SUBSET_SEED, Episode, expand_records, load_episodes
from mapgpt_cli.data.jsonio import read_json
from mapgpt_cli.data.paths import connectivity_file
from mapgpt_cli.errors import DataError

FILE_SPLIT = "episodes-file"  # the split a run over an annotation file records
REQUIRED_KEYS = ("scan", "path_id", "path", "heading", "instructions")


@dataclass(frozen=True)
class EpisodesFile:
    """What an --episodes-file holds: its own episodes (annotations) or ids to pick from a split."""

    path: Path
    sha256: str
    episodes: tuple[Episode, ...] = ()  # an annotation file
    instr_ids: tuple[str, ...] = ()  # a list of instruction ids

    @property
    def is_annotations(self) -> bool:
        return not self.instr_ids


def file_digest(path: Path) -> str:
    """sha256 of the file's bytes, which a resume and `mapgpt score` compare with the manifest's."""
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as exc:
        raise DataError(f"--episodes-file {path} cannot be read ({exc})") from None


def _item_name(index: int, item: Mapping[str, Any]) -> str:
    return f"item {index}" + (f" (path_id {item['path_id']})" if "path_id" in item else "")


def _check_item(path: Path, data_dir: Path, index: int, item: Any) -> None:
    """One line naming the file and the item for the first thing wrong with an annotation item."""
    where = f"--episodes-file {path}: item {index}"
    if not isinstance(item, dict):
        raise DataError(f"{where} is {type(item).__name__}, expected an object with {', '.join(REQUIRED_KEYS)}")
    where = f"--episodes-file {path}: {_item_name(index, item)}"
    missing = [key for key in REQUIRED_KEYS if key not in item]
    if missing:
        raise DataError(f"{where} has no {', '.join(repr(k) for k in missing)}")
    trajectory = item["path"]
    if not isinstance(trajectory, list) or not trajectory or not all(isinstance(vp, str) for vp in trajectory):
        raise DataError(f"{where}: 'path' must be a non-empty list of viewpoint ids")
    instructions = item["instructions"]
    if not isinstance(instructions, list) or not instructions or not all(isinstance(t, str) for t in instructions):
        raise DataError(f"{where}: 'instructions' must be a non-empty list of strings")
    heading = item["heading"]
    if isinstance(heading, bool) or not isinstance(heading, (int, float)):
        raise DataError(f"{where}: 'heading' must be a number of radians, got {heading!r}")
    if isinstance(item["path_id"], bool) or not isinstance(item["path_id"], (int, str)):
        raise DataError(f"{where}: 'path_id' must be a number or a string, got {item['path_id']!r}")
    scan = item["scan"]
    if not isinstance(scan, str) or not connectivity_file(data_dir, scan).exists():
        raise DataError(
            f"{where} names scan {scan!r}, which the data folder {data_dir} has no connectivity file for; "
            "check the file or --data-dir"
        )


def read_episodes_file(path: Path, data_dir: Path) -> EpisodesFile:
    """Read an --episodes-file; anything malformed raises one DataError line naming the file and the item."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"--episodes-file {path} does not exist; give an R2R-format annotation file or a list of ids")
    records = read_json(path, "--episodes-file")
    if not isinstance(records, list) or not records:
        raise DataError(
            f"--episodes-file {path} must hold a non-empty JSON list of episodes (scan, path_id, path, heading, "
            'instructions) or of instruction ids ("4332_0")'
        )
    digest = file_digest(path)
    if isinstance(records[0], str):  # a list of ids, as its first item says
        stray = next((k for k, r in enumerate(records) if not isinstance(r, str) or not r.strip()), None)
        if stray is not None:
            raise DataError(
                f'--episodes-file {path}: item {stray} is {records[stray]!r}, expected an instruction id like "4332_0"'
            )
        return EpisodesFile(path=path, sha256=digest, instr_ids=tuple(records))
    for index, item in enumerate(records):
        _check_item(path, data_dir, index, item)
    episodes = expand_records(records, data_dir, "r2r", path)
    seen: dict[str, None] = {}
    for ep in episodes:
        if ep.instr_id in seen:
            raise DataError(f"--episodes-file {path}: path_id {ep.path_id} appears twice (instruction {ep.instr_id})")
        seen[ep.instr_id] = None
    return EpisodesFile(path=path, sha256=digest, episodes=tuple(episodes))


def recorded_episodes(manifest: Mapping[str, Any], data_dir: Path) -> list[Episode]:
    """The episodes a run's manifest was made on: its --episodes-file (checked against the recorded sha256), or its split."""
    recorded = manifest.get("episodes_file")
    if isinstance(recorded, Mapping):
        path = Path(str(recorded.get("path")))
        if not path.is_file():
            raise DataError(
                f"the run was made on --episodes-file {path}, which is missing; put the file back to score or replay it"
            )
        source = read_episodes_file(path, data_dir)
        if source.sha256 != recorded.get("sha256"):
            raise DataError(
                f"--episodes-file {path} has changed since the run was made (sha256 differs); "
                "restore the file the run was made on"
            )
        return list(source.episodes)
    seed = int((manifest.get("config") or {}).get("subset_seed", DEFAULT_SUBSET_SEED))
    return load_episodes(data_dir, str(manifest.get("dataset") or "r2r"), str(manifest.get("split")), seed=seed)
