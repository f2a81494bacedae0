"""Record examples/navgpt-scripted: a NavGPT run on the demo house, its perception made by mapgpt's own pipeline.

Nothing here is written by a model. A loopback Chat Completions server answers with scripted
replies: captions drawn from each image's hash (mapgpt_cli/testing/scripted_captions.py) and
NavGPT's ReAct format (mapgpt_cli/testing/navgpt_responder.py), the obs_summarizer prompts
included. The steps are the ones a real NavGPT run takes:

1. `mapgpt views render --split demo --views navgpt`: NavGPT's 24 views per viewpoint (8
   directions x 3 elevations) from the packaged skyboxes, into a temporary folder;
2. `mapgpt views caption --views navgpt`: their captions into `captions.json` (shipped);
3. `mapgpt run --agent navgpt --captions captions.json`: the run, with the summaries, into
   `run-r2r/` and the response cache `cache/`.

Usage: python scripts/record_navgpt_example.py [--out examples/navgpt-scripted] [--port 18572] [--force]
The cache key holds the base URL, so a replay passes the same `--base-url` (run_args.json holds
the exact arguments); nothing has to listen there when every reply is in the cache.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sqlite3
import sys
import tempfile
from pathlib import Path
from typing import Any

from mapgpt_cli.cli.app import app
from mapgpt_cli.errors import MapgptError
from mapgpt_cli.testing import ScriptedChatServer
from mapgpt_cli.testing.navgpt_responder import navgpt_responder
from mapgpt_cli.testing.scripted_captions import caption_responder

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "examples" / "navgpt-scripted"
DEFAULT_PORT = 18572
MODEL = "openai:scripted-navgpt"
CAPTION_MODEL = "openai:scripted-vision"
CACHE_FILE = "responses.sqlite"
RUN_ARGS_FILE = "run_args.json"
CAPTIONS_FILE = "captions.json"
RUN = "run-r2r"
EPISODES = ("9001_0", "9003_1", "9004_2", "9007_0", "9010_1", "9016_2")
IMAGE_SIZE = ("320", "240")  # small: the captions are drawn from the bytes' hash, not read


def scripted_reply(request: dict[str, Any]) -> str:
    """Captions for requests carrying an image, NavGPT's replies for the rest."""
    for message in request.get("messages", []):
        content = message.get("content") if isinstance(message, dict) else None
        if isinstance(content, list) and any(isinstance(p, dict) and p.get("type") == "image_url" for p in content):
            return caption_responder(request)
    return navgpt_responder(request)


def run_args(base_url: str) -> list[str]:
    """The `mapgpt run` arguments of the recorded run (paths relative to the repository root)."""
    return [
        "run",
        "--agent",
        "navgpt",
        "--split",
        "demo",
        "--dataset",
        "r2r",
        "--llm",
        MODEL,
        "--base-url",
        base_url,
        "--episodes",
        ",".join(EPISODES),
        "--observations",
        "text",
        "--captions",
        f"examples/navgpt-scripted/{CAPTIONS_FILE}",
        "--max-connections",
        "2",
    ]


def _mapgpt(args: list[str]) -> None:
    from typer.testing import CliRunner

    result = CliRunner().invoke(app, args, catch_exceptions=False)
    if result.exit_code != 0:
        raise SystemExit(f"error: mapgpt {' '.join(args[:2])} failed:\n{result.output}")


def compact_cache(path: Path) -> None:
    """One file, no write-ahead log beside it, no free pages."""
    with sqlite3.connect(path) as db:
        db.execute("PRAGMA journal_mode=DELETE")
    with sqlite3.connect(path) as db:
        db.execute("VACUUM")


def record(out: Path, port: int, force: bool) -> dict[str, Any]:
    """Render, caption and run; returns the server's call count and the files written with their sizes."""
    if out.exists() and any(out.iterdir()):
        if not force:
            raise SystemExit(f"error: {out} already holds an example; pass --force to record it again")
        for name in ("cache", RUN, CAPTIONS_FILE, RUN_ARGS_FILE):
            target = out / name
            if target.is_dir():
                shutil.rmtree(target)
            elif target.exists():
                target.unlink()
    out.mkdir(parents=True, exist_ok=True)
    try:
        server = ScriptedChatServer(scripted_reply, port=port).start()
    except OSError as exc:
        raise SystemExit(f"error: cannot listen on 127.0.0.1:{port} ({exc.strerror}); free it or pass --port") from None
    base_url = server.base_url
    try:
        with tempfile.TemporaryDirectory(prefix="navgpt-views-") as tmp:
            views = Path(tmp) / "views"
            _mapgpt(
                ["views", "render", "--split", "demo", "--views", "navgpt", "--out", str(views)]
                + ["--width", IMAGE_SIZE[0], "--height", IMAGE_SIZE[1], "--jobs", "2"]
            )
            _mapgpt(
                ["views", "caption", "--images", str(views), "--split", "demo", "--views", "navgpt"]
                + ["--llm", CAPTION_MODEL, "--base-url", base_url, "--out", str(out / CAPTIONS_FILE)]
                + ["--cache", "off"]
            )
        args = run_args(base_url)
        _mapgpt([*args, "--cache-dir", str(out / "cache"), "--out", str(out / RUN), "--quiet"])
    finally:
        calls = server.request_count
        server.stop()
    compact_cache(out / "cache" / CACHE_FILE)
    for lock in out.glob("*/.lock"):  # a run directory's writer lock: nothing to ship
        lock.unlink()
    manifest = {
        "what": "Scripted replies, not a real model: scripts/record_navgpt_example.py answers NavGPT's prompts.",
        "base_url": base_url,
        "replay_flags": ["--cache", "read-only", "--cache-dir", "<a copy of cache/>"],
        "runs": {RUN: args},
    }
    (out / RUN_ARGS_FILE).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    sizes = {str(p.relative_to(out)): p.stat().st_size for p in sorted(out.rglob("*")) if p.is_file()}
    return {"http_calls": calls, "sizes": sizes, "total_bytes": sum(sizes.values())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help="example folder (default: examples/navgpt-scripted)"
    )
    parser.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help="loopback port of the scripted server; part of the cache key"
    )
    parser.add_argument("--force", action="store_true", help="replace an existing recording")
    args = parser.parse_args(argv)
    try:
        result = record(args.out, args.port, args.force)
    except MapgptError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    for name, size in result["sizes"].items():
        print(f"{size:>10,}  {name}")
    print(f"{result['total_bytes']:>10,}  total; {result['http_calls']} scripted replies")
    return 0


if __name__ == "__main__":
    sys.exit(main())
