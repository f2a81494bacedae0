"""`mapgpt analyze` on held-out val_unseen runs, checked against an independent reading of its rules.

The runs (heuristic, random with two seeds, oracle, stop, a REVERIE heuristic run and a model
served by a loopback scripted server with some garbled replies and some refused requests) are
made in-process once per module. The expected class, tags and step numbers of every episode are
computed here from the raw connectivity, episode and bounding-box files with networkx, without
the package's graph, metrics or outcome code.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import networkx as nx
import pytest
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.llm import message_text
from mapgpt_cli.testing import ScriptedChatServer, ScriptedHTTPError, parse_action_options

LIMIT = 40
REVERIE_LIMIT = 30
THRESHOLD_M = 3.0
CLASSES = ("error", "success", "passed_goal", "no_stop", "stopped_early", "lost")
R2R_RUNS = ("heuristic", "random0", "random3_short", "oracle", "stop", "model")

runner = CliRunner()


def scripted_model(request: dict[str, Any]) -> str:
    """Choose an option by the prompt's hash; about one reply in nine has no action, one request in 25 is refused."""
    messages = [m for m in request.get("messages", []) if isinstance(m, dict)]
    user = "\n".join(message_text(m.get("content")) for m in messages if m.get("role") == "user")
    digest = int(hashlib.sha256(user.encode("utf-8")).hexdigest(), 16)
    if digest % 25 == 0:
        raise ScriptedHTTPError(400, "This model's maximum context length is 128000 tokens.")
    if digest % 9 == 0:
        return "Thought: I cannot tell where I am.\nI will look again."
    options = parse_action_options(user)
    label, _ = options[digest % len(options)]
    return f"Thought: option {label} looks right.\nNew Planning: keep going.\nAction: {label}"


def invoke(*args: str, env: dict[str, str], code: int = 0) -> Any:
    result = runner.invoke(app, list(args), env=env)
    assert result.exit_code == code, result.output
    return result


@pytest.fixture(scope="module")
def env(data_dir: Path) -> dict[str, str]:
    return {"MAPGPT_DATA": str(data_dir), "OPENAI_BASE_URL": "", "OPENAI_API_KEY": ""}


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory, env: dict[str, str]) -> Iterator[dict[str, Path]]:
    root = tmp_path_factory.mktemp("analyze_runs")
    common = ["--split", "val_unseen", "--quiet"]
    made = {
        "heuristic": ["--llm", "heuristic", "--limit", str(LIMIT)],
        "random0": ["--llm", "random", "--seed", "0", "--limit", str(LIMIT)],
        "random3_short": ["--llm", "random", "--seed", "3", "--max-steps", "3", "--limit", str(LIMIT)],
        "oracle": ["--llm", "oracle", "--limit", str(LIMIT)],
        "stop": ["--llm", "stop", "--limit", str(LIMIT)],
        "heuristic_20": ["--llm", "heuristic", "--limit", "20"],
        "reverie": ["--llm", "heuristic", "--dataset", "reverie", "--limit", str(REVERIE_LIMIT)],
    }
    for name, args in made.items():
        invoke("run", *common, *args, "--out", str(root / name), env=env)
    with ScriptedChatServer(scripted_model) as server:
        invoke(
            "run", *common, "--llm", "openai:any", "--base-url", server.base_url, "--objects", "annotations",
            "--cache", "off", "--max-steps", "8", "--planning", "action", "--limit", str(LIMIT), "--out", str(root / "model"),
            env=env,
        )  # fmt: skip
    yield {name: root / name for name in [*made, "model"]}


# -- the independent reading ---------------------------------------------------------------------


class Truth:
    """Graphs, reference paths and goal sets read straight from the data files."""

    def __init__(self, data_dir: Path) -> None:
        self.data_dir = data_dir
        self.graphs: dict[str, nx.Graph] = {}
        self.boxes: dict[str, dict[str, Any]] = {}
        self.episodes: dict[str, tuple[str, list[str], set[str]]] = {}  # instr_id -> scan, path, goals
        for item in json.loads((data_dir / "R2R" / "R2R_val_unseen.json").read_text()):
            for k in range(len(item["instructions"])):
                self.episodes[f"r2r:{item['path_id']}_{k}"] = (item["scan"], item["path"], {item["path"][-1]})
        self.reverie = {
            item["id"]: item for item in json.loads((data_dir / "REVERIE" / "REVERIE_val_unseen.json").read_text())
        }

    def _sees(self, item: dict[str, Any]) -> set[str]:
        """The viewpoints whose annotation lists the target in at least one view."""
        scan = item["scan"]
        if scan not in self.boxes:
            self.boxes[scan] = json.loads((self.data_dir / "REVERIE" / "bbox" / f"{scan}.json").read_text())
        target = str(item["objId"])
        return {vp for vp, objects in self.boxes[scan].items() if objects.get(target, {}).get("visible_pos")}

    def episode(self, dataset: str, instr_id: str) -> tuple[str, list[str], set[str]]:
        if dataset == "r2r":
            return self.episodes[f"r2r:{instr_id}"]
        item = self.reverie[instr_id.rsplit("_", 1)[0]]
        return item["scan"], item["path"], self._sees(item)

    def graph(self, scan: str) -> nx.Graph:
        if scan not in self.graphs:
            nodes = json.loads((self.data_dir / "connectivity" / f"{scan}_connectivity.json").read_text())
            g = nx.Graph()
            xyz = {n["image_id"]: (n["pose"][3], n["pose"][7], n["pose"][11]) for n in nodes}
            for n in nodes:
                if not n["included"]:
                    continue
                g.add_node(n["image_id"])
                for j, open_ in enumerate(n["unobstructed"]):
                    if open_ and nodes[j]["included"]:
                        g.add_edge(
                            n["image_id"],
                            nodes[j]["image_id"],
                            weight=math.dist(xyz[n["image_id"]], xyz[nodes[j]["image_id"]]),
                        )
            self.graphs[scan] = g
        return self.graphs[scan]

    def expected(self, dataset: str, line: dict[str, Any]) -> dict[str, Any]:
        scan, path, goals = self.episode(dataset, line["instr_id"])
        g = self.graph(scan)
        d = nx.multi_source_dijkstra_path_length(g, goals & set(g), weight="weight")
        p = nx.multi_source_dijkstra_path_length(g, set(path) & set(g), weight="weight")
        trajectory = [entry[0] for entry in line["trajectory"]]
        steps = line["steps"]
        dist = [d.get(vp, math.inf) for vp in trajectory]
        stopped = bool(steps) and steps[-1]["action"] == "stop" and steps[-1]["parse_status"] != "image_limit"
        # REVERIE succeeds at a viewpoint that sees the target (its SR), R2R within 3 m of the goal.
        radius = 0.0 if dataset == "reverie" else THRESHOLD_M
        if line["status"] not in ("ok", "parse_fallback"):
            cls = "error"
        elif dist[-1] <= radius:
            cls = "success"
        elif min(dist) <= radius:
            cls = "passed_goal"
        elif not stopped:
            cls = "no_stop"
        elif p.get(trajectory[-1], math.inf) <= THRESHOLD_M:
            cls = "stopped_early"
        else:
            cls = "lost"
        walk = [vp for k, vp in enumerate(trajectory) if k == 0 or trajectory[k - 1] != vp]
        tags = []
        if len(set(walk)) < len(walk):
            tags.append("revisit")
        if line["status"] == "parse_fallback" or any(s["parse_status"].startswith("fallback") for s in steps):
            tags.append("fallback")
        if any(len(s["moved_to"]) > 1 for s in steps):
            tags.append("backtrack")
        visits = [(trajectory[0], None)] + [(vp, s["step"]) for s in steps for vp in s["moved_to"]]
        assert [vp for vp, _ in visits] == trajectory, line["instr_id"]  # one trajectory entry per viewpoint walked
        tail = 0  # visits at the end that are all off the route
        while tail < len(visits) and p.get(visits[-1 - tail][0], math.inf) > THRESHOLD_M:
            tail += 1
        left = visits[len(visits) - tail][1] if 0 < tail < len(visits) else None
        best = min(range(len(visits)), key=lambda k: (d.get(visits[k][0], math.inf), k))
        return {
            "class": cls,
            "tags": tags,
            "left_route_step": left,
            "closest_step": visits[best][1],
            "final_m": pytest.approx(dist[-1]) if math.isfinite(dist[-1]) else None,
        }


@pytest.fixture(scope="module")
def truth(data_dir: Path) -> Truth:
    return Truth(data_dir)


def lines(run_dir: Path) -> dict[str, dict[str, Any]]:
    return {
        json.loads(raw)["instr_id"]: json.loads(raw) for raw in (run_dir / "episodes.jsonl").read_text().splitlines()
    }


def analyze_json(*run_dirs: Path, env: dict[str, str]) -> dict[str, Any]:
    result = invoke("analyze", *map(str, run_dirs), "--format", "json", "--resamples", "200", env=env)
    return json.loads(result.stdout)


@pytest.fixture(scope="module")
def together(runs: dict[str, Path], env: dict[str, str]) -> dict[str, Any]:
    """The R2R runs analysed together, the heuristic the baseline."""
    return analyze_json(*(runs[name] for name in R2R_RUNS), env=env)


# -- the tests -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", [*R2R_RUNS, "reverie"])
def test_every_episode_matches_the_independent_reading(
    name: str, runs: dict[str, Path], truth: Truth, env: dict[str, str]
) -> None:
    report = analyze_json(runs[name], env=env)
    (run,) = report["runs"]
    by_id = lines(runs[name])
    assert [o["instr_id"] for o in run["outcomes"]] == list(by_id)
    dataset = "reverie" if name == "reverie" else "r2r"
    for outcome in run["outcomes"]:
        expected = truth.expected(dataset, by_id[outcome["instr_id"]])
        got = {key: outcome[key] for key in expected}
        assert got == expected, outcome["instr_id"]
    # The classes partition the episodes.
    counts = {cls: run["classes"][cls]["count"] for cls in CLASSES}
    assert sum(counts.values()) == run["episodes"] == len(by_id)
    assert counts == {cls: sum(o["class"] == cls for o in run["outcomes"]) for cls in CLASSES}
    assert sum(run["classes"][cls]["share"] for cls in CLASSES) == pytest.approx(100.0)


def test_the_runs_cover_every_class_and_tag(together: dict[str, Any]) -> None:
    """Otherwise the per-episode comparison could pass without exercising a rule."""
    seen_classes = {o["class"] for run in together["runs"] for o in run["outcomes"]}
    seen_tags = {t for run in together["runs"] for o in run["outcomes"] for t in o["tags"]}
    assert seen_classes == set(CLASSES)
    assert seen_tags == {"revisit", "fallback", "backtrack"}
    left = [o["left_route_step"] for run in together["runs"] for o in run["outcomes"]]
    assert None in left and any(step is not None and step > 0 for step in left)


def test_transition_matrix_sums_to_each_runs_class_counts(together: dict[str, Any]) -> None:
    baseline, *others = together["runs"]
    assert together["baseline"] == baseline["name"] == "heuristic"
    assert [t["run"] for t in together["transitions"]] == [r["name"] for r in others]
    for t, run in zip(together["transitions"], others, strict=True):
        matrix = t["matrix"]
        for cls in CLASSES:
            assert sum(matrix[cls].values()) == baseline["classes"][cls]["count"]
            assert sum(matrix[a][cls] for a in CLASSES) == run["classes"][cls]["count"]
        # Each cell counts the episodes with that pair of classes.
        theirs = {o["instr_id"]: o["class"] for o in run["outcomes"]}
        for a in CLASSES:
            for b in CLASSES:
                assert matrix[a][b] == sum(o["class"] == a and theirs[o["instr_id"]] == b for o in baseline["outcomes"])


def first_difference(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> int | None:
    def key(step: dict[str, Any]) -> tuple[Any, ...]:
        return step["viewpoint"], tuple(step["moved_to"]), step["action"] == "stop"

    for k in range(max(len(a), len(b))):
        if k >= len(a) or k >= len(b) or key(a[k]) != key(b[k]):
            return k
    return None


def test_fixed_and_broke_lists_with_their_first_differing_step(together: dict[str, Any], runs: dict[str, Path]) -> None:
    baseline = {o["instr_id"]: o["class"] for o in together["runs"][0]["outcomes"]}
    base_lines = lines(runs["heuristic"])
    for t, run in zip(together["transitions"], together["runs"][1:], strict=True):
        theirs = {o["instr_id"]: o["class"] for o in run["outcomes"]}
        run_lines = lines(runs[t["run"]])
        fixed = [i for i in baseline if baseline[i] != "success" and theirs[i] == "success"]
        broke = [i for i in baseline if baseline[i] == "success" and theirs[i] != "success"]
        assert [c["instr_id"] for c in t["fixed"]] == fixed
        assert [c["instr_id"] for c in t["broke"]] == broke
        for change in t["fixed"] + t["broke"]:
            i = change["instr_id"]
            assert (change["before"], change["after"]) == (baseline[i], theirs[i])
            assert change["first_difference"] == first_difference(base_lines[i]["steps"], run_lines[i]["steps"])
    oracle = next(t for t in together["transitions"] if t["run"] == "oracle")
    assert len(oracle["fixed"]) == sum(c != "success" for c in baseline.values()) > 0


def test_table_markdown_csv_and_latex_agree_with_the_counts(runs: dict[str, Path], env: dict[str, str]) -> None:
    pair = (str(runs["heuristic"]), f"rnd={runs['random0']}")
    report = analyze_json(runs["heuristic"], runs["random0"], env=env)
    counts = {cls: report["runs"][1]["classes"][cls]["count"] for cls in CLASSES}
    csv_rows = invoke("analyze", *pair, "--format", "csv", "--resamples", "200", env=env).stdout.splitlines()
    assert csv_rows[0].startswith("run,kind,name,count,share")
    for cls, count in counts.items():
        assert any(row.startswith(f"rnd,class,{cls},{count},") for row in csv_rows), cls
    table = invoke("analyze", *pair, "--resamples", "200", env=env).stdout
    assert "heuristic (baseline, rows) -> rnd (columns)" in table and "rnd fixed" in table
    markdown = invoke("analyze", *pair, "--format", "markdown", "--resamples", "200", env=env).stdout
    assert f"| rnd | lost | {counts['lost']} |" in markdown
    latex = invoke("analyze", *pair, "--format", "latex", "--resamples", "200", env=env).stdout
    assert "\\begin{tabular}" in latex and "stopped\\_early" in latex


def test_replay_against_marks_the_first_differing_step(
    together: dict[str, Any], runs: dict[str, Path], env: dict[str, str]
) -> None:
    oracle = next(t for t in together["transitions"] if t["run"] == "oracle")
    change = next(c for c in oracle["fixed"] if c["first_difference"] is not None)
    result = invoke(
        "replay", change["instr_id"], "--run", str(runs["heuristic"]), "--against", str(runs["oracle"]), env=env
    )
    out = result.stdout
    assert f"first differ at step {change['first_difference']}" in out
    assert f"> {change['first_difference']} " in out
    assert f"heuristic (heuristic (no model)): {change['before']}" in out and "oracle (oracle): success" in out


def test_bad_input_is_one_line_and_a_non_zero_exit(runs: dict[str, Path], env: dict[str, str], tmp_path: Path) -> None:
    def error(*args: str) -> str:
        result = invoke(*args, env=env, code=1)
        return str(result.exception)

    message = error("analyze", str(runs["heuristic"]), str(runs["heuristic_20"]))
    assert "other episodes than the baseline" in message and "20 of the baseline" in message and "\n" not in message
    message = error("analyze", str(runs["heuristic"]), str(runs["reverie"]))
    assert "reverie val_unseen" in message and "same dataset and split" in message
    assert "does not exist" in error("analyze", str(tmp_path / "nowhere"))
    assert "unknown --format 'xml'" in error("analyze", str(runs["heuristic"]), "--format", "xml")
    assert "episode 1_0 is not in run" in error(
        "replay", "1_0", "--run", str(runs["stop"]), "--against", str(runs["oracle"])
    )
