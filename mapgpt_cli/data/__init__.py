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
    from mapgpt_cli.data.checksums import FileChecksum as FileChecksum
    from mapgpt_cli.data.checksums import load_manifest as load_manifest
    from mapgpt_cli.data.download import DownloadReport as DownloadReport
    from mapgpt_cli.data.download import download_data as download_data
    from mapgpt_cli.data.episodes import DEFAULT_SUBSET_SEED as DEFAULT_SUBSET_SEED
    from mapgpt_cli.data.episodes import Episode as Episode
    from mapgpt_cli.data.episodes import available_splits as available_splits
    from mapgpt_cli.data.episodes import load_episodes as load_episodes
    from mapgpt_cli.data.episodes import select_episodes as select_episodes
    from mapgpt_cli.data.jsonio import read_json as read_json
    from mapgpt_cli.data.objects import objects_at as objects_at
    from mapgpt_cli.data.objects import readable_name as readable_name
    from mapgpt_cli.data.paths import DEMO_DATA_DIR as DEMO_DATA_DIR
    from mapgpt_cli.data.paths import DEMO_SPLIT as DEMO_SPLIT
    from mapgpt_cli.data.paths import resolve_data_dir as resolve_data_dir
    from mapgpt_cli.data.sources import GROUPS as GROUPS
    from mapgpt_cli.data.sources import plan_download as plan_download
    from mapgpt_cli.data.transfer import ProgressEvent as ProgressEvent

__getattr__ = lazy_exports(__name__)
