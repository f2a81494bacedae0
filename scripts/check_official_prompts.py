"""Parity check, run by hand: mapgpt's requests under an imported template vs the official MapGPT code's.

    python scripts/check_official_prompts.py OFFICIAL_CHECKOUT [--episodes 24] [--data-dir DIR]

OFFICIAL_CHECKOUT is your own clone of chen-judge/MapGPT. Unlike `mapgpt prompts import-official`,
this script executes the official code: it imports `vln/gpt_agent.py` (with
`GPT/one_stage_prompt_manager.py` and `GPT/api.py`) and runs its `rollout` with the real `openai`
SDK (`pip install openai==1.3.7 'httpx<0.28'`, as the official requirements pin), its simulator
replaced by mapgpt's (the Matterport3D Simulator build is not needed). Both sides talk to one
loopback Chat Completions server, which answers each request from the request itself (a seeded
choice among the offered options: moves of every kind, backtracking, stops from step 3, letters
that are not offered; plans containing "new"), so both walk the same episode the same way if and
only if their prompts agree. The server refuses `json_schema` for gpt-4o-2024-05-13 as OpenAI
does (mapgpt asks that snapshot for `json_object` from the start). It then compares the accepted request bodies step
by step (system message, every user content part in order, image bytes, model, temperature,
max_tokens, response_format) and the trajectories, for the GPT-4V text setting and the GPT-4o
JSON setting with the 20-image stop. Image files are small JPEGs this script writes, one per view
the episodes can show. Exit status 0 when everything agrees.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import io
import json
import os
import random
import re
import sys
import tempfile
import types
from collections import defaultdict
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from mapgpt_cli.agent.action_options import parse_action_options
from mapgpt_cli.agent.mapgpt_import import import_official
from mapgpt_cli.agent.prompt_toml import dumps
from mapgpt_cli.config import AgentConfig, ClientConfig, RunConfig
from mapgpt_cli.data.episodes import Episode, load_episodes
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.sim.scan import Scan, load_scan
from mapgpt_cli.sim.simulator import Simulator, panorama_candidates
from mapgpt_cli.testing.http_server import Exchange, LoopbackServer
from mapgpt_cli.testing.responders import estimate_usage

SETTINGS = {
    # name: (official llm, official response_format, mapgpt --llm, --output, --image-limit)
    "gpt-4v-text": ("gpt-4-vision-preview", "str", "gpt-4v", "text", None),
    "gpt-4o-json": ("gpt-4o-2024-05-13", "json", "openai:gpt-4o-2024-05-13", "json", 20),
}
_INSTRUCTION = re.compile(r"^Instruction: (.*?)\nHistory: ", re.S)
_STEP = re.compile(r"Action options \(step (\d+)\)")


def user_text(body: dict[str, Any]) -> str:
    content = body["messages"][1]["content"]
    return content if isinstance(content, str) else content[-1]["text"]


def reply_for(body: dict[str, Any]) -> str:
    """The scripted model: a choice seeded by the instruction and step, read from the request alone."""
    text = user_text(body)
    instruction = _INSTRUCTION.match(text)
    step = _STEP.search(text)
    assert instruction and step, text[:200]
    t = int(step.group(1))
    labels = [label for label, _ in parse_action_options(text)]
    rng = random.Random(hashlib.sha256(f"{instruction.group(1)}|{t}".encode()).digest())
    # A third of the episodes never stop of their own accord: they reach the 20-image stop or the step limit.
    explorer = hashlib.sha256(instruction.group(1).encode()).digest()[0] < 86
    roll = rng.random()
    if roll < 0.08:
        label = "Z"  # not offered: both sides fall back
    elif t >= 3 and roll < 0.25 and not explorer:
        label = labels[0]  # A: stop
    else:
        label = rng.choice(labels[1:] if t >= 3 and len(labels) > 1 else labels)
    plan = f"New plan at step {t}: renew the search past the new door, then the next room."
    if body.get("response_format", {}).get("type") in ("json_object", "json_schema"):
        return json.dumps({"Thought": f"Step {t} looks fine.", "New Planning": plan, "Action": label})
    return f"Thought: Step {t} looks fine.\nDistance: 4 meters\nNew Planning: {plan}\nAction: {label}"


class ParityServer(LoopbackServer):
    """Answers with reply_for; keeps each accepted request's raw body under the side that sent it."""

    def __init__(self) -> None:
        super().__init__()
        self.side = ""
        self.bodies: dict[str, list[bytes]] = defaultdict(list)

    def respond(self, exchange: Exchange) -> None:
        body = json.loads(exchange.raw_body)
        fmt = (body.get("response_format") or {}).get("type")
        if body["model"] == "gpt-4o-2024-05-13" and fmt == "json_schema":
            message = "Invalid parameter: 'response_format' of type 'json_schema' is not supported with this model."
            exchange.send_json(400, {"error": {"message": message, "param": "response_format"}})
            return
        self.bodies[self.side].append(exchange.raw_body)
        reply = reply_for(body)
        # Counted as a real server would (mapgpt stops a run whose server reports far fewer prompt tokens).
        prompt_tokens, completion_tokens = estimate_usage(body, reply)
        exchange.send_json(
            200,
            {
                "id": f"chatcmpl-{exchange.index}",
                "object": "chat.completion",
                "created": 0,
                "model": body["model"],
                "choices": [{"index": 0, "finish_reason": "stop", "message": {"role": "assistant", "content": reply}}],
                "usage": {
                    "prompt_tokens": prompt_tokens,
                    "completion_tokens": completion_tokens,
                    "total_tokens": prompt_tokens + completion_tokens,
                },
            },
        )


def write_images(root: Path, scans: dict[str, Scan]) -> None:
    """One small JPEG per view that shows a neighbour, different in every file."""
    for scan_id, scan in scans.items():
        for viewpoint in scan.viewpoints:
            for cand in panorama_candidates(scan, viewpoint):
                path = root / scan_id / viewpoint / f"{cand.view_index}.jpg"
                if path.exists():
                    continue
                path.parent.mkdir(parents=True, exist_ok=True)
                seed = hashlib.sha256(str(path.relative_to(root)).encode()).digest()
                pixels = np.full((8, 8, 3), tuple(seed[:3]), dtype=np.uint8)
                path.write_bytes(cv2.imencode(".jpg", pixels)[1].tobytes())


def import_official_agent(checkout: Path, base_url: str) -> Any:
    """vln.gpt_agent.GPTNavAgent from the checkout, its OpenAI client pointed at the loopback server."""
    os.environ["OPENAI_BASE_URL"] = base_url
    sys.path.insert(0, str(checkout))
    sys.modules.setdefault("vln", types.ModuleType("vln")).__path__ = [str(checkout / "vln")]  # type: ignore[attr-defined]
    return importlib.import_module("vln.gpt_agent").GPTNavAgent


class MapgptEnv:
    """What GPTNavAgent.rollout reads of its environment (obs dicts), from mapgpt's simulator."""

    def __init__(self, episode: Episode, scan: Scan, images: Path) -> None:
        self.episode, self.scan, self.images = episode, scan, images
        self.sim = Simulator(scan, episode.start_viewpoint, episode.start_heading_rad)

    def reset(self) -> list[dict[str, Any]]:
        return self._get_obs()

    def _get_obs(self) -> list[dict[str, Any]]:
        state = self.sim.state
        candidates = [
            {
                "viewpointId": c.viewpoint,
                "pointId": c.view_index,
                "absolute_heading": c.heading_rad,
                "absolute_elevation": c.elevation_rad,
                "image": str(self.images / self.episode.scan / state.viewpoint / f"{c.view_index}.jpg"),
            }
            for c in panorama_candidates(self.scan, state.viewpoint)
        ]
        return [
            {
                "instr_id": self.episode.instr_id,
                "viewpoint": state.viewpoint,
                "heading": state.heading_rad,
                "elevation": state.elevation_rad,
                "candidate": candidates,
                "instruction": self.episode.instruction,
            }
        ]


def official_trajectory(agent_class: Any, setting: str, episode: Episode, scan: Scan, images: Path) -> list[str]:
    llm, response_format = SETTINGS[setting][:2]
    args = argparse.Namespace(
        batch_size=1, max_action_len=15, stop_after=3, llm=llm, response_format=response_format, max_tokens=1000
    )
    env = MapgptEnv(episode, scan, images)

    class Agent(agent_class):  # type: ignore[misc,valid-type]
        def make_equiv_action(self, a_t: list[int], obs: list[dict[str, Any]], traj: Any = None) -> None:
            # The Matterport3D Simulator's turn-and-move, done by mapgpt's simulator.
            if a_t[0] != -1:
                env.sim.move_to(obs[0]["candidate"][a_t[0]]["viewpointId"])
                traj[0]["path"].append([env.sim.state.viewpoint])

    agent = Agent(args, env)
    stdout, sys.stdout = sys.stdout, io.StringIO()  # the official code prints every prompt
    try:
        traj = agent.rollout()
    finally:
        sys.stdout = stdout
    return [step[0] for step in traj[0]["path"]]


def mapgpt_lines(
    setting: str, episodes: list[Episode], template: Path, images: Path, out: Path, url: str
) -> dict[str, Any]:
    _, _, llm, output, limit = SETTINGS[setting]
    agent = AgentConfig(
        llm=llm,
        observations="images",
        output=output,
        images_dir=images,
        image_limit=limit,
        image_overflow="stop" if limit else "describe",
        prompts_file=template,
    )
    config = RunConfig(
        dataset="r2r",
        split="val_unseen",
        data_dir=DATA_DIR,
        episode_ids=tuple(e.instr_id for e in episodes),
        out=out,
        max_concurrency=1,
        max_steps=15,
        agent=agent,
        client=ClientConfig(base_url=url, cache_mode="off", api_key_env="PARITY_KEY"),
    )
    os.environ["PARITY_KEY"] = "not-a-key"
    result = execute_run(config)
    return {line["instr_id"]: line for line in result.run.episodes}


def by_step(raw_bodies: list[bytes]) -> dict[tuple[str, int], dict[str, Any]]:
    out = {}
    for raw in raw_bodies:
        body = json.loads(raw)
        text = user_text(body)
        match, step = _INSTRUCTION.match(text), _STEP.search(text)
        assert match and step
        out[(match.group(1), int(step.group(1)))] = body
    return out


def _canonical(body: dict[str, Any]) -> str:
    return json.dumps(body, sort_keys=True, ensure_ascii=False)


def first_difference(a: Any, b: Any, path: str = "") -> str | None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in list(a) + [k for k in b if k not in a]:
            found = first_difference(a.get(key), b.get(key), f"{path}.{key}")
            if found:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{path}: {len(a)} vs {len(b)} items"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            found = first_difference(x, y, f"{path}[{i}]")
            if found:
                return found
        return None
    return None if a == b else f"{path}: {str(a)[:160]!r} vs {str(b)[:160]!r}"


DATA_DIR = Path(os.environ.get("MAPGPT_DATA", "../shared/data"))


def main() -> int:
    global DATA_DIR
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkout", type=Path)
    parser.add_argument("--episodes", type=int, default=24)
    parser.add_argument("--data-dir", type=Path, default=DATA_DIR)
    parser.add_argument("--seed", type=int, default=0)
    ns = parser.parse_args()
    DATA_DIR = ns.data_dir
    checkout = ns.checkout.resolve()
    work = Path(tempfile.mkdtemp(prefix="mapgpt-parity-"))
    template = work / "official.toml"
    template.write_text(dumps(import_official(checkout)), encoding="utf-8")

    # Episodes across scans: round-robin over the scans of val_unseen, in a seeded order.
    every = load_episodes(DATA_DIR, "r2r", "val_unseen")
    random.Random(ns.seed).shuffle(every)
    per_scan: dict[str, list[Episode]] = defaultdict(list)
    for ep in every:
        per_scan[ep.scan].append(ep)
    episodes: list[Episode] = []
    while len(episodes) < ns.episodes:
        for scan_id in sorted(per_scan):
            if per_scan[scan_id] and len(episodes) < ns.episodes:
                episodes.append(per_scan[scan_id].pop())
    scans = {ep.scan: load_scan(DATA_DIR, ep.scan) for ep in episodes}
    images = work / "images"
    write_images(images, scans)

    ok = True
    with ParityServer() as server:
        url = f"http://127.0.0.1:{server.port}/v1"
        agent_class = import_official_agent(checkout, url)
        for setting in SETTINGS:
            server.side = f"official {setting}"
            official = {
                ep.instr_id: official_trajectory(agent_class, setting, ep, scans[ep.scan], images) for ep in episodes
            }
            server.side = f"mapgpt {setting}"
            lines = mapgpt_lines(setting, episodes, template, images, work / f"run-{setting}", url)
            ours = {iid: [entry[0] for entry in line["trajectory"]] for iid, line in lines.items()}
            image_stops = sum(1 for line in lines.values() if line.get("ended_by") == "image_limit")
            model_stops = sum(1 for line in lines.values() if line["steps"] and line["steps"][-1]["action"] == "stop")
            theirs_steps = by_step(server.bodies[f"official {setting}"])
            our_steps = by_step(server.bodies[f"mapgpt {setting}"])
            same = sum(1 for key, body in theirs_steps.items() if our_steps.get(key) == body)
            differ = [
                (key, first_difference(theirs_steps[key], our_steps.get(key, {})))
                for key in theirs_steps
                if our_steps.get(key) != theirs_steps[key]
            ]
            extra = set(our_steps) - set(theirs_steps)
            trajectories = sum(1 for ep in episodes if official[ep.instr_id] == ours.get(ep.instr_id))
            images_sent = sum(
                sum(1 for part in body["messages"][1]["content"] if part.get("type") == "image_url")
                for body in theirs_steps.values()
            )
            temperatures = {json.dumps(json.loads(raw)["temperature"]) for raw in server.bodies[f"official {setting}"]}
            ours_t = {json.dumps(json.loads(raw)["temperature"]) for raw in server.bodies[f"mapgpt {setting}"]}
            print(
                f"{setting}: {len(episodes)} episodes over {len(scans)} scans, {len(theirs_steps)} official requests "
                f"({images_sent} images), {same} identical to mapgpt's, {len(differ)} different, "
                f"{len(extra)} sent by mapgpt only; trajectories identical {trajectories}/{len(episodes)}; "
                f"bodies byte-identical as JSON text: {sum(1 for k, b in theirs_steps.items() if _canonical(b) == _canonical(our_steps.get(k, {})))}; "
                f"temperature as sent: official {sorted(temperatures)}, mapgpt {sorted(ours_t)}"
            )
            print(f"  mapgpt's run: {model_stops} episodes ended by a stop, {image_stops} by the 20-image stop")
            for key, where in differ[:5]:
                print(f"  {key[0][:40]!r} step {key[1]}: {where}")
            ok = ok and not differ and not extra and trajectories == len(episodes)
    print("all requests and trajectories agree" if ok else "DIFFERENCES FOUND")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
