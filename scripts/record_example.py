"""Record examples/scripted-gpt: small demo-house runs by two scripted policies, a fork, and the cache that replays them.

The replies come from a SCRIPTED responder behind a loopback Chat Completions server, not from
a real model: it reads MapGPT's prompt, matches the instruction's words against the objects the
prompt shows, and writes "Thought / Distance / New Planning / Action" text the way GPT does.
The runs use the packaged demo house (`--split demo`), so they need no data folder; the cache
lets anyone (and CI) reproduce them exactly with `--cache read-only` and no server.

A second policy, `scripted-gpt-patient` on a second loopback server, walks the R2R episodes too
(`run-r2r-patient`): it stops only when it sees the goal or three steps past the route's end.
`fork-r2r-patient-at2` is `mapgpt fork` of `run-r2r` at step 2 onto that policy: the worked
example of docs/analysis.md, replayed like the runs (its first two steps come from run-r2r's log).

A third run shows the views as images (`run-r2r-images`): they are rendered small from the
packaged demo skyboxes and the views of the walked viewpoints are shipped in `images/`, since the
cache key hashes the image bytes.

Usage: python scripts/record_example.py [--out examples/scripted-gpt] [--port 18571] [--force]
The cache key holds the base URL, so replays must pass the same `--base-url` (run_args.json
holds the exact arguments); nothing has to listen there when every reply is in the cache.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sqlite3
import sys
from pathlib import Path
from typing import Any

from mapgpt_cli.cli.app import app
from mapgpt_cli.errors import MapgptError
from mapgpt_cli.testing import ScriptedChatServer, parse_action_options

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "examples" / "scripted-gpt"
DEFAULT_PORT = 18571
MODEL = "openai:scripted-gpt"
PATIENT_MODEL = "openai:scripted-gpt-patient"  # the second policy, served one port up
PATIENT_RUN = "run-r2r-patient"
FORK_RUN = "fork-r2r-patient-at2"
FORK_AT = "2"
CACHE_FILE = "responses.sqlite"
RUN_ARGS_FILE = "run_args.json"
# Fixed episodes of the demo house: different routes, rooms and target objects.
EPISODES = {
    "r2r": ("9001_0", "9003_1", "9004_2", "9007_0", "9010_1", "9016_2"),
    "reverie": ("9101_18_0", "9103_58_1", "9106_67_0", "9114_23_2"),
}
MAX_CONNECTIONS = 4
# The image-mode run: R2R demo episodes shown as images, rendered small from the packaged demo
# skyboxes and shipped in the example (the cache key hashes the image bytes). The image limit
# makes the farther places fall back to text, so the recording shows that path too.
IMAGE_RUN = "run-r2r-images"
IMAGE_EPISODES = ("9001_0", "9004_2", "9010_1")
IMAGES_DIR = "images"  # inside the example folder
IMAGE_SIZE = ("320", "240")
IMAGE_QUALITY = "80"
IMAGE_LIMIT = "4"

# -- the scripted GPT-style responder ---------------------------------------------------------

_WORD = re.compile(r"[a-z]+")
_PLACE = re.compile(r"\bPlace (\d+)\b")
_FUNCTION_WORDS = frozenset(
    "a an the and or then to of on in into at by for from with past through next near until up down out "
    "go walk turn stop left right straight forward around back it its is are you your me my wait there "
    "which when where this that front side end top bottom middle".split()
)
# Rooms name where to go, not what to look for: they never appear in the object lists.
_ROOM_WORDS = frozenset(
    "room living dining hallway hall bedroom master bathroom kitchen office laundry entrance upstair".split()
)
_IRREGULAR = {"stairs": "stair", "shelves": "shelf", "books": "book", "flowers": "flower", "glasses": "glass"}
_DIRECTION_CUES = {
    "left": "turn left",
    "right": "turn right",
    "around": "turn around",
    "forward": "go forward",
    "straight": "go forward",
}
# When nothing it looks for is in view, it still stops once the route should be over.
R2R_EXTRA_STEPS = 1  # beyond one step per clause of the instruction
PATIENT_EXTRA_STEPS = 3  # the patient policy's
REVERIE_STEP_BUDGET = 8


def _norm(word: str) -> str:
    word = _IRREGULAR.get(word, word)
    return word[:-1] if len(word) > 3 and word.endswith("s") and not word.endswith("ss") else word


def _words(text: str) -> list[str]:
    return [_norm(w) for w in _WORD.findall(text.lower())]


def _content_words(text: str) -> list[str]:
    return [w for w in _words(text) if w not in _FUNCTION_WORDS]


def _objects(description: str) -> list[str]:
    """'a view which includes bed, mirror' -> ['bed', 'mirror']."""
    _, found, listed = description.partition("includes ")
    return [o.strip() for o in listed.split(",") if o.strip()] if found else []


_HEADERS = (
    "Instruction",
    "History",
    "Trajectory",
    "Map",
    "Supplementary Info",
    "Surroundings",
    "Previous Planning",
    r"Action options \(step \d+\)",
)
_NEXT_HEADER = "|".join(_HEADERS)


def _section(text: str, header: str) -> str:
    """The text after 'Header:' up to the next section header of the user message."""
    match = re.search(rf"^{re.escape(header)}:[ \n]?(.*?)(?=^(?:{_NEXT_HEADER}):|\Z)", text, re.M | re.S)
    return match.group(1).strip() if match else ""


def _user_text(request: dict[str, Any]) -> str:
    for message in reversed(request.get("messages", [])):
        if isinstance(message, dict) and message.get("role") == "user":
            content = message.get("content")
            if isinstance(content, str):
                return content
            return "\n".join(p.get("text", "") for p in content if isinstance(p, dict) and p.get("type") == "text")
    return ""


def _goal_words(instruction: str, reverie: bool) -> list[str]:
    """The words that name where to stop: the errand's object (REVERIE) or what follows 'stop' / 'wait' (R2R)."""
    lowered = instruction.lower()
    if reverie:
        # "Go to the kitchen and wipe the sink" / "In the bathroom, wipe the sink": the verb comes first.
        clause = re.split(r" and |,", lowered)[-1]
        return _content_words(clause)[1:] or _content_words(lowered)
    marks = list(re.finditer(r"\b(?:stop|wait)\b", lowered))
    if marks and _content_words(lowered[marks[-1].end() :]):
        return _content_words(lowered[marks[-1].end() :])
    sentences = [s for s in re.split(r"[.!?]", lowered) if s.strip()] or [lowered]
    return _content_words(sentences[-1])


def _matching(objects: list[str], words: set[str]) -> list[str]:
    return [o for o in objects if any(w in words for w in _words(o))]


def _join(items: list[str]) -> str:
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def patient_gpt_reply(request: dict[str, Any]) -> str:
    """The second policy: as scripted_gpt_reply, but it walks on longer before it stops unseen."""
    return scripted_gpt_reply(request, extra_steps=PATIENT_EXTRA_STEPS)


def scripted_gpt_reply(request: dict[str, Any], extra_steps: int = R2R_EXTRA_STEPS) -> str:
    """A GPT-style answer to one MapGPT prompt, chosen by matching the instruction against what is seen."""
    text = _user_text(request)
    options = parse_action_options(text)
    if not options:
        raise ValueError("the prompt has no action options")  # the server answers 500: a prompt bug shows
    reverie = "Surroundings:" in text
    instruction = _section(text, "Instruction")
    step_match = re.search(r"Action options \(step (\d+)\)", text)
    step = int(step_match.group(1)) if step_match else 0
    trajectory = [int(n) for n in re.findall(r"\d+", _section(text, "Trajectory"))]
    here = trajectory[-1] if trajectory else 0
    visited = set(trajectory)
    history = _section(text, "History")
    # The view that led here: the text after the history's last mention of this place.
    mentions = list(re.finditer(rf"\bPlace {here}\b", history))
    here_view = history[mentions[-1].end() :] if mentions else ""
    instruction_words = set(_content_words(instruction))
    goal_list = [w for w in _goal_words(instruction, reverie) if w not in _ROOM_WORDS]
    goal_words = set(goal_list)
    target = goal_list[0] if goal_list else "destination"
    stop = next((label for label, option in options if option == "stop"), None)

    # Stop when the goal is in view: all around (REVERIE) or in the view that led here (R2R).
    seen_here = _matching(
        _objects("includes " + _section(text, "Surroundings")) if reverie else _objects(here_view), goal_words
    )
    clauses = len([c for c in re.split(r"[.,;!?]|\bthen\b|\band\b", instruction) if c.strip()])
    out_of_route = step >= (REVERIE_STEP_BUDGET if reverie else clauses + extra_steps)
    dead_end = all(option == "stop" for _, option in options)
    if stop is not None and (seen_here or out_of_route or dead_end):
        if seen_here:
            reason = (
                f"The {_join(seen_here)} the instruction asks for {'is' if len(seen_here) == 1 else 'are'} "
                f"visible from Place {here}, so I have reached the goal."
            )
        elif dead_end:
            reason = f"There is nowhere to go from Place {here}, so I stop."
        elif reverie:
            reason = (
                f"I have explored for {step} steps without seeing the {target}; Place {here} is the most "
                "likely spot left, so I stop."
            )
        else:
            reason = (
                f"I have carried out every part of the instruction I can match, and after {step} steps "
                f"Place {here} should be the destination."
            )
        distance_line = "" if reverie else "Distance: 0\n"
        return (
            f"Thought: I am at Place {here}. {reason}\n{distance_line}"
            f"New Planning: Stop here at Place {here}.\nAction: {stop}"
        )

    # The first turn of an R2R-style instruction ("Turn left and ...") picks the first move.
    cue = (
        next((_DIRECTION_CUES[w] for w in _words(instruction[:40]) if w in _DIRECTION_CUES), None)
        if step == 0
        else None
    )
    scored = []
    for index, (label, option) in enumerate(options):
        if option == "stop":
            continue
        place = _PLACE.search(option)
        place_id = int(place.group(1)) if place else -1
        objects = _objects(option)
        score = 2.0 * len(_matching(objects, goal_words)) + len(_matching(objects, instruction_words))
        if place_id in visited:
            # Going back: to the place left longest ago, so that it does not pace between two.
            score -= 2.0 + (len(trajectory) - trajectory[::-1].index(place_id)) / (len(trajectory) + 1)
        else:
            score += 1.5
        if cue is not None and option.startswith(cue):
            score += 1.0
        scored.append((score, -index, label, option, place_id, objects))
    _, _, label, option, place_id, objects = max(scored)
    goal_seen = _matching(objects, goal_words)
    landmarks = _matching(objects, instruction_words)
    if goal_seen:
        why = f"Place {place_id} shows the {_join(goal_seen)}, which is where the instruction ends."
        distance = "2"
    elif landmarks:
        why = f"Place {place_id} shows the {_join(landmarks)} from the instruction, so it is on the route."
        distance = "unknown"
    elif place_id not in visited:
        turn = f", and the instruction begins with '{cue}'" if cue is not None and option.startswith(cue) else ""
        why = f"No option shows a landmark of the instruction yet; Place {place_id} is unexplored{turn}."
        distance = "unknown"
    else:
        why = f"Every neighbour has been visited, so I go back through Place {place_id} to explore elsewhere."
        distance = "unknown"
    supplementary = [int(n) for n in re.findall(r"^Place (\d+)", _section(text, "Supplementary Info"), re.M)]
    fallback = (
        f" If it does not appear, return to Place {supplementary[0]} and explore from there." if supplementary else ""
    )
    plan = f"Go to Place {place_id} and look for the {target}.{fallback}"
    thought = f"I am at Place {here} after {step} step{'s' * (step != 1)}. {why}"
    distance_line = "" if reverie else f"Distance: {distance}\n"
    return f"Thought: {thought}\n{distance_line}New Planning: {plan}\nAction: {label}"


# -- recording --------------------------------------------------------------------------------


def run_args(dataset: str, base_url: str, model: str = MODEL) -> list[str]:
    """The `mapgpt run` arguments of one example run (without --out, --cache and --cache-dir)."""
    return [
        "run",
        "--split",
        "demo",
        "--dataset",
        dataset,
        "--llm",
        model,
        "--base-url",
        base_url,
        "--episodes",
        ",".join(EPISODES[dataset]),
        "--max-connections",
        str(MAX_CONNECTIONS),
    ]


def image_run_args(base_url: str, images: str) -> list[str]:
    """The `mapgpt run` arguments of the image-mode run, reading the views from `images`."""
    args = run_args("r2r", base_url)
    args[args.index("--episodes") + 1] = ",".join(IMAGE_EPISODES)
    return [*args, "--observations", "images", "--images", images, "--image-limit", IMAGE_LIMIT]


def fork_args(parent: str, base_url: str) -> list[str]:
    """`mapgpt fork` of the parent run at step 2 onto the patient policy (without --out and the cache flags)."""
    return ["fork", parent, "--at", FORK_AT, "--all", "--llm", PATIENT_MODEL, "--base-url", base_url]


def render_args(out: Path, viewpoints: list[str] | None = None) -> list[str]:
    """`mapgpt views render` of the demo house's needed views at the example's size and quality."""
    width, height = IMAGE_SIZE
    args = ["views", "render", "--split", "demo", "--out", str(out), "--width", width, "--height", height]
    args += ["--quality", IMAGE_QUALITY, "--jobs", "1"]
    return [*args, "--viewpoints", ",".join(viewpoints)] if viewpoints else args


def _walked(run_dir: Path) -> list[str]:
    """Every viewpoint the run's episodes stood on: the only panoramas whose views a prompt can show."""
    walked: dict[str, None] = {}
    for line in (run_dir / "episodes.jsonl").read_text(encoding="utf-8").splitlines():
        for entry in json.loads(line)["trajectory"]:
            walked.setdefault(str(entry[0]), None)
    return list(walked)


def _record_image_run(out: Path, cache_dir: Path, base_url: str) -> list[str]:
    """Render every needed view and record on them; ship only the walked viewpoints' views and replay from those."""
    rendered, first = out / ".images-all", out / f".{IMAGE_RUN}-first"
    for scratch in (rendered, first):
        shutil.rmtree(scratch, ignore_errors=True)
    _mapgpt(render_args(rendered))
    _mapgpt([*image_run_args(base_url, str(rendered)), "--cache-dir", str(cache_dir), "--out", str(first), "--quiet"])
    shipped = out / IMAGES_DIR
    for viewpoint in _walked(first):
        for source in rendered.glob(f"*/{viewpoint}"):
            shutil.copytree(source, shipped / source.relative_to(rendered))
    for scratch in (rendered, first):
        shutil.rmtree(scratch)
    # The stored run is the replay from the shipped views alone, named as the README's commands (from the
    # repository root) name them: it proves the shipped subset holds every image the prompts show.
    shipped = shipped.resolve()
    args = image_run_args(base_url, str(shipped.relative_to(REPO) if shipped.is_relative_to(REPO) else shipped))
    replay = ["--cache", "read-only", "--cache-dir", str(cache_dir), "--out", str(out / IMAGE_RUN), "--quiet"]
    _mapgpt([*args, *replay])
    return args


def _mapgpt(args: list[str]) -> None:
    try:
        app(args, standalone_mode=False)
    except SystemExit as exc:  # typer may still exit on usage errors
        if exc.code:
            raise


def compact_cache(path: Path) -> None:
    """VACUUM the cache and leave it as one self-contained file (no -wal / -shm beside it)."""
    conn = sqlite3.connect(str(path), isolation_level=None)
    try:
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        conn.execute("PRAGMA journal_mode = DELETE")
        conn.execute("VACUUM")
    finally:
        conn.close()


def record(out: Path, port: int, force: bool) -> dict[str, Any]:
    if out.exists() and any(out.iterdir()):
        if not force:
            raise SystemExit(f"error: {out} already holds an example; pass --force to record it again")
        for name in ("cache", "run-r2r", "run-reverie", PATIENT_RUN, FORK_RUN, IMAGE_RUN, IMAGES_DIR, RUN_ARGS_FILE):
            target = out / name
            if target.is_dir():
                shutil.rmtree(target)
            elif target.exists():
                target.unlink()
    out.mkdir(parents=True, exist_ok=True)
    cache_dir = out / "cache"
    try:
        server = ScriptedChatServer(scripted_gpt_reply, port=port).start()
        patient = ScriptedChatServer(patient_gpt_reply, port=port + 1).start()
    except OSError as exc:
        raise SystemExit(
            f"error: cannot listen on 127.0.0.1:{port} or {port + 1} ({exc.strerror}); free them or pass --port"
        ) from None
    base_url = server.base_url
    runs: dict[str, list[str]] = {}
    try:
        for dataset in EPISODES:
            args = run_args(dataset, base_url)
            name = f"run-{dataset}"
            _mapgpt([*args, "--cache-dir", str(cache_dir), "--out", str(out / name), "--quiet"])
            runs[name] = args
        runs[PATIENT_RUN] = run_args("r2r", patient.base_url, PATIENT_MODEL)
        _mapgpt([*runs[PATIENT_RUN], "--cache-dir", str(cache_dir), "--out", str(out / PATIENT_RUN), "--quiet"])
        # The parent named as the README's commands name it, from the repository root.
        parent = out / "run-r2r"
        runs[FORK_RUN] = fork_args(
            str(parent.relative_to(REPO) if parent.is_relative_to(REPO) else parent), patient.base_url
        )
        _mapgpt([*runs[FORK_RUN], "--cache-dir", str(cache_dir), "--out", str(out / FORK_RUN), "--quiet"])
        runs[IMAGE_RUN] = _record_image_run(out, cache_dir, base_url)
    finally:
        calls = server.request_count + patient.request_count
        server.stop()
        patient.stop()
    compact_cache(cache_dir / CACHE_FILE)
    for lock in out.glob("*/.lock"):  # a run directory's writer lock: nothing to ship
        lock.unlink()
    manifest = {
        "what": "Scripted replies, not a real model: scripts/record_example.py answers MapGPT's prompts.",
        "base_url": base_url,
        "replay_flags": ["--cache", "read-only", "--cache-dir", "<a copy of cache/>"],
        "runs": runs,
    }
    (out / RUN_ARGS_FILE).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    sizes = {str(p.relative_to(out)): p.stat().st_size for p in sorted(out.rglob("*")) if p.is_file()}
    return {"http_calls": calls, "sizes": sizes, "total_bytes": sum(sizes.values())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="example folder (default: examples/scripted-gpt)")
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
    print(f"{result['total_bytes']:>10,}  total; {result['http_calls']} scripted replies recorded")
    return 0


if __name__ == "__main__":
    sys.exit(main())
