"""`mapgpt report`: the HTML page, checked in headless Chromium (file://, no network) and as data."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
from PIL import Image
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.paths import resolve_data_dir
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm import message_text
from mapgpt_cli.report.html import build_report, script_json, write_report
from mapgpt_cli.runs.store import load_run
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import Simulator
from mapgpt_cli.testing import ScriptedChatServer, ScriptedHTTPError, first_move_responder
from tests.report._support import write_run

CHROMIUM = Path("/usr/bin/chromium")
LIMIT = 8
runner = CliRunner()


def garbling_responder(api_error: str, garbled: set[str]):
    """The scripted first-move model, except: one episode's step-1 request is refused (an API error), and
    some episodes' step-2 replies carry no action (a parse fallback). Episodes are told apart by instruction."""

    def respond(request_json: dict[str, Any]) -> str:
        text = " ".join(message_text(m.get("content")) for m in request_json.get("messages", []))
        if "Action options (step 1)" in text and api_error in text:
            raise ScriptedHTTPError(400, "This model's maximum context length is 128000 tokens.")
        if "Action options (step 2)" in text and any(instruction in text for instruction in garbled):
            return "Thought: I am not sure where I am.\nI will think again."
        return first_move_responder(request_json)

    return respond


def _invoke(*args: str) -> None:
    result = runner.invoke(app, list(args), env={"OPENAI_BASE_URL": "", "OPENAI_API_KEY": ""})
    assert result.exit_code == 0, result.output


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Demo-house runs: the heuristic agent (text), and a scripted model shown images, some replies garbled."""
    root = tmp_path_factory.mktemp("html_runs")
    images = root / "views"
    scan = load_scan(resolve_data_dir(None, split="demo"), "demo_house")
    for k, vp in enumerate(scan.viewpoints):
        for cand in Simulator(scan, vp, 0.0).candidates():
            path = images / scan.scan_id / vp / f"{cand.view_index}.jpg"
            path.parent.mkdir(parents=True, exist_ok=True)
            Image.new("RGB", (32, 24), (40 + 4 * k, 90, 160)).save(path, "JPEG")
    _invoke(
        "run",
        "--split",
        "demo",
        "--llm",
        "heuristic",
        "--limit",
        str(LIMIT),
        "--out",
        str(root / "heuristic"),
        "--quiet",
    )
    demo = load_episodes(resolve_data_dir(None, split="demo"), "r2r", "demo")[:LIMIT]
    responder = garbling_responder(demo[0].instruction, {demo[2].instruction, demo[5].instruction})
    with ScriptedChatServer(responder) as server:
        _invoke(
            "run", "--split", "demo", "--llm", "openai:scripted-vision", "--observations", "images",
            "--images", str(images), "--base-url", server.base_url, "--cache", "off", "--max-steps", "6",
            "--limit", str(LIMIT), "--out", str(root / "vision"), "--quiet",
        )  # fmt: skip
    return {"root": root, "heuristic": root / "heuristic", "vision": root / "vision", "images": images}


@pytest.fixture(scope="module")
def pages(runs: dict[str, Path]) -> dict[str, Path]:
    root = runs["root"]
    out = {"both": root / "pages" / "both.html", "vision": root / "pages" / "vision.html"}
    out["both"].parent.mkdir()
    _invoke("report", str(runs["heuristic"]), str(runs["vision"]), "--out", str(out["both"]), "--resamples", "500")
    _invoke("report", str(runs["vision"]), "--out", str(out["vision"]))
    out["embedded"] = root / "pages" / "embedded.html"
    _invoke("report", str(runs["vision"]), "--out", str(out["embedded"]), "--embed-images")
    return out


def _payload(html: str) -> dict[str, Any]:
    match = re.search(r'<script type="application/json" id="episode-data">(.*?)</script>', html, re.S)
    assert match
    return json.loads(match.group(1))


# -- the page as data ---------------------------------------------------------------------------


def test_script_json_cannot_close_its_element() -> None:
    text = script_json({"instr": "go </script><script>alert(1)</script> & <!-- on"})
    assert "</" not in text and "<!--" not in text and json.loads(text)["instr"].startswith("go </script>")


def test_page_is_self_contained_and_lists_every_episode(runs: dict[str, Path], pages: dict[str, Path]) -> None:
    html = pages["both"].read_text()
    assert not re.search(r"(src|href)=\"(https?:)?//", html) and "@import" not in html
    ids = [line["instr_id"] for line in load_run(runs["heuristic"]).episodes]
    assert re.findall(r'<tr data-instr-id="([^"]+)"', html) == ids
    assert "Paired comparison" in html and "exact McNemar p =" in html
    data = _payload(html)
    assert [e["id"] for e in data["episodes"]] == ids


def test_steps_carry_options_thought_plan_and_distance(runs: dict[str, Path], pages: dict[str, Path]) -> None:
    data = _payload(pages["vision"].read_text())
    lines = {line["instr_id"]: line for line in load_run(runs["vision"]).episodes}
    for episode in data["episodes"]:
        line = lines[episode["id"]]
        assert len(episode["steps"]) == len(line["steps"])
        assert len(episode["map"]["walk"]) - 1 == line["metrics"]["steps"]
        first = episode["steps"][0]
        assert first["opts"] == line["steps"][0]["prompt"]["action_options"] and first["th"] and first["pl"]
        assert first["img"] and all(key in data["images"] for _, key in first["img"])
    # Links, not copies: relative to the page, and they resolve to the run's image files.
    src = next(iter(data["images"].values()))
    assert not src.startswith("data:") and (pages["vision"].parent / src).resolve().is_file()
    embedded = _payload(pages["embedded"].read_text())
    assert all(v.startswith("data:image/jpeg;base64,") for v in embedded["images"].values())


def test_size_budget(pages: dict[str, Path]) -> None:
    html = pages["vision"].read_text()
    episodes = html.count("<tr data-instr-id=")
    assert len(html.encode()) < 20_000 * episodes + 100_000  # ~2 MB per 100 episodes, plus the page itself


def test_bad_inputs(tmp_path: Path, runs: dict[str, Path]) -> None:
    with pytest.raises(ConfigError, match="not a run directory"):
        build_report([tmp_path / "nope"], tmp_path / "r.html")
    with pytest.raises(ConfigError, match="does not exist"):
        build_report([runs["heuristic"]], tmp_path / "missing" / "r.html")


def test_write_report_writes_the_page_it_was_built_for(tmp_path: Path, runs: dict[str, Path]) -> None:
    out = tmp_path / "r.html"
    built = build_report([runs["heuristic"]], out)
    size_bytes = write_report(built, out)
    assert out.read_text(encoding="utf-8") == built.html
    assert (size_bytes, built.runs) == (out.stat().st_size, 1)


def test_reverie_episode_names_its_target_and_every_goal(tmp_path: Path, data_dir: Path) -> None:
    instr_id = "4634_215_0"  # three goal viewpoints
    run = write_run(tmp_path / "rv", data_dir, dataset="reverie", split="val_unseen", ids=[instr_id], agent="mapgpt")
    built = build_report([run], tmp_path / "rv.html")
    (record,) = _payload(built.html)["episodes"]
    episode = next(ep for ep in load_episodes(data_dir, "reverie", "val_unseen") if ep.instr_id == instr_id)
    # The annotated name, then the id (this target's annotation names it "objects").
    assert record["target"] == f"objects (object {episode.target_obj_id})"
    assert len(record["map"]["goals"]) == len(episode.goal_viewpoints) == 3
    assert record["steps"][-1]["d"] == 0.0  # the greedy stand-in model stops on a goal viewpoint


# -- the page in a browser ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def browser():
    if not CHROMIUM.exists():
        pytest.fail("chromium is not installed: apt-get install -y chromium (see .ci/run)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
        yield chromium
        chromium.close()


def _open(browser, path: Path):
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    problems: list[str] = []
    requests: list[str] = []
    page.on("console", lambda m: problems.append(m.text) if m.type in ("error", "warning") else None)
    page.on("pageerror", lambda e: problems.append(str(e)))
    page.on("request", lambda r: requests.append(r.url))
    page.goto(path.as_uri())
    return page, problems, requests


def test_browser_rows_filters_and_map(browser, runs: dict[str, Path], pages: dict[str, Path]) -> None:
    page, problems, requests = _open(browser, pages["both"])
    lines = load_run(runs["heuristic"]).episodes
    rows = page.locator("table#episodes tbody tr")
    assert rows.count() == len(lines)

    wins = {line["instr_id"] for line in lines if line["metrics"]["success"]}
    page.select_option("#filter-outcome", "success")
    visible = [r.get_attribute("data-instr-id") for r in page.locator("table#episodes tbody tr:visible").all()]
    assert set(visible) == wins
    page.select_option("#filter-outcome", "failure")
    assert page.locator("table#episodes tbody tr:visible").count() == len(lines) - len(wins)
    page.select_option("#filter-outcome", "")
    word = lines[0]["instruction"].split()[-1].strip(".").lower()
    page.fill("#filter-text", word)
    expected = [line["instr_id"] for line in lines if word in line["instruction"].lower()]
    assert [r.get_attribute("data-instr-id") for r in page.locator("table#episodes tbody tr:visible").all()] == expected
    page.fill("#filter-text", "")

    for line in lines[:3]:
        page.click(f'tr[data-instr-id="{line["instr_id"]}"]')
        section = page.locator(f'section[data-episode="{line["instr_id"]}"]')
        assert section.locator("svg .move").count() == line["metrics"]["steps"]
        assert section.locator(".step").count() == len(line["steps"])
        assert line["instruction"] in section.locator(".instruction").text_content()
    page.click("#episodes th:nth-child(4)")  # sort by NE
    ne = [
        float(v)
        for v in page.locator("table#episodes tbody tr td:nth-child(4)").evaluate_all("c => c.map(x => x.dataset.v)")
    ]
    assert ne == sorted(ne)
    assert problems == [] and requests == [pages["both"].as_uri()]


def test_browser_fallback_filter_and_images(browser, runs: dict[str, Path], pages: dict[str, Path]) -> None:
    lines = load_run(runs["vision"]).episodes
    fallback = [
        line["instr_id"] for line in lines if any(s["parse_status"].startswith("fallback") for s in line["steps"])
    ]
    assert 0 < len(fallback) < len(lines)
    api_errors = [line["instr_id"] for line in lines if line["status"] == "api_error"]
    assert len(api_errors) == 1
    page, problems, requests = _open(browser, pages["embedded"])
    page.select_option("#filter-outcome", "parse_fallback")
    assert [r.get_attribute("data-instr-id") for r in page.locator("table#episodes tbody tr:visible").all()] == fallback
    page.select_option("#filter-outcome", "api_error")
    assert [
        r.get_attribute("data-instr-id") for r in page.locator("table#episodes tbody tr:visible").all()
    ] == api_errors
    page.click(f'tr[data-instr-id="{api_errors[0]}"]')
    assert "maximum context length" in page.locator(f'section[data-episode="{api_errors[0]}"]').text_content()
    page.select_option("#filter-outcome", "parse_fallback")
    page.click(f'tr[data-instr-id="{fallback[0]}"]')
    section = page.locator(f'section[data-episode="{fallback[0]}"]')
    assert section.locator("img").count() > 0 and "fallback" in section.text_content()
    assert section.locator("img").first.evaluate("img => img.decode().then(() => img.naturalWidth)") > 0
    assert problems == [] and [u for u in requests if not u.startswith("data:")] == [pages["embedded"].as_uri()]
