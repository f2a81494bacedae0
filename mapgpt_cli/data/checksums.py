"""The sha256 manifest shipped in the package (checksums.json) and checking a file against it.

No network here: `mapgpt data check` needs only this module, not the downloader's HTTP client.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from mapgpt_cli.errors import DataError

MANIFEST_NAME = "checksums.json"
PART_SUFFIX = ".part"  # an interrupted download: `<file>.part` (a folder of per-viewpoint files for bbox)


@dataclass(frozen=True)
class FileChecksum:
    """Expected content of one data file."""

    sha256: str
    size_bytes: int


def load_manifest(path: Path | None = None) -> dict[str, FileChecksum]:
    """Relative path -> expected checksum, from the packaged checksums.json (or `path`)."""
    try:
        if path is None:
            text = resources.files("mapgpt_cli.data").joinpath(MANIFEST_NAME).read_text(encoding="utf-8")
        else:
            text = Path(path).read_text(encoding="utf-8")
        files = json.loads(text)["files"]
        return {rel: FileChecksum(str(e["sha256"]), int(e["size"])) for rel, e in files.items()}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        where = path or f"mapgpt_cli/data/{MANIFEST_NAME}"
        raise DataError(
            f"checksum manifest {where} cannot be read ({type(exc).__name__}: {exc}); reinstall mapgpt-cli"
        ) from None


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def file_matches(path: Path, expected: FileChecksum) -> bool:
    """True when the file exists with the expected size and sha256."""
    try:
        if not path.is_file() or path.stat().st_size != expected.size_bytes:
            return False
        return sha256_file(path) == expected.sha256
    except OSError:
        return False
