"""The real inference server these tests drive: llama-cpp-python's, started by scripts/llama_server.sh.

`.ci/run` starts it and sets MAPGPT_LLAMA_URL (and MAPGPT_REQUIRE_LLAMA=1, so that a server that
did not come up fails the tests instead of skipping them). Without it they skip with one reason.
"""

from __future__ import annotations

import os

import httpx
import pytest

URL_ENV = "MAPGPT_LLAMA_URL"
REQUIRE_ENV = "MAPGPT_REQUIRE_LLAMA"
REASON = f"needs a real llama-cpp-python server: `scripts/llama_server.sh start` and ${URL_ENV}=<its base URL>"


@pytest.fixture(scope="session")
def llama_url() -> str:
    url = os.environ.get(URL_ENV, "").strip().rstrip("/")
    required = os.environ.get(REQUIRE_ENV, "") not in ("", "0")
    if not url:
        if required:
            pytest.fail(f"${URL_ENV} is not set and ${REQUIRE_ENV} is: {REASON}")
        pytest.skip(REASON)
    try:
        httpx.get(f"{url}/models", timeout=10).raise_for_status()
    except httpx.HTTPError as exc:
        message = f"the llama-cpp-python server at {url} does not answer ({exc}): {REASON}"
        if required:
            pytest.fail(message)
        pytest.skip(message)
    return url


PYTHON_ENV = "MAPGPT_LLAMA_PYTHON"


@pytest.fixture(scope="session")
def llama_python(llama_url: str) -> str:
    """The Python that has llama-cpp-python (for a second server of the tests' own); .ci/run sets it."""
    python = os.environ.get(PYTHON_ENV, "").strip()
    if not python:
        message = f"${PYTHON_ENV} (the Python scripts/llama_server.sh installed llama-cpp-python into) is not set"
        if os.environ.get(REQUIRE_ENV, "") not in ("", "0"):
            pytest.fail(message)
        pytest.skip(message)
    return python
