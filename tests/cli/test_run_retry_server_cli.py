"""`mapgpt run --retry-failed RUN` reconnects to the server the run recorded, and looks for work before any key."""

from __future__ import annotations

import json
from pathlib import Path

from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.paths import DEMO_DATA_DIR
from mapgpt_cli.runs.store import read_manifest
from mapgpt_cli.testing import ScriptedChatServer
from tests.reliability._support import FAST_BACKOFF, HashedModel, cli_env, raw_lines, run_cli

KEY_ENV, KEY = "MAPGPT_TEST_RETRY_KEY", "sk-test-not-a-real-key-4711"


def test_a_retry_uses_the_recorded_server_and_key_variable_unless_flags_override(tmp_path: Path) -> None:
    episodes = load_episodes(DEMO_DATA_DIR, "r2r", "demo")[:4]
    model = HashedModel(fail_instructions={episodes[2].instruction: "400"})
    run_dir = tmp_path / "run"
    with ScriptedChatServer(model) as first, ScriptedChatServer(HashedModel()) as second:
        # The credentials in the URL must not reach the manifest; the key variable's name must.
        url = first.base_url.replace("http://", "http://user:secret@")
        args = ["run", "--llm", "openai:any", "--base-url", url, "--api-key-env", KEY_ENV, "--cache", "off"]
        made = run_cli(
            [*args, "--limit", "4", "--out", str(run_dir)], cli_env(**FAST_BACKOFF, **{KEY_ENV: KEY}), tmp_path
        )
        assert made.returncode == 0, made.stderr
        assert read_manifest(run_dir)["server"] == {"base_url": first.base_url, "api_key_env": KEY_ENV}
        manifest_text = (run_dir / "manifest.json").read_text()
        assert KEY not in manifest_text and "secret" not in manifest_text
        # No --base-url, no $OPENAI_BASE_URL and no $OPENAI_API_KEY: the recorded server and variable are used.
        before = first.request_count
        again = run_cli(["run", "--retry-failed", str(run_dir)], cli_env(**FAST_BACKOFF, **{KEY_ENV: KEY}), tmp_path)
        assert again.returncode == 0, again.stderr
        retried = first.requests[before:]
        assert retried and all(r.headers.get("authorization") == f"Bearer {KEY}" for r in retried)
        assert {json.loads(raw)["status"] for raw in raw_lines(run_dir)} == {"ok", "api_error"}
        # A flag given now overrides the recorded server.
        fixed = run_cli(
            ["run", "--retry-failed", str(run_dir), "--base-url", second.base_url],
            cli_env(**FAST_BACKOFF, **{KEY_ENV: KEY}),
            tmp_path,
        )
        assert fixed.returncode == 0, fixed.stderr
        assert second.request_count > 0 and first.request_count == before + len(retried)
        second_url = second.base_url
    assert {json.loads(raw)["status"] for raw in raw_lines(run_dir)} == {"ok"}
    assert "re-ran 1 failed episode: it now ends cleanly" in fixed.stderr
    assert read_manifest(run_dir)["server"]["base_url"] == second_url  # where the run was last resumed


def test_a_retry_with_nothing_to_do_never_asks_for_a_key(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    with ScriptedChatServer(HashedModel()) as server:
        args = ["run", "--llm", "openai:any", "--base-url", server.base_url, "--cache", "off", "--limit", "2"]
        made = run_cli([*args, "--out", str(run_dir)], cli_env(**FAST_BACKOFF), tmp_path)
    assert made.returncode == 0, made.stderr
    before = raw_lines(run_dir)
    summary = (run_dir / "summary.json").read_bytes()
    # The OpenAI API needs a key that is not set; with nothing to re-run, that never matters.
    again = run_cli(
        ["run", "--retry-failed", str(run_dir), "--base-url", "https://api.openai.com/v1"], cli_env(), tmp_path
    )
    assert again.returncode == 0, again.stderr
    assert "no API key" not in again.stderr
    assert "no episode had ended with an API error or a parse failure; nothing to re-run" in again.stderr
    assert raw_lines(run_dir) == before and (run_dir / "summary.json").read_bytes() == summary


def test_a_retry_refuses_run_flags_that_would_change_the_recorded_configuration(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    made = run_cli(["run", "--llm", "stop", "--limit", "3", "--out", str(run_dir), "--quiet"], cli_env(), tmp_path)
    assert made.returncode == 0, made.stderr
    before = raw_lines(run_dir)
    # `--llm gpt-4o` would otherwise be dropped in silence and the recorded agent asked again.
    changed = run_cli(["run", "--retry-failed", str(run_dir), "--llm", "gpt-4o"], cli_env(), tmp_path)
    assert changed.returncode == 1
    assert changed.stderr == (
        f'error: --retry-failed re-runs {run_dir} as it was recorded (llm "stop" -> "gpt-4o"); '
        "drop those flags, or start a new run with --out\n"
    )
    # The recorded value itself, or a flag outside the configuration, is no change.
    same = run_cli(
        ["run", "--retry-failed", str(run_dir), "--llm", "stop", "--max-connections", "2"], cli_env(), tmp_path
    )
    assert same.returncode == 0, same.stderr
    assert raw_lines(run_dir) == before
