"""Parity check, run by hand: mapgpt's NavGPT under an imported template vs the official NavGPT code.

    python scripts/check_official_navgpt.py OFFICIAL_CHECKOUT [--episodes 24] [--data-dir DIR]

OFFICIAL_CHECKOUT is your own clone of GengzeZhou/NavGPT. Unlike `mapgpt prompts import-official`,
this script executes the official code: it imports `nav_src/agent.py` (with its `env.py`, its
simulator over navigable files, `prompt/planner_prompt.py` and `utils/`) and runs `rollout`. Only
LangChain is replaced, by a small stand-in of the pieces the agent uses (prompt templates, chains,
the zero-shot ReAct executor with `handle_parsing_errors` and `max_iterations`); its two own texts
(the generic parse-error observation, the unknown-tool observation) are taken from the imported
template so both sides word them alike. The official inputs are written from mapgpt's data into a
temporary folder: navigable files from mapgpt's candidates, and per-direction scene texts, summaries
and objects (annotated objects with a made-up distance) shared with mapgpt's side through one
Perception. One scripted responder answers both sides from the prompt alone (seeded by its hash):
moves, unknown IDs, jumps to earlier viewpoints, the back-tracer, unknown tools, each malformed
reply shape, replies running past the stop sequence, and 'Final Answer'. Compared: every prompt in
order, every step's (tool, log, observation) and the walked viewpoints. The official simulator keeps
its explored graph across episodes; the script gives it a fresh one per episode, as mapgpt does.
Exit status 0 when everything agrees.
"""

from __future__ import annotations

import argparse
import asyncio
import hashlib
import json
import os
import random
import re
import sys
import tempfile
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

from mapgpt_cli.agent.loop import run_episode
from mapgpt_cli.agent.navgpt.observation import Percept, SeenObject
from mapgpt_cli.agent.navgpt.options import NavGPTOptions, NavGPTSettings
from mapgpt_cli.agent.navgpt.perception import annotated_objects
from mapgpt_cli.agent.navgpt.policy import NavGPTAgent
from mapgpt_cli.agent.navgpt.prompt_import import import_official
from mapgpt_cli.agent.navgpt.template import NavGPTTemplate, template_from_data
from mapgpt_cli.data.episodes import Episode, load_episodes
from mapgpt_cli.llm.types import ChatRequest, ChatResponse
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import panorama_candidates

# name: (NavGPTOptions fields, official config fields, responder may send unknown IDs)
SETTINGS: dict[str, tuple[dict[str, Any], dict[str, Any], bool]] = {
    "gpt4": ({}, {}, True),
    "gpt35": ({"template": "gpt35"}, {"llm_model_name": "gpt-3.5-turbo"}, True),
    "planner": ({"planner": True}, {"load_instruction": False, "load_action_plan": False}, True),
    "back_tracer": ({"back_tracer": True}, {"use_single_action": False}, True),
    "history_chain": ({"history_chain": True}, {"use_history_chain": True}, True),
    "tool_chain": ({"tool_chain": True}, {"use_tool_chain": True}, True),
    # Long episodes: the scratchpad passes the executor's 7000-character cut.
    "gpt4_long": ({"max_iterations": 25}, {}, True),
    # With navigable blocks the official invalid-ID branch fails (it calls .keys() on a string).
    "absolute_navigable": (
        {"use_relative_angle": False, "use_navigable": True},
        {"use_relative_angle": False, "use_navigable": True},
        False,
    ),
}
_HEX = re.compile(r"[0-9a-f]{32}")
PAD_LEAD = "according to the instruction, "  # the official prompts' last words before the scratchpad


def _rng(text: str) -> random.Random:
    return random.Random(int(hashlib.sha256(text.encode()).hexdigest()[:16], 16))


MIN_MOVES = {"gpt4_long": 14}  # moves before a Final Answer may come (default 3)


def respond(prompt: str, allow_invalid: bool, back_tracer: bool, min_moves: int = 3) -> str:
    """One reply, a function of the prompt alone."""
    rng = _rng(prompt)
    if prompt.rstrip().endswith("Action plan:"):
        return "\n1. Walk ahead.\n2. Stop at the end."
    if "Previous action:" in prompt and "Observation:" in prompt and "Begin!" not in prompt:
        return f" I moved on; the scene is a {rng.choice(['hall', 'room', 'stair'])}."
    if "\nNavigable viewpoints: " in prompt:  # the tool chain's action prompt
        ids = re.findall(r"'([0-9a-f]{32})'", prompt.split("\nNavigable viewpoints: ")[-1])
        pick = rng.choice(ids) if ids and (rng.random() > 0.1 or not allow_invalid) else f"{rng.getrandbits(128):032x}"
        return f" The plan says go on.\nFinal Answer: {rng.choice(['', chr(39), chr(34)])}{pick}"
    if "Begin!" in prompt and "\nAction plan: " in prompt.split("Begin!")[-1]:  # the tool chain's back-trace prompt
        ids = re.findall(r"Viewpoint ID '([0-9a-f]{32})'", prompt)
        pick = rng.choice(ids) if ids else f"{rng.getrandbits(128):032x}"
        return f" Back to a known place.\nFinal Answer: '{pick}'"
    tail = prompt[max(prompt.rfind("Observation"), 0) :]
    listed = re.findall(r"'([0-9a-f]{32})'", tail)
    earlier = re.findall(r'Action Input: "?([0-9a-f]{32})', prompt.split("Begin!")[-1])
    moves = len(earlier)
    r = rng.random()
    if moves >= min_moves and r < 0.25:
        return " I have arrived.\nFinal Answer: Finished!"
    r = rng.random()
    target = rng.choice(listed) if listed else (rng.choice(earlier) if earlier else "")
    tool = "action_maker"
    if r < 0.07 and allow_invalid:
        target = f"{rng.getrandbits(128):032x}"
    elif r < 0.10:
        return " Let me think.\nAction: action_maker"
    elif r < 0.13:
        return " Nothing to do here."
    elif r < 0.16:
        return f' Done.\nAction: action_maker\nAction Input: "{target}"\nFinal Answer: Finished!'
    elif r < 0.19:
        return f' Look.\nAction: look_around\nAction Input: "{target}"'
    elif r < 0.22:
        return " Go.\nAction: action_maker\nAction Input: somewhere"
    elif r < 0.32 and earlier:
        target = rng.choice(earlier)
        tool = "back_tracer" if back_tracer else "action_maker"
    if not target and (rng.random() < 0.3 or not allow_invalid):
        return " I have arrived.\nFinal Answer: Finished!"
    # Nothing listed (the tool-chain prompt shows only a summary, whose tool ignores the ID): any ID.
    target = target or f"{rng.getrandbits(128):032x}"
    quote = rng.choice(['"', "", "'"])
    run_on = "\nObservation: I imagine a hall." if rng.random() < 0.3 else ""
    return f" Heading on.\nAction {rng.choice(['', '1'])}: {tool}\nAction Input: {quote}{target}{quote}{run_on}"


def cut(text: str, stop: list[str] | None) -> str:
    ends = [i for i in (text.find(s) for s in stop or []) if i >= 0]
    return text[: min(ends)] if ends else text


# -- the LangChain stand-in -------------------------------------------------------------------
class AgentAction(NamedTuple):
    tool: str
    tool_input: str
    log: str


class AgentFinish(NamedTuple):
    return_values: dict[str, Any]
    log: str


class OutputParserException(ValueError):
    def __init__(self, error: Any, observation: Any = None, llm_output: Any = None, send_to_llm: bool = False):
        super().__init__(error)
        self.observation, self.llm_output, self.send_to_llm = observation, llm_output, send_to_llm


class PromptTemplate:
    def __init__(self, template: str, input_variables: list[str], partial_variables: dict[str, str] | None = None):
        self.template, self.partial = template, partial_variables or {}

    def format(self, **values: Any) -> str:
        return self.template.format(**self.partial, **{k: v for k, v in values.items() if k != "stop"})


class LLMChain:
    def __init__(self, llm: Any, prompt: PromptTemplate):
        self.llm, self.prompt = llm, prompt

    def predict(self, **values: Any) -> str:
        return str(self.llm(self.prompt.format(**values), stop=values.get("stop")))

    def run(self, **values: Any) -> str:
        return str(self.llm(self.prompt.format(**values), stop=None))


class Tool:
    def __init__(self, name: str, func: Callable[..., str], description: str):
        self.name, self.func, self.description = name, func, description

    def __call__(self, tool_input: str) -> str:
        return self.func(tool_input)

    def run(self, tool_input: str) -> str:
        return self.func(tool_input)


class ZeroShotAgent:
    def __init__(self, llm_chain: LLMChain, allowed_tools: list[str], output_parser: Any):
        self.llm_chain, self.allowed_tools, self.output_parser = llm_chain, allowed_tools, output_parser

    observation_prefix = "Observation: "
    llm_prefix = "Thought:"

    @property
    def _stop(self) -> list[str]:
        return [f"\n{self.observation_prefix.rstrip()}", f"\n\t{self.observation_prefix.rstrip()}"]

    def plan(self, intermediate_steps: list[Any], **inputs: Any) -> Any:
        full_inputs = self.get_full_inputs(intermediate_steps, **inputs)  # type: ignore[attr-defined]
        return self.output_parser.parse(self.llm_chain.predict(**full_inputs))


class AgentExecutor:
    """The zero-shot executor loop with handle_parsing_errors=True and a max_iterations limit."""

    messages: dict[str, str] = {}
    last_steps: list[Any] = []  # the last run's (action, observation) pairs

    def __init__(self, agent: ZeroShotAgent, tools: list[Tool], max_iterations: int):
        self.agent, self.tools, self.max_iterations = agent, {t.name: t for t in tools}, max_iterations

    @classmethod
    def from_agent_and_tools(cls, agent: ZeroShotAgent, tools: list[Tool], **kw: Any) -> AgentExecutor:
        return cls(agent, tools, kw["max_iterations"])

    def _step(self, inputs: dict[str, Any], steps: list[Any]) -> Any:
        try:
            output = self.agent.plan(steps, **inputs)
        except OutputParserException as exc:
            text = str(exc)
            if exc.send_to_llm:
                observation, text = str(exc.observation), str(exc.llm_output)
            else:
                observation = self.messages["incomplete"]
            return [(AgentAction("_Exception", observation, text), observation)]
        if isinstance(output, AgentFinish):
            return output
        if output.tool in self.tools:
            return [(output, self.tools[output.tool].run(output.tool_input))]
        return [(output, self.messages["invalid_tool"].format(tool=output.tool))]

    def __call__(self, inputs: dict[str, Any]) -> dict[str, Any]:
        steps: list[Any] = []
        AgentExecutor.last_steps = steps
        for _ in range(self.max_iterations):
            done = self._step(inputs, steps)
            if isinstance(done, AgentFinish):
                return {**inputs, "output": done.return_values["output"], "intermediate_steps": steps}
            steps.extend(done)
        return {**inputs, "output": "stopped", "intermediate_steps": steps}


class FakeOpenAI:
    """The official `OpenAI(...)`: answers with the scripted responder, records every prompt."""

    log: list[str] = []
    allow_invalid = True
    back_tracer = False
    min_moves = 3

    def __init__(self, **_: Any):
        pass

    def __call__(self, prompt: str, stop: list[str] | None = None) -> str:
        FakeOpenAI.log.append(prompt)
        return cut(respond(prompt, FakeOpenAI.allow_invalid, FakeOpenAI.back_tracer, FakeOpenAI.min_moves), stop)


def install_langchain() -> None:
    """Stand-in modules for every `langchain` import of the official agent and prompts (and its unused yaml)."""
    names = {
        "yaml": {},  # imported by the official agent, never used
        "langchain": {"HuggingFacePipeline": object},
        "langchain.agents": {},
        "langchain.agents.agent": {
            "AgentExecutor": AgentExecutor,
            "AgentAction": AgentAction,
            "AgentOutputParser": object,
        },
        "langchain.agents.mrkl": {},
        "langchain.agents.mrkl.base": {"ZeroShotAgent": ZeroShotAgent},
        "langchain.agents.mrkl.prompt": {"FORMAT_INSTRUCTIONS": ""},
        "langchain.agents.tools": {"Tool": Tool},
        "langchain.chains": {"LLMChain": LLMChain},
        "langchain.llms": {},
        "langchain.llms.openai": {"OpenAI": FakeOpenAI},
        "langchain.prompts": {"PromptTemplate": PromptTemplate},
        "langchain.prompts.prompt": {"PromptTemplate": PromptTemplate},
        "langchain.schema": {
            "AgentAction": AgentAction,
            "AgentFinish": AgentFinish,
            "BaseMessage": object,
            "BaseOutputParser": object,
            "OutputParserException": OutputParserException,
        },
        "langchain.base_language": {"BaseLanguageModel": object},
    }
    for name, attrs in names.items():
        module = types.ModuleType(name)
        module.__dict__.update(attrs)
        sys.modules[name] = module


# -- shared perception ------------------------------------------------------------------------
class SharedPerception:
    """Scene texts, summaries and objects both sides read (objects get a made-up distance)."""

    def __init__(self, data_dir: Path, scan: str):
        self.data_dir, self.scan = data_dir, scan
        self.cache: dict[str, Percept] = {}

    def percept(self, viewpoint: str) -> Percept:
        if viewpoint not in self.cache:
            rng = _rng(self.scan + viewpoint)
            rooms = ["hallway", "kitchen", "bedroom", "staircase", "lounge", "bathroom"]
            directions = tuple(
                f"a {rng.choice(rooms)} with a {rng.choice(['door', 'window', 'rug'])}" for _ in range(8)
            )
            objects = tuple(
                {name: SeenObject(seen.heading_deg, round(rng.uniform(0.3, 3.0), 3)) for name, seen in slot.items()}
                for slot in annotated_objects(self.data_dir, self.scan, viewpoint)
            )
            self.cache[viewpoint] = Percept(directions, objects, f"{rng.choice(rooms)} seen from {viewpoint[:6]}")
        return self.cache[viewpoint]


def write_official_inputs(
    root: Path, data_dir: Path, scans: set[str], perceptions: dict[str, SharedPerception]
) -> None:
    for sub in ("navigable", "obs", "summary", "objects"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    for scan_id in scans:
        scan = load_scan(data_dir, scan_id)
        perception = perceptions[scan_id]
        nav, obs, summary, objects = {}, {}, {}, {}
        for vp in scan.viewpoints:
            nav[vp] = {
                c.viewpoint: {"heading": c.rel_heading_rad, "elevation": c.rel_elevation_rad, "distance": c.distance_m}
                for c in panorama_candidates(scan, vp)
            }
            p = perception.percept(vp)
            obs[vp], summary[vp] = list(p.directions), p.summary
            objects[vp] = [
                {n: {"heading": s.heading_deg, "distance": s.distance_m} for n, s in slot.items()} for slot in p.objects
            ]
        (root / "navigable" / f"{scan_id}_navigable.json").write_text(json.dumps(nav))
        (root / "obs" / f"{scan_id}.json").write_text(json.dumps(obs))
        (root / "summary" / f"{scan_id}_summarized.json").write_text(json.dumps(summary))
        (root / "objects" / f"{scan_id}.json").write_text(json.dumps(objects))


# -- the two sides ----------------------------------------------------------------------------
class RecordingBackend:
    """mapgpt's side: the same responder, every prompt recorded."""

    def __init__(self, allow_invalid: bool, back_tracer: bool, min_moves: int):
        self.log: list[str] = []
        self.allow_invalid, self.back_tracer, self.min_moves = allow_invalid, back_tracer, min_moves

    async def complete(self, request: ChatRequest) -> ChatResponse:
        prompt = str(request.messages[0]["content"])
        self.log.append(prompt)
        reply = respond(prompt, self.allow_invalid, self.back_tracer, self.min_moves)
        return ChatResponse(reply, None, None, False, 0.0, 0, "text", {})


class SharedAgent(NavGPTAgent):
    def __init__(self, *args: Any, perceptions: dict[str, SharedPerception], **kw: Any):
        super().__init__(*args, **kw)
        self.perceptions = perceptions

    def perception(self, scan: str) -> SharedPerception:  # type: ignore[override]
        return self.perceptions[scan]


def official_config(extra: dict[str, Any], max_iterations: int) -> argparse.Namespace:
    values: dict[str, Any] = {
        "llm_model_name": "gpt-4",
        "temperature": 0.0,
        "max_iterations": max_iterations,
        "load_instruction": True,
        "load_action_plan": False,
        "use_relative_angle": True,
        "use_history_chain": False,
        "use_tool_chain": False,
        "use_navigable": False,
        "use_single_action": True,
    }
    values.update(extra)
    return argparse.Namespace(**values)


def step_kind(tool: str, observation: str, template: NavGPTTemplate) -> str:
    """What an executor step was, for the tally."""
    if tool == "_Exception":
        return "refused reply"
    if tool not in (template.tools["action_maker"], template.tools["back_tracer"]):
        return "unknown tool"
    prefixes = (template.messages["invalid_observation"], template.messages["back_trace_invalid"])
    refused = any(observation.startswith(p.split("{")[0]) for p in prefixes)
    return f"{tool} {'unknown ID' if refused else 'move'}"


def first_difference(a: list[Any], b: list[Any]) -> str:
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        if x != y:
            xs, ys = str(x), str(y)
            at = next((j for j, (p, q) in enumerate(zip(xs, ys, strict=False)) if p != q), min(len(xs), len(ys)))
            return f"item {i}, char {at}: official {xs[max(at - 60, 0) : at + 60]!r} vs mapgpt {ys[max(at - 60, 0) : at + 60]!r}"
    return f"lengths {len(a)} vs {len(b)}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("checkout", type=Path)
    parser.add_argument("--episodes", type=int, default=24)
    parser.add_argument("--data-dir", type=Path, default=Path(os.environ.get("MAPGPT_DATA", "../shared/data")))
    parser.add_argument("--settings", default=",".join(SETTINGS))
    args = parser.parse_args()
    nav_src = args.checkout / "nav_src"
    data, kept = import_official(args.checkout)
    template: NavGPTTemplate = template_from_data(data, "imported")
    AgentExecutor.messages = dict(template.messages)
    install_langchain()
    sys.path.insert(0, str(nav_src))
    official_agent = __import__("agent")
    official_env = __import__("env")
    graph_utils = __import__("utils.graph_utils", fromlist=["NavGraph"])
    image_db = __import__("utils.data", fromlist=["ImageObservationsDB"])

    # Evenly spaced val_unseen instructions (every 97th of 2349 for 24): many scans, paths of every length.
    pool = load_episodes(args.data_dir, "r2r", "val_unseen")
    episodes: list[Episode] = pool[:: max(len(pool) // args.episodes, 1)][: args.episodes]
    scans = {e.scan for e in episodes}
    perceptions = {s: SharedPerception(args.data_dir, s) for s in scans}
    total_prompts = total_steps = failures = longest = 0
    all_kinds: dict[str, int] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        write_official_inputs(root, args.data_dir, scans, perceptions)
        feat_db = image_db.ImageObservationsDB(str(root / "obs"), str(root / "summary"), str(root / "objects"))
        items = [
            {
                "instr_id": e.instr_id,
                "scan": e.scan,
                "path": list(e.gt_path),
                "heading": e.start_heading_rad,
                "instruction": e.instruction,
                "path_id": e.instr_id,
            }
            for e in episodes
        ]
        env = official_env.R2RNavBatch(
            feat_db,
            list(items),
            str(args.data_dir / "connectivity"),
            str(root / "navigable"),
            batch_size=1,
            name="check",
        )
        for name in args.settings.split(","):
            ours_opts, theirs, allow_invalid = SETTINGS[name]
            options = NavGPTOptions(**ours_opts)
            FakeOpenAI.allow_invalid, FakeOpenAI.back_tracer = allow_invalid, options.back_tracer or options.tool_chain
            FakeOpenAI.min_moves = MIN_MOVES.get(name, 3)
            official = official_agent.NavAgent(env, official_config(theirs, options.max_iterations))
            prompts = steps = bad = 0
            kinds: dict[str, int] = {}
            for item, episode in zip(items, episodes, strict=True):
                env.data, env.ix = [item], 0
                env.env.sims[0].gmap = graph_utils.NavGraph()  # mapgpt's explored graph is per episode
                FakeOpenAI.log = []
                traj = official.rollout()[0]
                backend = RecordingBackend(
                    allow_invalid, options.back_tracer or options.tool_chain, FakeOpenAI.min_moves
                )
                settings = NavGPTSettings(model="check", data_dir=args.data_dir)
                agent = SharedAgent(options, settings, backend, template=template, perceptions=perceptions)
                scan = load_scan(args.data_dir, episode.scan)
                policy_box: list[Any] = []
                start = agent.start_episode

                def remember(ep: Episode, sc: Any, start: Any = start, box: list[Any] = policy_box) -> Any:
                    box.append(start(ep, sc))
                    return box[-1]

                agent.start_episode = remember  # type: ignore[method-assign]
                run = asyncio.run(run_episode(agent, episode, scan, max_steps=options.max_iterations + 1))
                ours_steps = [(s.tool, s.log, s.observation) for s in policy_box[0].steps]
                theirs_steps = [(a.tool, a.log, o) for a, o in AgentExecutor.last_steps]
                walked_theirs = [vp for hop in traj["path"] for vp in hop]
                problems = []
                if FakeOpenAI.log != backend.log:
                    problems.append("prompts: " + first_difference(FakeOpenAI.log, backend.log))
                if theirs_steps != ours_steps:
                    problems.append("steps: " + first_difference(theirs_steps, ours_steps))
                if walked_theirs != run.viewpoints:
                    problems.append(f"walk: official {walked_theirs} vs mapgpt {run.viewpoints}")
                prompts += len(backend.log)
                longest = max([longest, *(len(p.rsplit(PAD_LEAD, 1)[-1]) for p in backend.log if PAD_LEAD in p)])
                steps += len(ours_steps)
                for tool, _, observation in theirs_steps:
                    kind = step_kind(tool, observation, template)
                    kinds[kind] = kinds.get(kind, 0) + 1
                if problems:
                    bad += 1
                    print(f"[{name}] {episode.instr_id}: " + "; ".join(problems))
            print(
                f"{name}: {len(episodes)} episodes, {prompts} prompts, {steps} steps "
                f"({', '.join(f'{k} {v}' for k, v in sorted(kinds.items()))}); {len(episodes) - bad} episodes identical"
            )
            total_prompts, total_steps, failures = total_prompts + prompts, total_steps + steps, failures + bad
            for kind, count in kinds.items():
                all_kinds[kind] = all_kinds.get(kind, 0) + count
    tally = ", ".join(f"{k} {v}" for k, v in sorted(all_kinds.items()))
    print(
        f"all settings: {total_prompts} prompts and {total_steps} parsed steps ({tally}) compared, {failures} episodes differ"
    )
    print(f"longest scratchpad sent: {longest} characters (the executor keeps the last 7000)")
    print("kept mapgpt's wording (LangChain's texts, given to both sides): " + ", ".join(kept))
    return 0 if failures == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
