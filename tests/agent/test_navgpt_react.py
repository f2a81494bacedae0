"""NavGPT's reply rules (the official parser and executor), the scratchpad and the iteration limit."""

from __future__ import annotations

import asyncio
import re
from pathlib import Path

import pytest

from mapgpt_cli.agent.loop import run_episode
from mapgpt_cli.agent.navgpt.options import NavGPTOptions
from mapgpt_cli.agent.navgpt.policy import PARSE_MAX_ITERATIONS, build
from mapgpt_cli.agent.navgpt.react import MAX_SCRATCHPAD_CHARS, Step, cut_at_stop, parse_reply, scratchpad
from mapgpt_cli.agent.navgpt.template import load_template
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.types import ChatRequest, ChatResponse
from mapgpt_cli.testing.navgpt_responder import navgpt_reply

T = load_template(None)
VP = "0123456789abcdef0123456789abcdef"


@pytest.mark.parametrize(
    "reply",
    [
        f'Thought: go\nAction: action_maker\nAction Input: "{VP}"',
        f"Thought: go\nAction 1: action_maker\nAction 1 Input 1: {VP}",
        f'Action:action_maker Action Input:"{VP}" and more',
    ],
)
def test_an_action_with_a_32_digit_id_is_read(reply: str) -> None:
    parsed = parse_reply(reply, T)
    assert (parsed.kind, parsed.tool, parsed.tool_input, parsed.log) == ("action", "action_maker", VP, reply)


@pytest.mark.parametrize(
    ("reply", "reason", "log", "observation"),
    [
        ("Thought: hmm", "missing_action", "Thought: hmm", T.messages["missing_action"]),
        ("Thought: hmm\nAction: action_maker", "missing_action_input", None, T.messages["missing_action_input"]),
        ("Action: action_maker\nAction Input: abc", "no_viewpoint_id", "unparsable", T.messages["incomplete"]),
        (f"Action: action_maker\nAction Input: '{VP}'", "no_viewpoint_id", "unparsable", T.messages["incomplete"]),
        (
            f'Action: x\nAction Input: "{VP}"\nFinal Answer: Finished!',
            "answer_and_action",
            "both",
            T.messages["incomplete"],
        ),
    ],
)
def test_a_refused_reply_becomes_an_exception_step(reply: str, reason: str, log: str | None, observation: str) -> None:
    parsed = parse_reply(reply, T)
    assert (parsed.kind, parsed.tool, parsed.reason, parsed.observation) == ("error", "_Exception", reason, observation)
    expected = {
        None: reply,
        "unparsable": T.message("unparsable", text=reply),
        "both": f"{T.messages['answer_and_action']}: {reply}",
    }.get(log, log)
    assert parsed.log == expected


def test_final_answer_finishes_with_the_text_after_it() -> None:
    parsed = parse_reply("Thought: here.\nFinal Answer: Finished!", T)
    assert (parsed.kind, parsed.output) == ("finish", "Finished!")


def test_the_reply_is_cut_at_the_first_stop_sequence() -> None:
    assert cut_at_stop("Action: a\nObservation: made up\nThought: more") == "Action: a"
    assert cut_at_stop("x\n\tObservation: y") == "x"
    assert cut_at_stop("no stop") == "no stop"


def test_earlier_moves_show_their_history_line_and_the_pad_keeps_its_tail() -> None:
    history = ["start", "moved one", "moved two"]
    steps = [
        Step("A1", "action_maker", "full obs 1"),
        Step("E", "_Exception", "bad"),
        Step("A2", "action_maker", "full 2"),
    ]
    pad = scratchpad(steps, history, "action_maker")
    assert pad == "A1\nObservation: moved one\nThought:E\nObservation: bad\nThought:A2\nObservation: full 2\nThought:"
    long = [Step("x" * 5000, "_Exception", "o"), Step("y" * 5000, "_Exception", "o")]
    cut = scratchpad(long, history, "action_maker")
    assert len(cut) == MAX_SCRATCHPAD_CHARS and cut.endswith("y\nObservation: o\nThought:")


class Scripted:
    """A backend answering from a list (the last answer repeats), recording the prompts."""

    def __init__(self, replies: list[str] | None = None) -> None:
        self.replies, self.prompts = replies, []

    async def complete(self, request: ChatRequest) -> ChatResponse:
        prompt = request.messages[0]["content"]
        self.prompts.append(prompt)
        text = self.replies[min(len(self.prompts), len(self.replies)) - 1] if self.replies else navgpt_reply(prompt)
        return ChatResponse(text, 100, 10, False, 0.01, 0, "text", {})


def _run(data_dir: Path, episode, scan, backend, **options):
    agent = build(NavGPTOptions(**options), model="m", data_dir=data_dir, backend=backend)
    return asyncio.run(run_episode(agent, episode, scan, max_steps=30))


def test_an_unknown_id_moves_nothing_and_answers_with_the_choices(data_dir, episode, scan) -> None:
    bad = "f" * 32
    backend = Scripted([f'Thought: x\nAction: action_maker\nAction Input: "{bad}"', "Final Answer: Finished!"])
    run = _run(data_dir, episode, scan, backend)
    assert run.viewpoints == [episode.start_viewpoint]
    assert run.steps[0].parse_status == "invalid_id" and run.steps[0].moved_to == ()
    second = backend.prompts[1]
    choices = str([n for n in (c for c in re.findall(r"'([0-9a-f]{32})': '", backend.prompts[0]))])
    assert T.message("invalid_observation", viewpoint=bad, choices="").split(":")[0] in second
    assert all(vp in second for vp in eval(choices))
    # The first history line replaces the initial observation from the second step on.
    assert "Initial Observation: The walk begins; no move made yet." in second


def test_the_walk_follows_the_explored_graph_and_stops_on_final_answer(data_dir, episode, scan) -> None:
    backend = Scripted()  # the scripted responder: three fresh moves, then Final Answer
    run = _run(data_dir, episode, scan, backend)
    assert len(run.viewpoints) == 4 and run.steps[-1].action == "stop"
    for a, b in zip(run.viewpoints, run.viewpoints[1:], strict=False):
        assert scan.is_edge(a, b)
    assert [s.parse_status for s in run.steps] == ["ok"] * 4
    # A jump back to the start (any viewpoint of the scan) walks hops of the explored graph.
    jump = f'Action: action_maker\nAction Input: "{episode.start_viewpoint}"'
    replies = [navgpt_reply(backend.prompts[0]), navgpt_reply(backend.prompts[1]), jump, "Final Answer: Finished!"]
    again = _run(data_dir, episode, scan, Scripted(replies))
    hops = [again.steps[2].viewpoint, *again.steps[2].moved_to]
    assert hops[-1] == episode.start_viewpoint and again.viewpoints[-1] == episode.start_viewpoint
    assert all(scan.is_edge(a, b) for a, b in zip(hops, hops[1:], strict=False))


def test_the_episode_stops_after_max_iterations_model_calls(data_dir, episode, scan) -> None:
    backend = Scripted(["Thought: I wonder."])  # never a valid action
    run = _run(data_dir, episode, scan, backend, max_iterations=4)
    assert len(backend.prompts) == 4
    assert run.steps[-1].parse_status == PARSE_MAX_ITERATIONS and run.steps[-1].action == "stop"
    assert backend.prompts[-1].count(T.messages["missing_action"]) == 3


def test_the_planner_asks_first_and_its_plan_is_the_instruction(data_dir, episode, scan) -> None:
    backend = Scripted(["\n1. Go.", "Final Answer: Finished!"])
    run = _run(data_dir, episode, scan, backend, planner=True)
    assert backend.prompts[0].startswith(T.prompt("planner", instruction=episode.instruction)[:20])
    assert "Instruction: \n1. Go.\nInitial Observation:" in backend.prompts[1]
    assert run.steps[0].plan == "\n1. Go." and run.steps[0].prompt_tokens == 200


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"max_iterations": 0}, "max_iterations"),
        ({"template": "gpt5"}, "template"),
        ({"back_tracer": True, "template": "gpt35"}, "gpt35"),
    ],
)
def test_bad_options_are_one_line_errors(options: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        NavGPTOptions(**options)


def test_a_scan_viewpoint_the_explored_graph_cannot_reach_is_refused(data_dir, episode, scan) -> None:
    from mapgpt_cli.agent.navgpt.tools import NavState

    agent = build(NavGPTOptions(), model="m", data_dir=data_dir, backend=Scripted())
    state = NavState(scan, episode.start_viewpoint, 0.0, agent.perception(scan.scan_id), T, NavGPTOptions())
    far = next(vp for vp in scan.viewpoints if scan.distance(episode.start_viewpoint, vp) > 10)
    result = state.action_maker(far)
    assert result.refused and result.path == () and state.viewpoint == episode.start_viewpoint
    assert state.history[-1] == T.message("invalid_history", viewpoint=far)


def test_the_policy_knows_what_it_walked(data_dir, episode, scan) -> None:
    from mapgpt_cli.sim.simulator import Simulator

    agent = build(NavGPTOptions(), model="m", data_dir=data_dir, backend=Scripted())
    policy = agent.start_episode(episode, scan)
    sim = Simulator(scan, episode.start_viewpoint, episode.start_heading_rad)
    decision = asyncio.run(policy.decide(sim, 0))
    assert policy.walked == [episode.start_viewpoint, *decision.path] and len(decision.path) == 1
    assert policy.last_prompt is not None and policy.last_prompt.endswith(
        "Thought: I will start by following the instruction, "
    )


def test_the_tool_chain_opens_with_a_move_and_its_tools_ask_the_model(data_dir, episode, scan) -> None:
    from mapgpt_cli.agent.navgpt.tools import navigable_from

    first = next(iter(navigable_from(scan, episode.start_viewpoint)))
    second = next(vp for vp in navigable_from(scan, first) if vp != episode.start_viewpoint)
    replies = [
        f"The plan starts ahead.\nFinal Answer: '{first}'",  # the opening action_maker's own call
        f'Thought: on.\nAction: action_maker\nAction Input: "{"0" * 32}"',  # its ID is not used
        f"Next.\nFinal Answer: {second}",
        "Thought: there.\nFinal Answer: Finished!",
    ]
    backend = Scripted(replies)
    run = _run(data_dir, episode, scan, backend, tool_chain=True)
    assert run.viewpoints == [episode.start_viewpoint, first, second]
    # The first decision walks the opening move and the one its action_maker call chose.
    assert run.steps[0].moved_to == (first, second) and run.steps[1].action == "stop"
    assert T.prompts["action"].split("{")[0] in backend.prompts[0]
    # The orchestrator opens with the start's summary and offers both tools.
    assert "Initial Observation: no description available\n" in backend.prompts[1]
    assert "one of [action_maker, back_tracer]" in backend.prompts[1]
    assert "\tAction_maker Thought:\nNext.\n\tAction_maker Action:\n" in backend.prompts[3]
