"""Run labels: `--name NAME` names the run directory, NAME=RUN names a run in score, compare and report."""

from __future__ import annotations

import json
from pathlib import Path

from mapgpt_cli.config import AgentConfig, RunConfig
from mapgpt_cli.runs.execute import default_run_dir
from tests.reliability._support import cli_env, run_cli


def test_name_names_the_run_directory_and_bad_names_are_one_line_errors(tmp_path: Path) -> None:
    made = run_cli(["run", "--llm", "oracle", "--limit", "2", "--name", "oracle-check", "--quiet"], cli_env(), tmp_path)
    assert made.returncode == 0, made.stderr
    assert (tmp_path / "runs" / "oracle-check" / "summary.json").is_file()
    assert "run directory: runs/oracle-check" in made.stderr
    for extra, message in (
        (["--name", "a/b"], "error: --name must be a folder name (letters, digits and . _ + -), got 'a/b'"),
        (["--name", ".."], "error: --name must be a folder name"),
        (["--name", "x", "--out", "y"], "error: --name names the folder under runs/ and --out gives a path"),
    ):
        bad = run_cli(["run", "--llm", "oracle", "--limit", "1", *extra], cli_env(), tmp_path)
        assert bad.returncode == 1 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
        assert bad.stderr.startswith(message), bad.stderr
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["oracle-check"]


def test_the_random_baseline_s_default_directory_names_its_seed_and_others_keep_theirs(tmp_path: Path) -> None:
    made = run_cli(["run", "--llm", "random", "--seed", "7", "--limit", "2", "--quiet"], cli_env(), tmp_path)
    assert made.returncode == 0, made.stderr
    (folder,) = (tmp_path / "runs").iterdir()
    assert folder.name.startswith("r2r-demo-random-seed7-") and folder.name.endswith("-limit2")
    assert Path("runs") / folder.name == default_run_dir(RunConfig(agent=AgentConfig(llm="random", seed=7), limit=2))
    # The recorded example keeps resolving to its folder name (tests/examples replays it).
    oracle = default_run_dir(RunConfig(agent=AgentConfig(llm="oracle", seed=7)))
    assert "seed" not in oracle.name and oracle == default_run_dir(RunConfig(agent=AgentConfig(llm="oracle")))


def test_name_equals_run_labels_score_compare_and_report(tmp_path: Path) -> None:
    env = cli_env()
    for llm in ("oracle", "stop"):
        made = run_cli(["run", "--llm", llm, "--limit", "4", "--name", f"{llm}-run", "--quiet"], env, tmp_path)
        assert made.returncode == 0, made.stderr
    labelled = ["upper=runs/oracle-run", "floor=runs/stop-run"]
    score = run_cli(["score", *labelled, "--format", "json"], env, tmp_path)
    assert score.returncode == 0, score.stderr
    assert [report["name"] for report in json.loads(score.stdout)] == ["upper", "floor"]
    table = run_cli(["score", *labelled], env, tmp_path)
    assert "upper" in table.stdout and "floor" in table.stdout and "oracle-run" not in table.stdout
    compare = run_cli(["compare", *labelled, "--format", "json"], env, tmp_path)
    assert compare.returncode == 0, compare.stderr
    assert "upper" in compare.stdout and "floor" in compare.stdout and "oracle-run" not in compare.stdout
    report = run_cli(["report", *labelled, "--out", "r.html"], env, tmp_path)
    assert report.returncode == 0, report.stderr
    page = (tmp_path / "r.html").read_text()
    assert "mapgpt report: upper, floor" in page
    # Unlabelled arguments keep their folder names; a name given twice is refused.
    mixed = run_cli(["score", "upper=runs/oracle-run", "runs/stop-run", "--format", "json"], env, tmp_path)
    assert [report["name"] for report in json.loads(mixed.stdout)] == ["upper", "stop-run"]
    twice = run_cli(["score", "a=runs/oracle-run", "a=runs/stop-run"], env, tmp_path)
    assert twice.returncode == 1
    assert twice.stderr.strip() == "error: the name 'a' is given to two runs; give each NAME=RUN its own name"
