"""`mapgpt run --retry-failed RUN`: the recorded configuration and server, and whether anything needs a retry.

A model run's manifest records the server it was made on (`server`: base URL without credentials,
and the NAME of the key variable, never a key) outside the configuration's identity, so recorded
runs keep their directory names. A retry uses that server unless --base-url / --api-key-env say
otherwise, and looks at the run's episodes before it builds a client or asks for a key.

A retry never drops a record before its replacement exists: the failed episodes are marked in the
store, each new record is appended after the old one, and a kill at any moment leaves every
episode in its old state or its new one (the same command then re-runs those still failed).
"""

from __future__ import annotations

import warnings
from collections.abc import Collection, Iterable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit, urlunsplit

from mapgpt_cli.config import ClientConfig, RunConfig
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.records import FAILED_STATUSES, ServerRecord
from mapgpt_cli.runs.store import RunFileWarning, RunStore, config_differences, load_run, read_manifest

SERVER_FLAGS = ("base_url", "api_key_env")  # the ClientConfig fields the manifest's `server` records


def without_credentials(url: str) -> str:
    """The URL with any `user:password@` dropped, so a manifest never holds a secret."""
    parts = urlsplit(url)
    if parts.username is None and parts.password is None:
        return url
    host = parts.hostname or ""
    netloc = f"{host}:{parts.port}" if parts.port is not None else host
    return urlunsplit(parts._replace(netloc=netloc))


def server_record(client: ClientConfig) -> ServerRecord:
    """What the manifest's `server` records of a model run's client: its base URL and key variable name."""
    from mapgpt_cli.llm.client import resolve_base_url  # only model runs load the HTTP stack

    return {"base_url": without_credentials(resolve_base_url(client.base_url)), "api_key_env": client.api_key_env}


def retry_config(
    config: RunConfig, run_dir: Path, *, flags_given: Collection[str] = (), run_flags_given: Collection[str] = ()
) -> RunConfig:
    """The configuration that re-runs the failed episodes of `run_dir`: its recorded one, the client from `config`.

    The recorded server (base URL, key variable) replaces `config`'s unless its flag is in `flags_given`.
    A run flag in `run_flags_given` that would change the recorded configuration is refused, not ignored.
    """
    if not (run_dir / "manifest.json").exists():
        raise ConfigError(
            f"--retry-failed {run_dir}: not a run directory (no manifest.json); give the folder a `mapgpt run` wrote"
        )
    if config.out is not None and config.out.resolve() != run_dir.resolve():
        raise ConfigError("--retry-failed rewrites the run it names; drop --out")
    manifest = read_manifest(run_dir)
    try:
        recorded = RunConfig.from_json(manifest, base=config)
    except ConfigError as exc:
        raise ConfigError(f"{run_dir / 'manifest.json'} records a setting this toolkit refuses: {exc}") from None
    asked = {k: v for k, v in config.identity().items() if k in run_flags_given}
    as_recorded = {k: v for k, v in recorded.identity().items() if k in asked}
    if asked != as_recorded:
        raise ConfigError(
            f"--retry-failed re-runs {run_dir} as it was recorded ({config_differences(as_recorded, asked)}); "
            "drop those flags, or start a new run with --out"
        )
    server = manifest.get("server")
    if isinstance(server, dict):
        kept: dict[str, Any] = {
            k: v for k, v in server.items() if k in SERVER_FLAGS and k not in flags_given and isinstance(v, str)
        }
        try:
            recorded = replace(recorded, client=replace(recorded.client, **kept))
        except ConfigError as exc:
            raise ConfigError(f"{run_dir / 'manifest.json'} records a server this toolkit refuses: {exc}") from None
    return replace(recorded, out=run_dir, retry_failed=True)


def episodes_to_retry(run_dir: Path, episodes: Iterable[Episode]) -> list[str]:
    """The selected episodes a retry would run: those that ended failed, and those not finished at all."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RunFileWarning)  # the store says it once, as it opens the run to repair it
        finished = {str(line.get("instr_id")): line for line in load_run(run_dir).episodes}
    return [
        ep.instr_id
        for ep in episodes
        if ep.instr_id not in finished or finished[ep.instr_id].get("status") in FAILED_STATUSES
    ]


@dataclass(frozen=True)
class RetryTally:
    """What one `--retry-failed` session did: the failed episodes it found, re-ran and left, and the unfinished it ran."""

    failed: int  # episodes of the selection whose record had failed when the session started
    re_ran: int  # of those, re-run and their new record written
    failed_again: int  # of the re-run ones, the new record failed too
    left: int  # failed episodes not re-run yet: their earlier record is still the one that counts
    unfinished_run: int  # episodes without any record that the session ran

    def as_dict(self) -> dict[str, int]:
        """The `retry` block of summary.json."""
        return asdict(self)


@dataclass(frozen=True)
class RetryStart:
    """The failed and the unfinished episodes of the selection when a retry session opened the run."""

    failed: frozenset[str]
    unfinished: frozenset[str]

    def tally(self, store: RunStore) -> RetryTally:
        """How far the session got, from the records the store holds now."""
        re_ran = [iid for iid in self.failed if iid not in store.rerun]
        return RetryTally(
            failed=len(self.failed),
            re_ran=len(re_ran),
            failed_again=sum(1 for iid in re_ran if store.finished[iid].get("status") in FAILED_STATUSES),
            left=len(self.failed) - len(re_ran),
            unfinished_run=sum(1 for iid in self.unfinished if iid in store.finished),
        )


def start_retry(store: RunStore, episodes: Iterable[Episode]) -> RetryStart:
    """Mark the failed episodes of the selection for a re-run (their records stay until replaced)."""
    ids = [ep.instr_id for ep in episodes]
    failed = frozenset(
        iid for iid in ids if iid in store.finished and store.finished[iid].get("status") in FAILED_STATUSES
    )
    store.replace_records(failed)
    return RetryStart(failed=failed, unfinished=frozenset(iid for iid in ids if iid not in store.finished))


class RetryInterrupted(KeyboardInterrupt):
    """Ctrl-C during a retry, after summary.json was written for the records as they stand."""

    def __init__(self, tally: RetryTally) -> None:
        super().__init__()
        self.tally = tally
