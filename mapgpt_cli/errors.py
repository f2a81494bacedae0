"""Errors a user can act on. The CLI prints them as one line and exits non-zero."""

from __future__ import annotations

import difflib
import errno
import os
from collections.abc import Iterable
from pathlib import Path


def did_you_mean(value: str, choices: Iterable[str]) -> str:
    """' (did you mean X?)' naming the closest choice to a misspelled value, '' when none is close."""
    close = difflib.get_close_matches(value, [str(c) for c in choices], n=1, cutoff=0.6)
    return f" (did you mean {close[0]}?)" if close else ""


class MapgptError(Exception):
    """Base class: the message names the problem and, where possible, what to do."""

    exit_code: int = 1


class DataError(MapgptError):
    """Missing, unknown or corrupt data (data folder, split, scan, episode, file)."""


class TrajectoryError(MapgptError):
    """A trajectory that cannot be scored: unknown viewpoint, jump, wrong start."""


class ConfigError(MapgptError):
    """Bad flags or an incompatible run directory."""


class LLMError(MapgptError):
    """The model server failed in a way retries did not fix; the episode records it and the run goes on."""


class FatalLLMError(LLMError):
    """A model failure every later request would repeat (refused key, wrong URL, read-only cache miss): the run stops."""


def cannot_write(path: Path, exc: OSError) -> ConfigError:
    """'cannot write PATH: <why>' for a failed write or mkdir, naming the folder or file in the way."""
    folder = ancestor = Path(path).parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        why = f"{ancestor} is a file, not a folder"
    elif ancestor != folder and isinstance(exc, FileNotFoundError):
        why = f"folder {folder} does not exist"
    else:
        why = exc.strerror or str(exc)
    return ConfigError(f"cannot write {path}: {why}")


def require_folder_of(path: Path) -> None:
    """Refuse, before any work is done, a path whose folder is missing or is a file (the line `cannot_write` gives)."""
    if not Path(path).parent.is_dir():
        raise cannot_write(path, FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT), str(path)))
