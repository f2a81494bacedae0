"""The lockstep Batch API backend: every live episode's pending step goes out in one batch per round.

It has the direct client's `async complete(ChatRequest) -> ChatResponse`, so the episode loop,
prompts, parsing and run store stay as they are. Cache hits are answered at once; a miss waits.
When every live episode is waiting (the runner reports how many are live), the round's requests
are uploaded as one JSONL file, a batch is created and polled, and the replies enter the
response cache under the direct client's key and resolve the waiting steps. Failed lines go
into the next round, a bounded number of times, then fail their episode with an API error.

Crash safety: the custom_id of a line is its cache key, and a journal (kept in the run
directory by the runs layer) records every batch. A restarted process, whose episodes replay
their cached steps up to the round that was in flight, first finishes the batches left open
(found by their record, or on the server by their metadata when the process died between
creating one and recording it) and answers the waiting steps from them, so no batch is made twice.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

from mapgpt_cli.errors import FatalLLMError, LLMError
from mapgpt_cli.llm.batch import BatchClient, BatchInfo
from mapgpt_cli.llm.batch_files import (
    BatchResultLine,
    chunk_digest,
    format_complaint,
    input_custom_ids,
    input_line,
    parse_result_lines,
    usable_completion,
)
from mapgpt_cli.llm.cache import canonical_request_json, request_key
from mapgpt_cli.llm.client import ChatClient
from mapgpt_cli.llm.types import RESPONSE_FORMATS, ChatRequest, ChatResponse
from mapgpt_cli.llm.wire import response_from_raw, usage_counts

log = logging.getLogger("mapgpt.llm.batching")

# OpenAI's limits per batch input file are 50,000 requests and 200 MB; stay a little below.
MAX_LINES_PER_BATCH = 50_000
MAX_BYTES_PER_BATCH = 190_000_000
DEFAULT_POLL_S = 30.0
DEFAULT_MAX_LINE_ATTEMPTS = 3


class RoundJournal(Protocol):
    """The run directory's record of batches (runs/batch_journal.py), seen from here."""

    def last_round(self) -> int: ...
    def open_batches(self) -> list[tuple[str, int]]: ...
    def unconfirmed_creates(self) -> list[tuple[str, int]]: ...
    def known_batch_ids(self) -> set[str]: ...
    def record_creating(self, round_no: int, digest: str, input_file_id: str, custom_ids: Sequence[str]) -> None: ...
    def record_created(self, round_no: int, digest: str, batch: BatchInfo) -> None: ...
    def record_finished(self, round_no: int, batch: BatchInfo) -> None: ...


@dataclass(frozen=True)
class BatchSettings:
    """What `mapgpt run --batch` adds to a model agent: where its batches are recorded, how often to poll."""

    run_id: str  # the run's name in batch metadata
    journal: RoundJournal | None
    poll_s: float = DEFAULT_POLL_S
    on_status: Callable[[RoundStatus], None] | None = None


@dataclass(frozen=True)
class RoundStatus:
    """What the progress display shows: the round, its batches' status and line counts."""

    round: int
    status: str  # collecting, uploading, a batch status (in_progress, finalizing, ...), or done
    batches: int
    total: int
    completed: int
    failed: int


@dataclass
class BatchingStats:
    rounds: int = 0
    batches_created: int = 0
    batches_resumed: int = 0  # found in the journal or on the server after a restart
    lines_sent: int = 0
    lines_failed: int = 0
    cache_hits: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0


@dataclass
class _Pending:
    request: ChatRequest
    key: str
    level: int  # index into RESPONSE_FORMATS of the format the next line asks for
    waiters: list[tuple[asyncio.Future[ChatResponse], float]] = field(default_factory=list)  # (future, start time)
    attempts: int = 0  # rounds whose line for this request failed


class LockstepBackend:
    """A ChatBackend that answers each round of steps with Batch API batches."""

    def __init__(
        self,
        client: ChatClient,
        batches: BatchClient,
        *,
        run_id: str,
        journal: RoundJournal | None = None,
        poll_s: float = DEFAULT_POLL_S,
        max_line_attempts: int = DEFAULT_MAX_LINE_ATTEMPTS,
        max_lines_per_batch: int = MAX_LINES_PER_BATCH,
        max_bytes_per_batch: int = MAX_BYTES_PER_BATCH,
        on_status: Callable[[RoundStatus], None] | None = None,
    ) -> None:
        self.client = client
        self.batches = batches
        self.run_id = run_id
        self.journal = journal
        self.poll_s = float(poll_s)
        self.max_line_attempts = max(1, int(max_line_attempts))
        self.max_lines_per_batch = max(1, int(max_lines_per_batch))
        self.max_bytes_per_batch = int(max_bytes_per_batch)
        self.on_status = on_status
        self.stats = BatchingStats()
        self._pending: dict[str, _Pending] = {}
        self._live = 0  # episodes started or still to start that have not finished
        self._waiting = 0  # steps waiting for a batch reply
        self._round_task: asyncio.Task[None] | None = None
        self._round = journal.last_round() if journal is not None else 0
        self._format_floor = 0
        self._recovered = False  # batches an earlier process left in flight are finished first

    @classmethod
    def over(cls, client: ChatClient, api_key: str | None, settings: BatchSettings) -> LockstepBackend:
        """A backend on the server, cache and retry budget of a direct client."""
        batches = BatchClient(
            client.base_url,
            api_key,
            timeout_s=client.timeout_s,
            max_attempts=client.max_attempts,
            max_retry_time_s=client.max_retry_time_s,
            backoff_base_s=client.backoff.base_s,
            backoff_max_s=client.backoff.max_s,
        )
        return cls(
            client,
            batches,
            run_id=settings.run_id,
            journal=settings.journal,
            poll_s=settings.poll_s,
            on_status=settings.on_status,
        )

    def stats_dict(self) -> dict[str, Any]:
        return {
            **asdict(self.stats),
            "batch_http_calls": self.batches.http_calls,
            "batch_retries": self.batches.retries,
        }

    # -- the runner's side: how many episodes are live
    def expect(self, episodes: int) -> None:
        """`episodes` more episodes will run; each reports its end with episode_done()."""
        self._live += episodes

    def episode_done(self) -> None:
        self._live -= 1
        self._maybe_start_round()

    # -- the agent's side
    async def complete(self, request: ChatRequest) -> ChatResponse:
        """The reply to one request: from the cache at once, else from the next round's batch."""
        started = time.monotonic()
        request = self.client.prepare(request)
        key = request_key(request, self.client.base_url)
        cache = self.client.cache
        if cache is not None and not (self.client.refresh_cache and self.client.cache_mode == "read-write"):
            entry = await cache.aget(key)
            if entry is not None:
                self.stats.cache_hits += 1
                return response_from_raw(
                    entry.raw,
                    cache_hit=True,
                    latency_s=time.monotonic() - started,
                    retries=0,
                    level=entry.response_format_used,
                )
            if self.client.cache_mode == "read-only":
                raise FatalLLMError(
                    f"cache miss in read-only mode for {request.model} request {key[:12]} "
                    f"(cache {cache.path}); record it with cache mode read-write"
                )
        pending = self._pending.get(key)
        if pending is None:
            level = max(RESPONSE_FORMATS.index(request.response_format), self._format_floor)
            pending = self._pending[key] = _Pending(request, key, level)
        future: asyncio.Future[ChatResponse] = asyncio.get_running_loop().create_future()
        pending.waiters.append((future, started))
        self._waiting += 1
        self._maybe_start_round()
        try:
            return await future
        finally:
            if not future.done():  # the episode was cancelled while it waited
                self._waiting -= 1
                pending.waiters = [w for w in pending.waiters if w[0] is not future]
                if not pending.waiters:
                    self._pending.pop(key, None)

    async def aclose(self) -> None:
        if self._round_task is not None and not self._round_task.done():
            self._round_task.cancel()
            await asyncio.gather(self._round_task, return_exceptions=True)
        await self.batches.aclose()

    # -- rounds
    def _maybe_start_round(self) -> None:
        if self._round_task is not None and not self._round_task.done():
            return
        if self._waiting and self._waiting >= self._live:
            self._round_task = asyncio.get_running_loop().create_task(self._run_round())

    def _emit(self, status: str, infos: Sequence[BatchInfo] = (), total: int = 0) -> None:
        if self.on_status is None:
            return
        self.on_status(
            RoundStatus(
                round=self._round,
                status=status,
                batches=len(infos),
                total=total or sum(i.counts.total for i in infos),
                completed=sum(i.counts.completed for i in infos),
                failed=sum(i.counts.failed for i in infos),
            )
        )

    async def _run_round(self) -> None:
        items = sorted(self._pending.values(), key=lambda p: p.key)
        try:
            recovered = False
            if not self._recovered:
                self._recovered = True
                # The episodes it answers go on; the next round starts when all wait again.
                recovered = await self._recover(items)
            if not recovered:
                self._round += 1
                self.stats.rounds += 1
                self._emit("uploading", total=len(items))
                infos = await asyncio.gather(*(self._run_batch(chunk) for chunk in self._chunks(items)))
                await self._settle_all(items, [(self._round, info) for info in infos])
        except asyncio.CancelledError:
            raise
        except BaseException as exc:
            # A Batch API failure (not one line's) would fail every episode alike: stop the run.
            # Anything else (an interrupt) goes to the waiting episodes as it is, to end the run.
            error: BaseException = exc
            if isinstance(exc, Exception) and not isinstance(exc, FatalLLMError):
                error = FatalLLMError(f"{exc}; the batch stays recorded, so the same command resumes it")
            for pending in items:
                self._fail(pending, error)
        finally:
            self._round_task = None
        self._maybe_start_round()

    async def _settle_all(self, items: list[_Pending], batches: list[tuple[int, BatchInfo]]) -> None:
        """Answer (or keep for the next round) each item the batches carried; then record them finished."""
        results: dict[str, BatchResultLine] = {}
        for _, info in batches:
            for line in await self._results(info):
                results[line.custom_id] = line
        for pending in items:
            await self._settle(pending, results.get(pending.key))
        if self.journal is not None:
            # Only now: a process that dies before this line finds the batch again and re-reads it.
            for round_no, info in batches:
                self.journal.record_finished(round_no, info)
        self._emit("done", [info for _, info in batches])

    async def _recover(self, items: list[_Pending]) -> bool:
        """Finish the batches an earlier process left in flight; True when there were any."""
        journal = self.journal
        if journal is None:
            return False
        found = [
            (round_no, await self.batches.retrieve_batch(batch_id)) for batch_id, round_no in journal.open_batches()
        ]
        lost = dict(journal.unconfirmed_creates())  # digest -> round
        if lost:
            # The last process died between creating a batch and recording it: look on the server.
            known = journal.known_batch_ids()
            async for candidate in self.batches.list_batches():
                digest = candidate.metadata.get("mapgpt_requests", "")
                if candidate.metadata.get("mapgpt_run") == self.run_id and digest in lost and candidate.id not in known:
                    round_no = lost.pop(digest)
                    journal.record_created(round_no, digest, candidate)
                    found.append((round_no, candidate))
                    if not lost:
                        break
        if not found:
            return False
        self.stats.batches_resumed += len(found)
        self._round = max(self._round, *(round_no for round_no, _ in found))
        log.info("resuming %d batch(es) left in flight: %s", len(found), ", ".join(i.id for _, i in found))
        polled = await asyncio.gather(*(self._poll(info, round_no) for round_no, info in found))
        carried: set[str] = set()
        for info in polled:
            if info.input_file_id:
                content = await self.batches.file_content(info.input_file_id)
                carried.update(input_custom_ids(content))
        # Requests the old batches did not carry keep waiting, for the next round.
        answered = [(round_no, info) for (round_no, _), info in zip(found, polled, strict=True)]
        await self._settle_all([p for p in items if p.key in carried], answered)
        return True

    def _line(self, pending: _Pending) -> bytes:
        return input_line(pending.key, self.client.request_body(pending.request, RESPONSE_FORMATS[pending.level]))

    def _chunks(self, items: list[_Pending]) -> list[list[tuple[_Pending, bytes]]]:
        chunks: list[list[tuple[_Pending, bytes]]] = [[]]
        size = 0
        for pending in items:
            line = self._line(pending)
            if chunks[-1] and (
                len(chunks[-1]) >= self.max_lines_per_batch or size + len(line) > self.max_bytes_per_batch
            ):
                chunks.append([])
                size = 0
            chunks[-1].append((pending, line))
            size += len(line)
        return chunks

    async def _run_batch(self, chunk: list[tuple[_Pending, bytes]]) -> BatchInfo:
        """Upload one request set, create its batch (recorded before and after) and poll it to the end."""
        custom_ids = [p.key for p, _ in chunk]
        digest = chunk_digest(custom_ids)
        metadata = {"mapgpt_run": self.run_id, "mapgpt_round": str(self._round), "mapgpt_requests": digest}
        content = b"".join(line for _, line in chunk)
        file_id = await self.batches.upload_file(content, f"mapgpt-round-{self._round}.jsonl")
        if self.journal is not None:
            self.journal.record_creating(self._round, digest, file_id, custom_ids)
        info = await self.batches.create_batch(file_id, metadata)
        self.stats.batches_created += 1
        self.stats.lines_sent += len(chunk)
        if self.journal is not None:
            self.journal.record_created(self._round, digest, info)
        return await self._poll(info, self._round)

    async def _poll(self, info: BatchInfo, round_no: int) -> BatchInfo:
        while not info.done:
            self._emit(info.status, [info])
            await asyncio.sleep(self.poll_s)
            info = await self.batches.retrieve_batch(info.id)
        if info.status == "failed":
            if self.journal is not None:
                self.journal.record_finished(round_no, info)  # a restart must not wait for it again
            raise FatalLLMError(
                f"batch {info.id} of round {round_no} failed validation: {info.errors or 'no reason given'}"
            )
        return info

    async def _results(self, info: BatchInfo) -> list[BatchResultLine]:
        lines: list[BatchResultLine] = []
        for file_id in (info.output_file_id, info.error_file_id):
            if file_id:
                lines.extend(parse_result_lines(await self.batches.file_content(file_id), file_id))
        return lines

    async def _settle(self, pending: _Pending, result: BatchResultLine | None) -> None:
        """Resolve the steps waiting on one request, or keep it for the next round."""
        if result is not None and result.status_code == 200 and usable_completion(result.body):
            raw = dict(result.body or {})
            level = RESPONSE_FORMATS[pending.level]
            cache = self.client.cache
            if cache is not None and self.client.cache_mode == "read-write":
                await cache.aput(
                    pending.key,
                    model=pending.request.model,
                    base_url=self.client.base_url,
                    response_format_used=level,
                    request_json=canonical_request_json(pending.request, self.client.base_url),
                    raw=raw,
                )
            prompt_tokens, completion_tokens = usage_counts(raw)
            self.stats.prompt_tokens += prompt_tokens or 0
            self.stats.completion_tokens += completion_tokens or 0
            self._pending.pop(pending.key, None)
            for future, started in pending.waiters:
                if not future.done():
                    self._waiting -= 1
                    future.set_result(
                        response_from_raw(
                            raw,
                            cache_hit=False,
                            latency_s=time.monotonic() - started,
                            retries=pending.attempts,
                            level=level,
                        )
                    )
            return
        if result is not None and pending.level < len(RESPONSE_FORMATS) - 1 and format_complaint(result):
            pending.level += 1  # the next round asks for a less structured reply; not a failed attempt
            self._format_floor = max(self._format_floor, pending.level)
            return
        self.stats.lines_failed += 1
        pending.attempts += 1
        reason = "no result in the batch's output or error file" if result is None else (result.error or "failed")
        if pending.attempts >= self.max_line_attempts:
            self._fail(
                pending,
                LLMError(f"batch request {pending.key[:12]} failed in {pending.attempts} rounds: {reason}"),
            )

    def _fail(self, pending: _Pending, exc: BaseException) -> None:
        self._pending.pop(pending.key, None)
        for future, _ in pending.waiters:
            if not future.done():
                self._waiting -= 1
                future.set_exception(exc)
