"""Finding things in run directories: the run that holds an episode, its line, the data it used."""

from __future__ import annotations

import warnings
from pathlib import Path

from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.data.episodes_file import recorded_episodes
from mapgpt_cli.data.paths import DEMO_SPLIT, resolve_data_dir
from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.records import EpisodeRecord, Manifest
from mapgpt_cli.runs.store import EPISODES, MANIFEST, LoadedRun, RunFileWarning, load_run

DEFAULT_RUNS_ROOT = Path("runs")  # where `mapgpt run` puts run directories by default, relative to the cwd


def load_run_quietly(run_dir: Path) -> tuple[LoadedRun, tuple[str, ...]]:
    """load_run, with its warnings (a torn last line, unreadable lines) turned into notes for the CLI to print."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RunFileWarning)
        run = load_run(run_dir)
    return run, tuple(str(w.message) for w in caught if issubclass(w.category, RunFileWarning))


def _mentions(run_dir: Path, instr_id: str) -> bool:
    """Cheap pre-check before parsing a whole episodes.jsonl: does the id appear in it at all?"""
    try:
        return f'"{instr_id}"'.encode() in (run_dir / EPISODES).read_bytes()
    except OSError:
        return False


def find_run_with_episode(instr_id: str, runs_root: Path = DEFAULT_RUNS_ROOT) -> Path:
    """The most recently modified run directory under `runs_root` that holds the episode."""
    if not runs_root.is_dir():
        raise ConfigError(f"no --run given and there is no {runs_root}/ folder here to search; pass --run DIR")

    def modified(run_dir: Path) -> float:
        stamps = [p.stat().st_mtime for p in (run_dir / EPISODES, run_dir / MANIFEST, run_dir) if p.exists()]
        return max(stamps)

    runs = [p for p in runs_root.iterdir() if p.is_dir() and (p / MANIFEST).is_file()]
    for run_dir in sorted(runs, key=modified, reverse=True):
        if _mentions(run_dir, instr_id):
            run, _ = load_run_quietly(run_dir)
            if any(line.get("instr_id") == instr_id for line in run.episodes):
                return run_dir
    raise ConfigError(
        f"none of the {len(runs)} run directories under {runs_root} holds episode {instr_id}; pass --run DIR"
    )


def episode_line(run: LoadedRun, instr_id: str) -> EpisodeRecord:
    """The line of one episode in a loaded run; an unknown id says how many episodes the run has."""
    for line in run.episodes:
        if line.get("instr_id") == instr_id:
            return line
    bad = next((line for line in run.unreadable if line.instr_id == instr_id), None)
    if bad is not None:
        raise DataError(
            f"episode {instr_id}: line {bad.number} of {run.path / EPISODES} cannot be read; "
            "`mapgpt run` resuming the run moves it aside and runs the episode again"
        )
    count = len(run.episodes)
    examples = ", ".join(str(line.get("instr_id")) for line in run.episodes[:3])
    hint = f" (for example {examples})" if examples else ""
    raise DataError(
        f"episode {instr_id} is not in run {run.path}, which has {count} episode{'s' if count != 1 else ''}{hint}"
    )


def run_data_dir(manifest: Manifest, run_dir: Path, data_dir: Path | None) -> Path:
    """The data folder to replay with: --data-dir, the packaged demo house, or the manifest's folder."""
    split = manifest.get("split")
    if data_dir is not None:
        return resolve_data_dir(data_dir, split=split)
    if split == DEMO_SPLIT:
        return resolve_data_dir(None, split=split)
    recorded = manifest.get("data_dir")
    if not recorded:
        raise DataError(f"run {run_dir} does not record its data folder; pass --data-dir")
    if not Path(recorded).is_dir():
        raise DataError(
            f"run {run_dir} was made with data folder {recorded}, which does not exist here; pass --data-dir"
        )
    return resolve_data_dir(recorded, split=split)


def run_episodes(run: LoadedRun, data_dir: Path | None) -> tuple[Path, list[Episode]]:
    """The data folder a run used and its episodes: its split (with its subset seed) or its --episodes-file."""
    manifest = run.manifest
    dataset, split = manifest.get("dataset"), manifest.get("split")
    if not dataset or not split:
        raise DataError(f"the manifest of run {run.path} names no dataset or split; it was not written by mapgpt")
    folder = run_data_dir(manifest, run.path, data_dir)
    return folder, recorded_episodes(manifest, folder)
