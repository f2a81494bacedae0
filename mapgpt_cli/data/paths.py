"""Where the data folder is: --data-dir, else $MAPGPT_DATA, else a per-user data folder."""

from __future__ import annotations

import os
from pathlib import Path

import platformdirs

from mapgpt_cli.errors import DataError

ENV_VAR = "MAPGPT_DATA"
# The embedded demo house ships inside the package, laid out like a real data folder.
DEMO_DATA_DIR = Path(__file__).resolve().parent / "demo"
DEMO_SPLIT = "demo"
DEMO_SCAN = "demo_house"  # the demo house's one scan: naming it finds the demo data like --split demo


def default_data_dir() -> Path:
    """The per-user data folder that `mapgpt data download` fills by default."""
    return Path(platformdirs.user_data_dir("mapgpt", appauthor=False))


def resolve_data_dir(
    data_dir: Path | str | None = None, *, split: str | None = None, scan: str | None = None, must_exist: bool = True
) -> Path:
    """Pick the data folder: the demo house for `--split demo` or scan demo_house, else the flag, the environment or the user default."""
    if (split == DEMO_SPLIT or scan == DEMO_SCAN) and data_dir is None:
        return DEMO_DATA_DIR
    if data_dir is not None:
        path, source = Path(data_dir), "--data-dir"
    elif os.environ.get(ENV_VAR):
        path, source = Path(os.environ[ENV_VAR]), f"${ENV_VAR}"
    else:
        path, source = default_data_dir(), "the default data folder"
    path = path.expanduser()
    if must_exist and not path.is_dir():
        raise DataError(
            f"data folder {path} (from {source}) does not exist; "
            f"run `mapgpt data download` or point --data-dir / ${ENV_VAR} at it"
        )
    if must_exist and not (path / "connectivity").is_dir():
        raise DataError(
            f"data folder {path} (from {source}) has no connectivity/ folder; "
            "run `mapgpt data download --dest` there or point --data-dir at a complete data folder"
        )
    return path


def connectivity_file(data_dir: Path, scan: str) -> Path:
    return data_dir / "connectivity" / f"{scan}_connectivity.json"


def bbox_file(data_dir: Path, scan: str) -> Path:
    return data_dir / "REVERIE" / "bbox" / f"{scan}.json"
