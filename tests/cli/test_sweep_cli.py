"""`mapgpt sweep` from the command line: the table equals score --ci and compare on each cell; shards, status, dry run, errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.reliability._support import behaviour, cli_env, lines_by_id, run_cli

# Offline agents on the demo house: a heuristic and a random agent, two seeds each (the random one differs by seed).
GRID = ["--grid", "llm=heuristic,random", "--grid", "seed=0,1"]
BASE = ["--split", "demo", "--limit", "30", *GRID, "--baseline", "llm=heuristic,seed=0", "--quiet"]
BOOT = ["--resamples", "2000"]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str]]:
    work = tmp_path_factory.mktemp("sweep")
    args = ["sweep", *BASE, "--out", str(work / "sweep")]
    result = run_cli(args, cli_env(), work, timeout_s=300)
    assert result.returncode == 0, result.stderr
    assert "next: the same command with --table" in result.stderr
    return work, args


def _json(args: list[str], work: Path) -> object:
    result = run_cli(args, cli_env(), work, timeout_s=300)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_the_table_equals_score_ci_and_compare_on_each_cell(sweep):
    work, args = sweep
    table = _json([*args, "--table", "--format", "json", *BOOT], work)
    cells = {c["name"]: c for c in table["cells"]}
    assert len(cells) == 4 and table["baseline"] == "llm-heuristic__seed-0"
    base_dir = cells["llm-heuristic__seed-0"]["run_dir"]
    for name, cell in cells.items():
        score = _json(["score", "--ci", "--format", "json", *BOOT, cell["run_dir"]], work)
        for key in ("ne", "osr", "sr", "spl"):
            assert cell["summary"][key] == pytest.approx(score["summary"][key], abs=1e-12), (name, key)
            assert cell["ci"][key] == pytest.approx(score["summary"][f"{key}_ci"], abs=1e-12), (name, key)
        if name == table["baseline"]:
            assert "vs_baseline" not in cell
            continue
        (compared,) = _json(["compare", "--format", "json", *BOOT, base_dir, cell["run_dir"]], work)["comparisons"]
        mine = cell["vs_baseline"]
        assert mine["success"] == compared["success"] and mine["episodes"] == compared["episodes"] == 30
        for key, d in compared["metrics"].items():
            assert mine["metrics"][key]["delta"] == pytest.approx(d["delta"], abs=1e-12), (name, key)
            assert mine["metrics"][key]["ci"] == pytest.approx(d["ci"], abs=1e-12), (name, key)


def test_printed_tables_latex_and_the_html_page(sweep):
    work, args = sweep
    latex = run_cli([*args, "--table", "--format", "latex", *BOOT], cli_env(), work, timeout_s=300)
    assert latex.returncode == 0, latex.stderr
    assert "\\toprule" in latex.stdout and "\\bottomrule" in latex.stdout and "\\textbf{" in latex.stdout
    rows = [line for line in latex.stdout.splitlines() if line.startswith(("heuristic", "random"))]
    assert len(rows) == 4 and all(line.endswith("\\\\") for line in rows)
    page = work / "sweep.html"
    html = run_cli([*args, "--table", "--format", "markdown", "--html", str(page), *BOOT], cli_env(), work)
    assert html.returncode == 0, html.stderr
    assert html.stdout.count("\n| ") == 6  # header, rule, four cells
    text = page.read_text()
    assert text.count('href="sweep/llm-') == 8  # each cell's folder and its summary


def test_status_counts_each_cells_episodes(sweep):
    work, args = sweep
    status = _json([*args, "--status", "--format", "json"], work)
    assert [(s["finished"], s["selected"], s["complete"]) for s in status] == [(30, 30, True)] * 4


def test_the_sweep_folder_alone_gives_the_same_table_and_status(sweep):
    # The grid, baseline and fixed flags come back from the sweep's own record (sweep.json).
    work, args = sweep
    only_out = ["sweep", "--out", str(work / "sweep")]
    assert _json([*only_out, "--table", "--format", "json", *BOOT], work) == _json(
        [*args, "--table", "--format", "json", *BOOT], work
    )
    assert _json([*only_out, "--status", "--format", "json"], work) == _json(
        [*args, "--status", "--format", "json"], work
    )


def test_the_sweep_folder_alone_resumes_the_recorded_sweep(sweep):
    work, _ = sweep
    record = (work / "sweep" / "sweep.json").read_text()
    result = run_cli(["sweep", "--out", str(work / "sweep"), "--quiet"], cli_env(), work, timeout_s=300)
    assert result.returncode == 0, result.stderr
    assert "resumed: 120 episodes were already finished" in result.stderr
    assert not (work / "sweep" / "all").exists()  # not a new one-cell sweep of the defaults
    assert (work / "sweep" / "sweep.json").read_text() == record


def test_shards_merge_into_the_cells_of_the_unsharded_sweep(sweep, tmp_path):
    work, args = sweep
    sharded = ["sweep", *BASE, "--out", str(tmp_path / "sweep")]
    for part in ("1/2", "2/2"):
        result = run_cli([*sharded, "--shard", part], cli_env(), tmp_path, timeout_s=300)
        assert result.returncode == 0, result.stderr
    assert (tmp_path / "sweep" / "shards" / "2of2" / "llm-random__seed-1" / "episodes.jsonl").is_file()
    merged = run_cli([*sharded, "--merge"], cli_env(), tmp_path)
    assert merged.returncode == 0, merged.stderr
    assert merged.stdout.count("30 episodes from 2 shards") == 4
    for cell in ("llm-heuristic__seed-0", "llm-random__seed-1"):
        whole, parts = lines_by_id(work / "sweep" / cell), lines_by_id(tmp_path / "sweep" / cell)
        assert {k: behaviour(v) for k, v in whole.items()} == {k: behaviour(v) for k, v in parts.items()}
        manifest = json.loads((tmp_path / "sweep" / cell / "manifest.json").read_text())
        assert "shard" not in manifest["selection"] and manifest["selection"]["count"] == 30
    # A shard re-run since (as --retry-failed on it would): merging again replaces that record, once.
    cell = "llm-random__seed-1"
    shard_file = tmp_path / "sweep" / "shards" / "1of2" / cell / "episodes.jsonl"
    records = [json.loads(raw) for raw in shard_file.read_bytes().splitlines()]
    records[0]["duration_s"] = 123.0
    shard_file.write_text("".join(json.dumps(r) + "\n" for r in records))
    again = run_cli([*sharded, "--merge"], cli_env(), tmp_path)
    assert again.returncode == 0, again.stderr
    merged_lines = lines_by_id(tmp_path / "sweep" / cell)
    assert len((tmp_path / "sweep" / cell / "episodes.jsonl").read_bytes().splitlines()) == len(merged_lines) == 30
    assert merged_lines[records[0]["instr_id"]]["duration_s"] == 123.0


def test_dry_run_prices_every_cell_and_the_total(tmp_path):
    args = ["sweep", "--split", "demo", "--limit", "4", "--llm", "gpt-4o", "--observations", "text"]
    args += ["--grid", "map=none,topological", "--out", str(tmp_path / "s"), "--dry-run", "--format", "json"]
    estimate = _json(args, tmp_path)
    cells = [c["estimate"] for c in estimate["cells"]]
    assert len(cells) == 2 and all(c["episodes"] == 4 for c in cells)
    for bound in ("low", "expected", "high"):
        total = sum(c["cost_usd"][bound] for c in cells)
        assert estimate["total"]["cost_usd"][bound] == pytest.approx(total, abs=1e-3)
    assert cells[0]["input_tokens"]["expected"] < cells[1]["input_tokens"]["expected"]  # the map costs tokens
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--grid", "mapp=none"], "error: --grid: unknown run flag 'mapp'"),
        (["--grid", "max-connections=1,2"], "error: --grid: max-connections is one setting for the whole sweep"),
        (["--grid", "map=none", "--table", "--status"], "error: --table and --status do not combine"),
        (["--grid", "map=none", "--table", "--format", "yaml"], "error: --format must be one of"),
        (["--grid", "map=none", "--merge"], "holds no shard folder"),
        (["--table"], "holds no sweep (sweep.json is missing)"),
        (["--status"], "give the spec or --grid it was run with"),
    ],
)
def test_bad_input_is_one_line(tmp_path, extra, message):
    result = run_cli(["sweep", "--out", str(tmp_path / "s"), *extra], cli_env(), tmp_path)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode != 0 and len(lines) == 1 and message in lines[0], result.stderr
