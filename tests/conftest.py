"""Shared fixtures: the real data folder and the golden references beside the repo.

Without them (a fresh clone outside the project folder) every test that needs them is skipped
with one reason; CI sets MAPGPT_REQUIRE_DATA=1 so that a missing folder fails instead.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import platformdirs
import pytest

REPO = Path(__file__).resolve().parents[1]
REQUIRE_DATA_ENV = "MAPGPT_REQUIRE_DATA"
MISSING_REASON = (
    "needs the real data and golden references (../shared beside the repo, or MAPGPT_DATA and "
    "MAPGPT_SHARED; `mapgpt data download` fetches the data)"
)


def pytest_configure(config: pytest.Config) -> None:
    """Give the session a response cache of its own: a model run without --cache-dir must not read
    replies an earlier session left in the user's cache (a second run of the suite would see cache
    hits where the first saw requests), nor leave any there. The compiled render kernels stay in
    the user's cache, so numba compiles them once per machine, not once per session."""
    os.environ.setdefault("NUMBA_CACHE_DIR", str(Path(platformdirs.user_cache_dir("mapgpt")) / "numba"))
    session_cache = tempfile.mkdtemp(prefix="mapgpt-tests-cache-")
    os.environ["XDG_CACHE_HOME"] = session_cache
    config.add_cleanup(lambda: shutil.rmtree(session_cache, ignore_errors=True))


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """`-n auto` (pyproject's default): half as many workers again as cores, or MAPGPT_TEST_WORKERS.

    Much of the suite waits (servers' scripted latency, rate-limit pacing, processes being killed
    and restarted): a third worker on two cores runs other tests in those waits. Measured on 2 idle
    cores (tests/README.md): 2 workers 3 min 28 s, 3 workers 2 min 44 s, 4 workers 3 min 21 s."""
    override = os.environ.get("MAPGPT_TEST_WORKERS", "").strip()
    if override.isdigit() and int(override) > 0:
        return int(override)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return cores + (cores + 1) // 2


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The real-server tests first: they wait minutes on a CPU-bound model, so that under pytest-xdist
    the rest of the suite runs beside them rather than after them. Each file keeps its own order."""
    items.sort(key=lambda item: not item.nodeid.startswith("tests/realserver/"))


def _shared() -> Path:
    return Path(os.environ.get("MAPGPT_SHARED", REPO.parent / "shared"))


def require_shared(path: Path, present: bool) -> Path:
    """The path when present; else skip (or fail where MAPGPT_REQUIRE_DATA=1) with one reason."""
    if present:
        return path
    if os.environ.get(REQUIRE_DATA_ENV, "") not in ("", "0"):
        pytest.fail(f"{path} is missing and {REQUIRE_DATA_ENV} is set: {MISSING_REASON}")
    pytest.skip(MISSING_REASON)


@pytest.fixture(scope="session")
def data_dir() -> Path:
    path = Path(os.environ.get("MAPGPT_DATA") or _shared() / "data")
    return require_shared(path, (path / "connectivity").is_dir())


@pytest.fixture(scope="session")
def golden_dir() -> Path:
    path = _shared() / "golden"
    return require_shared(path, path.is_dir())


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """One line per skip reason with its count (`-q` would hide them): a newcomer sees why tests skipped."""
    reasons: dict[str, int] = {}
    for report in terminalreporter.stats.get("skipped", []):
        longrepr = report.longrepr
        reason = longrepr[2] if isinstance(longrepr, tuple) else str(longrepr)
        reason = reason.removeprefix("Skipped: ")
        reasons[reason] = reasons.get(reason, 0) + 1
    for reason, count in sorted(reasons.items(), key=lambda item: -item[1]):
        terminalreporter.write_line(f"{count} skipped: {reason}")
