"""Bad input, tried the way a new user would: every case fails with one line that says what and what to do.

Each case runs `mapgpt ...` in this process, through the console entry point and its error handler
(tests/support/cli.py), and must exit non-zero, print exactly one non-empty line on stderr
(starting with "error:") holding the listed fragments, and never a traceback. The cases run one
after another in a module fixture; the tests only read results.
"""

from __future__ import annotations

import hashlib
import json
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.paths import DEMO_DATA_DIR
from mapgpt_cli.llm import ResponseCache
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.testing import FaultPlan, ScriptedChatServer, ScriptedHTTPError
from tests.reliability._support import HashedModel, cli_env, raw_lines, run_cli, stderr_lines

REAL_SCAN = "zsNo4HB9uLZ"
KEY = "sk-test-BADINPUT-4f1e9c0d"


@dataclass(frozen=True)
class Case:
    name: str
    args: tuple[str, ...]  # "{name}" fields are filled from the work folder's paths and servers
    fragments: tuple[str, ...]  # all must occur in the one error line
    env: dict[str, str] = field(default_factory=dict)
    within_s: float = 60.0  # wall time the failure may take at most: far below a retry budget, above a loaded machine
    leaves_no_run_dir: str | None = None  # "{name}" of an --out that must not be created


def _run_args(*args: str) -> tuple[str, ...]:
    return ("run", "--quiet", *args)


def _model(*args: str) -> tuple[str, ...]:
    return _run_args("--llm", "openai:any", "--base-url", "{healthy}", "--cache", "off", "--limit", "2", *args)


CASES = [
    # -- data folder, split, dataset, episodes
    Case(
        "missing data folder",
        _run_args("--split", "val_unseen", "--data-dir", "{work}/no/such/data"),
        ("{work}/no/such/data", "does not exist", "mapgpt data download"),
    ),
    Case(
        "empty data folder",
        _run_args("--split", "val_unseen", "--data-dir", "{empty}"),
        ("{empty}", "has no connectivity/ folder", "--data-dir"),
    ),
    Case(
        "unknown split",
        _run_args("--split", "val_unsen", "--data-dir", "{real}"),
        ("unknown split 'val_unsen'", "choose one of", "val_unseen"),
    ),
    Case("unknown dataset", _run_args("--dataset", "r3r"), ("unknown dataset 'r3r'", "choose one of", "reverie")),
    Case(
        "unknown scan",
        ("graph", "candidates", "nosuchscan", "x", "--data-dir", "{real}"),
        ("scan nosuchscan is unknown", "nosuchscan_connectivity.json"),
    ),
    Case(
        "unknown viewpoint",
        ("graph", "candidates", REAL_SCAN, "nosuchviewpoint", "--data-dir", "{real}"),
        ("viewpoint nosuchviewpoint", f"scan {REAL_SCAN}"),
    ),
    Case("unknown episode id", _run_args("--episodes", "9001_0,123_9"), ("unknown episode id(s) 123_9",)),
    Case(
        "corrupt annotation file",
        _run_args("--split", "val_unseen", "--data-dir", "{corrupt}"),
        ("{corrupt}/R2R/R2R_val_unseen.json", "not valid JSON"),
    ),
    Case(
        "truncated annotation file",
        _run_args("--split", "val_unseen", "--data-dir", "{truncated}"),
        ("{truncated}/R2R/R2R_val_unseen.json", "truncated or corrupt"),
    ),
    Case(
        "dangling viewpoint in a connectivity file",
        _run_args("--split", "val_unseen", "--data-dir", "{dangling}"),
        ("tiny_connectivity.json", "dangling reference"),
    ),
    Case(
        "start viewpoint not in the graph",
        _run_args("--split", "val_unseen", "--data-dir", "{stray}", "--out", "{work}/stray_run"),
        ("episode 7_0", "start viewpoint nowhere", "tiny_connectivity.json", "do not match"),
        leaves_no_run_dir="{work}/stray_run",
    ),
    # -- observations
    Case(
        "missing image under --images",
        _model("--observations", "images", "--llm", "gpt-4o", "--images", "{images}"),
        ("image {images}/demo_house/", "is missing", "--images"),
    ),
    Case("corrupt captions file", _model("--captions", "{captions}"), ("captions file {captions}", "not valid JSON")),
    Case("corrupt price file", _model("--prices", "{prices}"), ("price file {prices}", "not valid JSON")),
    # -- run directories
    Case(
        "run directory of another configuration",
        _run_args("--llm", "random", "--limit", "3", "--out", "{stop_run}"),
        ("{stop_run}", "different configuration", "llm", "--out"),
    ),
    Case(
        "--out is a folder that is not a run",
        _run_args("--llm", "stop", "--out", "{not_a_run}"),
        ("{not_a_run}", "not a mapgpt run directory", "--out"),
    ),
    Case(
        "--retry-failed of a folder that is not a run",
        _run_args("--retry-failed", "{not_a_run}"),
        ("--retry-failed {not_a_run}", "not a run directory"),
    ),
    # -- the model server
    Case(
        "no API key for api.openai.com",
        _run_args("--llm", "gpt-4o", "--observations", "text", "--out", "{work}/keyless"),
        ("no API key", "$OPENAI_API_KEY"),
        within_s=30,
        leaves_no_run_dir="{work}/keyless",
    ),
    Case(
        "connection refused",
        _run_args("--llm", "openai:any", "--base-url", "{closed}", "--cache", "off", "--timeout", "1", "--limit", "3"),
        ("{closed}", "connection failed", "--base-url", "server is running"),
        within_s=30,
    ),
    Case(
        "a server that answers with an HTML page",
        _model("--base-url", "{html}"),
        ("not a Chat Completions API", "HTML page", "base URL"),
    ),
    Case(
        "a base URL without /v1",
        _model("--base-url", "{healthy_root}"),
        ("not a Chat Completions API", "HTTP 404", "ends in /v1"),
    ),
    Case(
        "a refused API key",
        _model("--base-url", "{refusing}"),
        ("HTTP 401", "Incorrect API key", "API key"),
        env={"OPENAI_API_KEY": KEY},
    ),
    Case(
        "a base URL that is not a URL",
        _model("--base-url", "localhost:8000"),
        ("localhost:8000", "http://host:port/v1"),
    ),
    Case(
        "read-only cache with an empty cache",
        _run_args(
            "--llm",
            "openai:any",
            "--base-url",
            "{healthy}",
            "--cache",
            "read-only",
            "--cache-dir",
            "{empty_cache}",
            "--limit",
            "2",
        ),
        ("cache miss in read-only mode", "read-write"),
    ),
    Case(
        "read-only cache that does not exist",
        _run_args(
            "--llm", "openai:any", "--base-url", "{healthy}", "--cache", "read-only", "--cache-dir", "{work}/no_cache"
        ),
        ("no response cache", "read-write"),
    ),
    Case(
        "bad MAPGPT_BACKOFF_BASE_S",
        _model(),
        ("$MAPGPT_BACKOFF_BASE_S", "'soon'"),
        env={"MAPGPT_BACKOFF_BASE_S": "soon"},
    ),
    # -- flag values
    Case("negative --limit", _run_args("--limit", "-3"), ("--limit", "positive", "-3")),
    Case("zero --limit", _run_args("--limit", "0"), ("--limit", "positive")),
    Case("--max-connections 0", _run_args("--max-connections", "0"), ("--max-connections", "at least 1")),
    Case("--max-steps 0", _run_args("--max-steps", "0"), ("--max-steps", "at least 1")),
    Case("--cost-limit -1", _run_args("--cost-limit", "-1"), ("--cost-limit", "positive")),
    Case("--rpm 0", _model("--rpm", "0"), ("--rpm", "positive")),
    Case("--tpm 0", _model("--tpm", "0"), ("--tpm", "positive")),
    Case("--max-tokens 0", _model("--max-tokens", "0"), ("--max-tokens", "positive")),
    Case("--timeout 0", _model("--timeout", "0"), ("--timeout", "positive")),
    Case("--max-attempts 0", _model("--max-attempts", "0"), ("--max-attempts", "at least 1")),
    Case("--max-retry-time -1", _model("--max-retry-time", "-1"), ("--max-retry-time", "0 or more")),
    Case("--stop-after -1", _model("--stop-after", "-1"), ("--stop-after", "0 or more")),
    Case("unknown --llm", _run_args("--llm", "gpt-5-ultra"), ("unknown --llm 'gpt-5-ultra'", "openai:<model>")),
    Case("unknown --map", _model("--map", "metric"), ("--map", "'metric'", "topological")),
    Case("unknown --planning", _model("--planning", "greedy"), ("--planning", "'greedy'", "adaptive")),
    Case("unknown --cache", _model("--cache", "sometimes"), ("--cache", "'sometimes'", "read-only")),
    Case("unknown --observations", _model("--observations", "video"), ("--observations", "'video'", "text")),
    Case("unknown --output", _model("--output", "yaml"), ("--output", "'yaml'", "json")),
    # -- scoring and replay
    Case(
        "submission with a non-adjacent move",
        ("score", "{jump_sub}", "--split", "demo", "--allow-partial"),
        ("episode 9001_0", "jumps from", "not joined by a navigation-graph edge"),
    ),
    Case(
        "submission with an unknown viewpoint",
        ("score", "{unknown_vp_sub}", "--split", "demo", "--allow-partial"),
        ("episode 9001_0", "nosuchviewpoint", "not included viewpoints"),
    ),
    Case(
        "truncated submission JSON",
        ("score", "{truncated_sub}", "--split", "demo"),
        ("submission file {truncated_sub}", "truncated or corrupt"),
    ),
    Case(
        "score of a folder that is not a run",
        ("score", "{not_a_run}"),
        ("{not_a_run}", "not a run directory", "mapgpt run"),
    ),
    Case(
        "score of a file that does not exist",
        ("score", "{work}/nothing.json"),
        ("{work}/nothing.json", "does not exist"),
    ),
    Case(
        "--out under a file",
        _run_args("--llm", "stop", "--out", "{afile}/run"),
        ("cannot write {afile}/run", "{afile} is a file, not a folder"),
    ),
    Case(
        "export into a folder that does not exist",
        ("export", "{stop_run}", "--out", "{work}/no/such/folder/submission.json"),
        ("cannot write {work}/no/such/folder/submission.json", "folder {work}/no/such/folder does not exist"),
    ),
    Case(
        "misspelled --dataset",
        _run_args("--dataset", "reverei"),
        ("unknown dataset 'reverei'", "did you mean reverie?"),
    ),
    Case(
        "--episodes-file holding a JSON object",
        _run_args("--split", "val_unseen", "--episodes-file", "{json_object}"),
        ("{json_object}", "holds a JSON object", "list of instruction ids"),
    ),
    Case(
        "--episodes-file naming a folder",
        _run_args("--episodes-file", "{empty}"),
        ("--episodes-file {empty} is a folder",),
    ),
    Case("score with an unknown --format", ("score", "{stop_run}", "--format", "xml"), ("--format 'xml'", "markdown")),
    Case(
        "replay of an unknown episode id",
        ("replay", "999_9", "--run", "{stop_run}"),
        ("episode 999_9", "{stop_run}", "9001_0"),
    ),
    Case(
        "report page under a file",
        ("report", "{stop_run}", "--out", "{afile}/page.html"),
        ("cannot write {afile}/page.html", "{afile} is a file, not a folder"),
    ),
    Case(
        "replay map into a folder that does not exist",
        ("replay", "9001_0", "--run", "{stop_run}", "--png", "{work}/no/such/folder/map.png"),
        ("cannot write {work}/no/such/folder/map.png", "folder {work}/no/such/folder does not exist"),
    ),
    # -- agents and their options
    Case("unknown --agent", _run_args("--agent", "heuristc"), ("--agent 'heuristc'", "did you mean heuristic?")),
    Case(
        "unknown agent option",
        _run_args("--agent", "random", "--agent-option", "mvoes=2"),
        ("random has no option 'mvoes'", "did you mean moves?", "moves (int), actions (int)"),
    ),
    Case(
        "agent option of the wrong type",
        _run_args("--agent", "random", "--agent-option", "moves=many"),
        ("moves takes int", "'many'", "actions (int)"),
    ),
    Case("agent option without a value", _run_args("--agent-option", "moves"), ("KEY=VALUE", "'moves'")),
    Case("--agent mapgpt without a model", _run_args("--agent", "mapgpt"), ("--agent mapgpt needs a model", "--llm")),
    Case("agents show an unknown agent", ("agents", "show", "oracel"), ("'oracel'", "did you mean oracle?")),
    # -- dry-run estimates
    Case("--like without --dry-run", _run_args("--like", "{stop_run}"), ("--like", "--dry-run")),
    Case(
        "dry run of an agent that calls no model",
        _run_args("--dry-run", "--llm", "heuristic"),
        ("--dry-run", "heuristic", "calls no model"),
    ),
    Case(
        "dry run --like a run without model replies",
        _run_args("--dry-run", "--llm", "openai:any", "--observations", "text", "--like", "{stop_run}"),
        ("--like {stop_run}", "no finished episode with model replies"),
    ),
    Case(
        "dry run --like a folder that is not a run",
        _run_args("--dry-run", "--llm", "openai:any", "--observations", "text", "--like", "{not_a_run}"),
        ("{not_a_run}", "not a run directory"),
    ),
    Case(
        "dry run with a non-positive --latency-guess",
        _run_args("--dry-run", "--llm", "openai:any", "--observations", "text", "--latency-guess", "0"),
        ("--latency-guess", "positive"),
    ),
    Case(
        "dry run with an unknown --format",
        _run_args("--dry-run", "--llm", "openai:any", "--format", "xml"),
        ("--format", "table, json", "'xml'"),
    ),
]


# -- the work folder the cases point at -----------------------------------------------------------------


def _pose(x: float, y: float) -> list[float]:
    return [1, 0, 0, x, 0, 1, 0, y, 0, 0, 1, 1.5, 0, 0, 0, 1]


def _tiny_data(root: Path, *, dangling: bool = False, start: str = "a") -> Path:
    """A three-viewpoint corridor a-b-c with one R2R val_unseen episode from `start` to c."""
    ids = ["a", "b", "c"]
    links = {"a": {"b"}, "b": {"a", "c"}, "c": {"b"}}
    records = []
    for k, vp in enumerate(ids):
        flags = [other in links[vp] for other in ids]
        records.append(
            {
                "image_id": vp,
                "pose": _pose(2.0 * k, 0.0),
                "included": True,
                "visible": flags,
                "unobstructed": flags[:2] if dangling and vp == "c" else flags,
                "height": 1.5,
            }
        )
    (root / "connectivity").mkdir(parents=True)
    (root / "connectivity" / "tiny_connectivity.json").write_text(json.dumps(records))
    (root / "connectivity" / "scans.txt").write_text("tiny\n")
    episode = {
        "scan": "tiny",
        "path_id": 7,
        "path": [start, "b", "c"],
        "heading": 0.0,
        "distance": 4.0,
        "instructions": ["Walk down the corridor and stop at its end."],
    }
    (root / "R2R").mkdir()
    (root / "R2R" / "R2R_val_unseen.json").write_text(json.dumps([episode]))
    return root


def _submissions(work: Path) -> dict[str, Path]:
    episode = next(ep for ep in load_episodes(DEMO_DATA_DIR, "r2r", "demo") if ep.instr_id == "9001_0")
    scan = load_scan(DEMO_DATA_DIR, episode.scan)
    start = episode.start_viewpoint
    far = next(vp for vp in scan.viewpoints if vp != start and not scan.is_edge(start, vp))
    entries = {
        "jump_sub": [[start, 0.0, 0.0], [far, 0.0, 0.0]],
        "unknown_vp_sub": [[start, 0.0, 0.0], ["nosuchviewpoint", 0.0, 0.0]],
    }
    paths = {}
    for name, trajectory in entries.items():
        paths[name] = work / f"{name}.json"
        paths[name].write_text(json.dumps([{"instr_id": "9001_0", "trajectory": trajectory}]))
    whole = json.dumps([{"instr_id": "9001_0", "trajectory": [[start, 0.0, 0.0]]}] * 3)
    paths["truncated_sub"] = work / "truncated_sub.json"
    paths["truncated_sub"].write_text(whole[: len(whole) // 2])
    return paths


def _closed_port_url() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"http://127.0.0.1:{sock.getsockname()[1]}/v1"


def _refuse_key(request: dict[str, Any]) -> str:
    raise ScriptedHTTPError(401, f"Incorrect API key provided: {KEY}. You can find your API key at the dashboard.")


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory: pytest.TempPathFactory, data_dir: Path) -> dict[str, dict[str, Any]]:
    work = tmp_path_factory.mktemp("bad_input")
    paths: dict[str, str] = {"work": str(work), "real": str(data_dir)}
    (work / "empty").mkdir()
    paths["empty"] = str(work / "empty")
    (work / "afile").write_text("not a folder\n")
    paths["afile"] = str(work / "afile")
    (work / "object.json").write_text('{"4332_0": true}')
    paths["json_object"] = str(work / "object.json")
    paths["corrupt"] = str(_tiny_data(work / "corrupt"))
    (work / "corrupt" / "R2R" / "R2R_val_unseen.json").write_text('[{"scan": "tiny", "path": ["a", }]')
    paths["truncated"] = str(_tiny_data(work / "truncated"))
    annotation = work / "truncated" / "R2R" / "R2R_val_unseen.json"
    annotation.write_bytes(annotation.read_bytes()[:60])
    paths["dangling"] = str(_tiny_data(work / "dangling", dangling=True))
    paths["stray"] = str(_tiny_data(work / "stray", start="nowhere"))
    (work / "images").mkdir()
    paths["images"] = str(work / "images")
    (work / "captions.json").write_text('{"demo_house_x": "a hall"')
    paths["captions"] = str(work / "captions.json")
    (work / "prices.json").write_text('{"gpt-4o": {"input_per_1m_usd": ')
    paths["prices"] = str(work / "prices.json")
    (work / "not_a_run").mkdir()
    (work / "not_a_run" / "notes.txt").write_text("my own files\n")
    paths["not_a_run"] = str(work / "not_a_run")
    (work / "empty_cache").mkdir()
    ResponseCache(work / "empty_cache" / "responses.sqlite").close()
    paths["empty_cache"] = str(work / "empty_cache")
    paths.update({k: str(v) for k, v in _submissions(work).items()})
    paths["stop_run"] = str(work / "stop_run")
    made = run_cli(["run", "--llm", "stop", "--limit", "3", "--out", paths["stop_run"], "--quiet"], cli_env(), work)
    assert made.returncode == 0, made.stderr
    paths["closed"] = _closed_port_url()

    with (
        ScriptedChatServer(HashedModel()) as healthy,
        ScriptedChatServer(faults=FaultPlan(rate=1.0, kinds=("html",))) as html,
        ScriptedChatServer(_refuse_key) as refusing,
    ):
        paths.update(
            healthy=healthy.base_url,
            healthy_root=healthy.base_url[: -len("/v1")],
            html=html.base_url,
            refusing=refusing.base_url,
        )

        def attempt(case: Case) -> dict[str, Any]:
            args = [a.format(**paths) for a in case.args]
            # The default retry backoff: failing fast must not depend on a test setting.
            env = cli_env(**case.env)
            # A folder each keeps the cases' default run directories apart.
            cwd = work / "cwd" / hashlib.sha256(case.name.encode()).hexdigest()[:12]
            cwd.mkdir(parents=True, exist_ok=True)
            started = time.monotonic()
            result = run_cli(args, env, cwd)
            return {"result": result, "elapsed_s": time.monotonic() - started, "paths": paths}

        # In-process runs share the interpreter's stdout, stderr and environment: one at a time.
        results = {case.name: attempt(case) for case in CASES}
        results["_requests"] = {"refusing": refusing.requests}
    return results


def test_there_are_at_least_thirty_cases():
    assert len(CASES) >= 30 and len({c.name for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_fails_with_one_clear_line(case: Case, outcomes):
    outcome = outcomes[case.name]
    result, paths = outcome["result"], outcome["paths"]
    assert result.returncode != 0, result.stdout + result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    lines = stderr_lines(result)
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ")
    for fragment in case.fragments:
        assert fragment.format(**paths) in lines[0], lines[0]
    assert outcome["elapsed_s"] < case.within_s
    if case.leaves_no_run_dir is not None:
        assert not Path(case.leaves_no_run_dir.format(**paths)).exists()


def test_a_refused_key_stops_the_run_at_once_and_is_redacted(outcomes):
    line = stderr_lines(outcomes["a refused API key"]["result"])[0]
    assert KEY not in line and "Incorrect API key provided: ***" in line
    # The first answer stopped the run: no episode went on to ask again and again.
    assert len(outcomes["_requests"]["refusing"]) <= 8


def test_a_key_revoked_mid_run_stops_the_run_and_keeps_finished_episodes(tmp_path):
    model, answered = HashedModel(), []

    def revoke_after_30(request: dict[str, Any]) -> str:
        if len(answered) >= 30:
            raise ScriptedHTTPError(401, "Your API key has been revoked.")
        answered.append(1)
        return model(request)

    command = ["run", "--llm", "openai:any", "--cache", "off", "--max-connections", "2", "--out", str(tmp_path / "run")]
    with ScriptedChatServer(revoke_after_30) as srv:
        stopped = run_cli([*command, "--base-url", srv.base_url], cli_env(), tmp_path)
    saved = raw_lines(tmp_path / "run")
    assert stopped.returncode == 1 and "Traceback" not in stopped.stderr
    (line,) = stderr_lines(stopped)
    assert line.startswith("error: model server refused the request (HTTP 401): Your API key has been revoked.")
    assert saved and line.endswith(
        f"(run stopped; {len(saved)} finished episodes are saved in {tmp_path / 'run'}; the same command resumes)"
    )
    assert all(json.loads(raw)["status"] == "ok" for raw in saved)  # the refused episodes were not recorded
    with ScriptedChatServer(model) as srv:
        resumed = run_cli([*command, "--base-url", srv.base_url], cli_env(), tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert raw_lines(tmp_path / "run")[: len(saved)] == saved and len(raw_lines(tmp_path / "run")) == 60
