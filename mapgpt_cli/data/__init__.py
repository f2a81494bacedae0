"""The data folder: where it is, episodes and splits, object names, checking and downloading it.

What other layers and users may import from `mapgpt_cli.data`; names load on first use, so
importing the package stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mapgpt_cli._lazy import lazy_exports

if TYPE_CHECKING:
    from mapgpt_cli.data.check import DataReport as DataReport
    from mapgpt_cli.data.check import SplitReport as SplitReport
    from mapgpt_cli.data.check import check_data as check_data
    from mapgpt_cli.data.download import DownloadReport as DownloadReport
    from mapgpt_cli.data.download import download_data as download_data
    from mapgpt_cli.data.episodes import DEFAULT_SUBSET_SEED as DEFAULT_SUBSET_SEED
    from mapgpt_cli.data.episodes import Episode as Episode
    from mapgpt_cli.data.episodes import available_splits as available_splits
    from mapgpt_cli.data.episodes import load_episodes as load_episodes
    from mapgpt_cli.data.episodes import select_episodes as select_episodes
    from mapgpt_cli.data.jsonio import read_json as read_json
    from mapgpt_cli.data.manifest import FileChecksum as FileChecksum
    from mapgpt_cli.data.manifest import load_manifest as load_manifest
    from mapgpt_cli.data.objects import objects_at as objects_at
    from mapgpt_cli.data.objects import readable_name as readable_name
    from mapgpt_cli.data.paths import DEMO_DATA_DIR as DEMO_DATA_DIR
    from mapgpt_cli.data.paths import DEMO_SPLIT as DEMO_SPLIT
    from mapgpt_cli.data.paths import resolve_data_dir as resolve_data_dir
    from mapgpt_cli.data.sources import GROUPS as GROUPS
    from mapgpt_cli.data.sources import plan_download as plan_download
    from mapgpt_cli.data.transfer import ProgressEvent as ProgressEvent

_EXPORTS = {
    "DEFAULT_SUBSET_SEED": "mapgpt_cli.data.episodes",
    "DEMO_DATA_DIR": "mapgpt_cli.data.paths",
    "DEMO_SPLIT": "mapgpt_cli.data.paths",
    "DataReport": "mapgpt_cli.data.check",
    "DownloadReport": "mapgpt_cli.data.download",
    "Episode": "mapgpt_cli.data.episodes",
    "FileChecksum": "mapgpt_cli.data.manifest",
    "GROUPS": "mapgpt_cli.data.sources",
    "ProgressEvent": "mapgpt_cli.data.transfer",
    "SplitReport": "mapgpt_cli.data.check",
    "available_splits": "mapgpt_cli.data.episodes",
    "check_data": "mapgpt_cli.data.check",
    "download_data": "mapgpt_cli.data.download",
    "load_episodes": "mapgpt_cli.data.episodes",
    "load_manifest": "mapgpt_cli.data.manifest",
    "objects_at": "mapgpt_cli.data.objects",
    "plan_download": "mapgpt_cli.data.sources",
    "read_json": "mapgpt_cli.data.jsonio",
    "readable_name": "mapgpt_cli.data.objects",
    "resolve_data_dir": "mapgpt_cli.data.paths",
    "select_episodes": "mapgpt_cli.data.episodes",
}

__all__ = [
    "DEFAULT_SUBSET_SEED",
    "DEMO_DATA_DIR",
    "DEMO_SPLIT",
    "DataReport",
    "DownloadReport",
    "Episode",
    "FileChecksum",
    "GROUPS",
    "ProgressEvent",
    "SplitReport",
    "available_splits",
    "check_data",
    "download_data",
    "load_episodes",
    "load_manifest",
    "objects_at",
    "plan_download",
    "read_json",
    "readable_name",
    "resolve_data_dir",
    "select_episodes",
]

__getattr__ = lazy_exports(__name__, _EXPORTS)
