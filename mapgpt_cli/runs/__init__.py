"""Run directories: the store, the scheduler of K episodes, scoring a run, finding the run of an episode.

What other layers and users may import from `mapgpt_cli.runs`; names load on first use, so
importing the package stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mapgpt_cli._lazy import lazy_exports

if TYPE_CHECKING:
    from mapgpt_cli.runs.execute import RunResult as RunResult
    from mapgpt_cli.runs.execute import execute_run as execute_run
    from mapgpt_cli.runs.lookup import DEFAULT_RUNS_ROOT as DEFAULT_RUNS_ROOT
    from mapgpt_cli.runs.lookup import find_run_with_episode as find_run_with_episode
    from mapgpt_cli.runs.runner import RunProgress as RunProgress
    from mapgpt_cli.runs.runner import run_episodes as run_episodes
    from mapgpt_cli.runs.scoring import score_path as score_path
    from mapgpt_cli.runs.scoring import score_run as score_run
    from mapgpt_cli.runs.store import LoadedRun as LoadedRun
    from mapgpt_cli.runs.store import RunStore as RunStore
    from mapgpt_cli.runs.store import TornLineWarning as TornLineWarning
    from mapgpt_cli.runs.store import load_run as load_run
    from mapgpt_cli.runs.store import read_manifest as read_manifest

__getattr__ = lazy_exports(__name__)
