"""NavGPT's ReAct protocol: reading a reply as the official output parser does, and the scratchpad.

The official agent runs a LangChain zero-shot ReAct executor with its own parser
(nav_src/agent.py `NavGPTOutputParser`) and `handle_parsing_errors=True`: a reply the parser
refuses becomes an `_Exception` step whose observation tells the model what went wrong, and the
episode goes on. The scratchpad carries every step's reply and observation, but an action_maker
observation before the last step is replaced by the history line of that move, and only the last
7000 characters are kept.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from mapgpt_cli.agent.navgpt.template import NavGPTTemplate

FINAL_ANSWER = "Final Answer:"
EXCEPTION_TOOL = "_Exception"
MAX_SCRATCHPAD_CHARS = 7000
OBSERVATION_PREFIX = "Observation: "
THOUGHT_PREFIX = "Thought:"
# The executor's stop sequences; the reply is cut at the first one (ChatRequest sends no `stop`).
STOP_SEQUENCES = ("\nObservation:", "\n\tObservation:")

# An action whose input is a 32-digit hex viewpoint ID, optionally quoted (the official regex).
_ACTION = re.compile(r"Action\s*\d*\s*:[\s]*(.*?)[\s]*Action\s*\d*\s*Input\s*\d*\s*:[\s]*\"?([a-fA-F0-9]{32})\"?", re.S)
_ANY_ACTION = re.compile(r"Action\s*\d*\s*:[\s]*(.*?)", re.S)
_ANY_INPUT = re.compile(r"[\s]*Action\s*\d*\s*Input\s*\d*\s*:[\s]*(.*)", re.S)


@dataclass(frozen=True)
class Parsed:
    """A reply read back: kind 'action' (tool, tool_input), 'finish' (output) or 'error' (observation)."""

    kind: str
    log: str  # what the scratchpad carries for this step
    tool: str = ""
    tool_input: str = ""
    output: str = ""
    observation: str = ""  # for 'error': the executor's observation
    reason: str = ""  # for 'error': which rule refused it


@dataclass(frozen=True)
class Step:
    """One executor step: the reply's log, the tool it named and what the tool returned."""

    log: str
    tool: str
    observation: str


def cut_at_stop(text: str) -> str:
    """The reply up to the first stop sequence, as the server would have ended it."""
    ends = [i for i in (text.find(s) for s in STOP_SEQUENCES) if i >= 0]
    return text[: min(ends)] if ends else text


def parse_reply(text: str, template: NavGPTTemplate) -> Parsed:
    """The official parser's rules, with the executor's handling of what it refuses."""
    messages = template.messages
    includes_answer = FINAL_ANSWER in text
    match = _ACTION.search(text)
    if match:
        if includes_answer:
            # Raised without send_to_llm: the log is the error text, the observation the generic one.
            return Parsed(
                "error",
                f"{messages['answer_and_action']}: {text}",
                tool=EXCEPTION_TOOL,
                observation=messages["incomplete"],
                reason="answer_and_action",
            )
        tool_input = match.group(2).strip(" ").strip('"')
        return Parsed("action", text, tool=match.group(1).strip(), tool_input=tool_input)
    if includes_answer:
        return Parsed("finish", text, output=text.split(FINAL_ANSWER)[-1].strip())
    if not _ANY_ACTION.search(text):
        return Parsed(
            "error", text, tool=EXCEPTION_TOOL, observation=messages["missing_action"], reason="missing_action"
        )
    if not _ANY_INPUT.search(text):
        return Parsed(
            "error",
            text,
            tool=EXCEPTION_TOOL,
            observation=messages["missing_action_input"],
            reason="missing_action_input",
        )
    return Parsed(
        "error",
        template.message("unparsable", text=text),
        tool=EXCEPTION_TOOL,
        observation=messages["incomplete"],
        reason="no_viewpoint_id",
    )


_CHAIN_ANSWER = re.compile(r"(.*?)Final Answer:[\s]*(.*)", re.S)


def parse_chain_answer(text: str) -> tuple[str, str] | None:
    """A tool chain's reply read as the official `parse_action`: (thought, viewpoint ID); None without an answer."""
    match = _CHAIN_ANSWER.search(text)
    if match is None:
        return None
    return match.group(1).strip(), match.group(2).strip(" ").strip('"').strip("'")


def thought_of(text: str) -> str | None:
    """The reasoning before the reply's Action or Final Answer line, for the log."""
    head = re.split(r"\n?\s*(?:Action\s*\d*\s*:|Final Answer:)", text, maxsplit=1)[0].strip()
    return head or None


def scratchpad(steps: Sequence[Step], history: Sequence[str], action_tool: str) -> str:
    """The official `_construct_scratchpad`, cut to its last 7000 characters."""
    thoughts = ""
    nav_step = 1
    for i, step in enumerate(steps):
        thoughts += step.log
        if i == len(steps) - 1 or step.tool != action_tool:
            thoughts += f"\n{OBSERVATION_PREFIX}{step.observation}\n{THOUGHT_PREFIX}"
        else:
            # An earlier move is remembered by its history line, not its full observation.
            thoughts += f"\n{OBSERVATION_PREFIX}{history[nav_step]}\n{THOUGHT_PREFIX}"
            nav_step += 1
    return thoughts[-MAX_SCRATCHPAD_CHARS:]
