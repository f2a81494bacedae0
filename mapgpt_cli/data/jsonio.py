"""Reading JSON files with errors that name the file instead of a traceback."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mapgpt_cli.errors import DataError


def read_json(path: Path, what: str = "file") -> Any:
    """Parse a JSON file; a missing, unreadable or corrupt file raises DataError naming it."""
    try:
        with open(path, "rb") as handle:
            return json.load(handle)
    except FileNotFoundError:
        raise DataError(f"{what} {path} is missing") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{what} {path} cannot be read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise DataError(
            f"{what} {path} is not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg}); "
            "it may be truncated or corrupt"
        ) from None
