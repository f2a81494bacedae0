"""`execute_run`'s configuration side: the default run directory and the configuration of a retry."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from mapgpt_cli.config import AgentConfig, ClientConfig, Dataset, RunConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.runs.execute import default_run_dir, execute_run
from mapgpt_cli.runs.retry_failed import retry_config

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "scripted-gpt"


def test_the_default_run_directory_name_is_stable_for_the_recorded_configuration() -> None:
    manifest = json.loads((EXAMPLE / "run-r2r" / "manifest.json").read_text(encoding="utf-8"))
    config = RunConfig(dataset=Dataset.R2R, split="demo", agent=AgentConfig(llm="openai:scripted-gpt"))
    assert default_run_dir(config) == Path("runs") / f"r2r-demo-openai-scripted-gpt-{manifest['config_digest']}"


def test_retry_config_reads_the_run_back_and_rewrites_it_in_place(tmp_path: Path) -> None:
    out = tmp_path / "run"
    execute_run(RunConfig(agent=AgentConfig(llm="random", seed=5), limit=2, out=out))
    asked = RunConfig(client=ClientConfig(max_attempts=2))  # flags given with --retry-failed
    retry = retry_config(asked, out)
    assert retry.retry_failed and retry.out == out
    assert retry.agent == RunConfig(agent=AgentConfig(llm="random", seed=5)).agent and retry.limit == 2
    assert retry.client.max_attempts == 2


def test_retry_config_refuses_a_folder_that_is_not_a_run_and_a_second_out(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not a run directory"):
        retry_config(RunConfig(), tmp_path)
    out = tmp_path / "run"
    execute_run(RunConfig(agent=AgentConfig(llm="stop"), limit=1, out=out))
    with pytest.raises(ConfigError, match="drop --out"):
        retry_config(RunConfig(out=tmp_path / "other"), out)


def test_a_baseline_run_never_loads_the_model_stack(tmp_path: Path) -> None:
    code = (
        "import sys\n"
        "from mapgpt_cli.config import AgentConfig, RunConfig\n"
        "from mapgpt_cli.runs.execute import execute_run\n"
        f"execute_run(RunConfig(agent=AgentConfig(llm='oracle'), limit=1, out={str(tmp_path / 'run')!r}))\n"
        "print(sorted(m for m in sys.modules if m.startswith(('mapgpt_cli.llm', 'mapgpt_cli.agent.llm_setup'))))\n"
    )
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert loaded.stdout.strip() == "[]", loaded.stdout


def test_retry_config_names_the_manifest_of_a_refused_setting(tmp_path: Path) -> None:
    out = tmp_path / "run"
    execute_run(RunConfig(agent=AgentConfig(llm="stop"), limit=1, out=out))
    manifest = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    manifest["config"]["max_steps"] = 0
    (out / "manifest.json").write_text(json.dumps(manifest), encoding="utf-8")
    with pytest.raises(ConfigError) as raised:
        retry_config(RunConfig(), out)
    assert str(out / "manifest.json") in str(raised.value) and "--max-steps must be at least 1" in str(raised.value)
