"""Streaming one URL into a file over HTTP: resuming `.part` files with Range, retrying with tenacity.

A refusal worth retrying (429, 503, ...) waits for its Retry-After (seconds or an HTTP date,
capped), a broken-off transfer resumes at once; a server that cannot be reached at all is a
DataError, anything else a FileFailure of that one file.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, TypeVar

import httpx
from tenacity import RetryCallState, Retrying, retry_if_exception_type, stop_after_attempt

from mapgpt_cli.data.sources import MATTERPORT_REPO, MIRROR_ENV, REVERIE_REPO
from mapgpt_cli.errors import DataError
from mapgpt_cli.http_headers import retry_after_from


@dataclass(frozen=True)
class ProgressEvent:
    """A step of one file's download, for a progress display; `unit` is "B" or "viewpoints"."""

    rel_path: str
    kind: Literal["start", "advance", "restart", "finish"]
    completed: int
    total: int | None
    unit: str
    status: str | None = None  # set on "finish": skipped, downloaded, resumed or failed


ProgressCallback = Callable[[ProgressEvent], None]


class FileFailure(Exception):
    """This file cannot be fetched now; the others can still be tried."""


class Interrupted(FileFailure):
    """The transfer broke off after the retries; the partial file is kept for the next run."""


# -- transfer ------------------------------------------------------------------------

_RETRY_STATUS = {408, 425, 429, 500, 502, 503, 504}
MAX_RETRY_AFTER_S = 30.0  # a longer Retry-After is cut short: the next try simply gets refused again
_T = TypeVar("_T")


def _network_error(url: str, exc: Exception) -> DataError:
    return DataError(
        f"cannot connect for {url} ({type(exc).__name__}: {exc}); check the network connection, "
        f"or pass --mirror URL (or set ${MIRROR_ENV}) to a reachable copy of the upstream files"
    )


def _http_failure(url: str, response: httpx.Response) -> FileFailure:
    hint = (
        "the file may have moved upstream; pass --mirror URL (or set "
        f"${MIRROR_ENV}) to a copy laid out as BASE/{MATTERPORT_REPO}/... and BASE/{REVERIE_REPO}/..."
        if response.status_code in (403, 404, 410)
        else "the server failed; try again later"
    )
    return FileFailure(f"{url} answered HTTP {response.status_code} {response.reason_phrase}; {hint}")


class _RetryableStatus(Exception):
    """A refusal worth another try (429, 503, ...); `wait_s` is the server's Retry-After, if any."""

    def __init__(self, response: httpx.Response) -> None:
        super().__init__(f"HTTP {response.status_code}")
        self.response = response
        self.wait_s = retry_after_from(response.headers)


def _wait_before_retry(state: RetryCallState) -> float:
    """Honour Retry-After (seconds or an HTTP date, capped), else wait a little longer after each refusal.

    A broken-off transfer is tried again at once: it resumes where it stopped.
    """
    exc = state.outcome.exception() if state.outcome is not None else None
    if isinstance(exc, _RetryableStatus):
        if exc.wait_s is not None:
            return min(exc.wait_s, MAX_RETRY_AFTER_S)
        return float(min(state.attempt_number, 5))
    return 0.0


def _content_range_start(response: httpx.Response) -> int | None:
    match = re.match(r"^\s*bytes\s+(\d+)-", response.headers.get("content-range", ""))
    return int(match.group(1)) if match else None


class Transfer:
    """Streams URLs into files over one HTTP client, resuming `.part` files with Range."""

    def __init__(self, client: httpx.Client, emit: ProgressCallback, retries: int) -> None:
        self.client = client
        self.emit = emit
        self.retries = retries

    def _retrying(self, url: str, attempt: Callable[[], _T], interrupted: Callable[[httpx.TransportError], str]) -> _T:
        """`attempt()` with up to `retries` more tries on a retryable status or a broken transfer."""
        retrying = Retrying(
            stop=stop_after_attempt(self.retries + 1),
            wait=_wait_before_retry,
            retry=retry_if_exception_type((_RetryableStatus, _BrokenOff)),
            reraise=True,
        )
        try:
            return retrying(attempt)
        except _RetryableStatus as exc:
            raise _http_failure(url, exc.response) from None
        except _BrokenOff as exc:
            raise Interrupted(interrupted(exc.cause)) from None

    def fetch(self, url: str, part: Path, rel_path: str, size_bytes: int) -> tuple[int, bool]:
        """Complete `part` from `url`; returns (bytes received, whether it continued a partial file)."""
        totals = _FetchTotals()

        def interrupted(exc: httpx.TransportError) -> str:
            have = part.stat().st_size if part.is_file() else 0
            return (
                f"transfer from {url} broke off after {have} of {size_bytes} bytes "
                f"({type(exc).__name__}: {exc}); the partial file is kept: run the same command again to resume"
            )

        self._retrying(url, lambda: self._fetch_once(url, part, rel_path, size_bytes, totals), interrupted)
        return totals.received, totals.resumed

    def _fetch_once(self, url: str, part: Path, rel_path: str, size_bytes: int, totals: _FetchTotals) -> None:
        offset = part.stat().st_size if part.is_file() else 0
        if offset > size_bytes:  # longer than the published file: it cannot be a prefix of it
            part.unlink()
            offset = 0
        if offset == size_bytes and size_bytes > 0:
            return  # complete already; the checksum decides
        headers = {"Range": f"bytes={offset}-"} if offset else {}
        with _transport_errors(url), self.client.stream("GET", url, headers=headers) as response:
            if response.status_code == 416 and offset:
                part.unlink()  # the server disowns our prefix: start over (without a Range, no 416 again)
                self.emit(ProgressEvent(rel_path, "restart", 0, size_bytes, "B"))
                response.close()
                self._fetch_once(url, part, rel_path, size_bytes, totals)
                return
            if response.status_code in _RETRY_STATUS:
                raise _RetryableStatus(response)
            if response.status_code >= 400:
                raise _http_failure(url, response)
            appending = offset > 0 and response.status_code == 206 and _content_range_start(response) == offset
            if offset and not appending:
                # The server ignored the Range request: the body is the whole file again.
                offset = 0
                self.emit(ProgressEvent(rel_path, "restart", 0, size_bytes, "B"))
            totals.resumed = totals.resumed or appending
            with open(part, "ab" if appending else "wb") as handle:
                for chunk in response.iter_bytes():  # unchunked: every received byte reaches the file
                    handle.write(chunk)
                    totals.received += len(chunk)
                    offset += len(chunk)
                    self.emit(ProgressEvent(rel_path, "advance", offset, size_bytes, "B"))

    def get_bytes(self, url: str) -> bytes:
        """A small file in one piece, retrying transient failures."""

        def once() -> bytes:
            with _transport_errors(url):
                response = self.client.get(url)
            if response.status_code in _RETRY_STATUS:
                raise _RetryableStatus(response)
            if response.status_code >= 400:
                raise _http_failure(url, response)
            return response.content

        return self._retrying(url, once, lambda exc: f"transfer from {url} failed ({type(exc).__name__}: {exc})")


@dataclass
class _FetchTotals:
    """What one file's transfer has received over its attempts."""

    received: int = 0
    resumed: bool = False


class _BrokenOff(Exception):
    """A transfer that broke off (reset, timeout, truncated body): worth another try."""

    def __init__(self, cause: httpx.TransportError) -> None:
        super().__init__(str(cause))
        self.cause = cause


@contextmanager
def _transport_errors(url: str) -> Iterator[None]:
    """No route to the server is final (a DataError); any other transport failure may be retried."""
    try:
        yield
    except (httpx.ConnectError, httpx.ConnectTimeout, httpx.UnsupportedProtocol) as exc:
        raise _network_error(url, exc) from None
    except httpx.TransportError as exc:
        raise _BrokenOff(exc) from None
