"""A scripted answer to NavGPT's prompts, in its ReAct format, for tests and the demo.

It walks to the first listed viewpoint it has not yet named in an Action Input, and writes
'Final Answer: Finished!' after `MOVES` moves or when nothing new is listed. In one episode of
`INVALID_EVERY` (chosen by the instruction's CRC-32, so a replay asks the same) its second move
names `INVALID_ID`, which no scan holds, once. It answers the planner prompt with a two-step
plan, the history prompt with a one-line history, the tool chain's own calls with the first
viewpoint they list, and the obs_summarizer's prompts with a sentence made of the first caption.
"""

from __future__ import annotations

import re
import zlib
from typing import Any

from mapgpt_cli.llm.messages import message_text

MOVES = 3
INVALID_EVERY = 3
INVALID_ID = "deadbeef" * 4
# The endings of the summary prompts: the built-in template's and the official obs_summarizer's.
_DIRECTION_SUMMARY = ("what this direction shows:", "Summarize the scene in one sentence:")
_VIEWPOINT_SUMMARY = ("the scene from this viewpoint is a", "The scene from the viewpoint is a")
_ID = re.compile(r"'([0-9a-fA-F]{32})'")
_USED = re.compile(r"Action\s*\d*\s*Input\s*\d*\s*:\s*\"?([0-9a-fA-F]{32})")
_TOOLS = re.compile(r"Action: [^\n\[]*\[([^\]\n]+)\]")


def is_navgpt_prompt(text: str) -> bool:
    """True for a NavGPT step, planner, history or summary prompt."""
    if is_summary_prompt(text):
        return True
    react = "Action Input:" in text and "Final Answer: Finished!" in text and "Initial Observation:" in text
    chain = "\nNavigable viewpoints: " in text or "\nAction plan: " in text.split("Begin!")[-1]
    return react or chain or text.rstrip().endswith("Action plan:") or "Previous action:" in text


def is_summary_prompt(text: str) -> bool:
    """True for the obs_summarizer's prompts (one direction, or a whole viewpoint)."""
    end = text.rstrip()
    return end.endswith(_DIRECTION_SUMMARY) or end.endswith(_VIEWPOINT_SUMMARY)


def summary_reply(text: str) -> str:
    """One sentence from the first described line of a summary prompt."""
    end = text.rstrip()
    body = end[: end.rfind("\n")] if "\n" in end else end
    lines = [ln.strip() for ln in body.splitlines()[1:] if ln.strip() and not ln.startswith(("Description:", "Below"))]
    first = lines[0].split(": ", 1)[-1] if lines else "plain room"
    words = " ".join(first.rstrip(".").split()[:12])
    if end.endswith(_VIEWPOINT_SUMMARY):
        return f" place seen as {words}."
    return f"This direction shows {words}."


def wants_invalid(text: str) -> bool:
    """Whether this episode's prompt gets one invalid ID (one instruction in INVALID_EVERY, by CRC-32)."""
    begun = text.split("Begin!")[-1]
    instruction = begun.split("Initial Observation:")[0]
    return zlib.crc32(instruction.encode("utf-8")) % INVALID_EVERY == 0


def navgpt_reply(text: str) -> str:
    """The reply to one NavGPT prompt (its whole text)."""
    if is_summary_prompt(text):
        return summary_reply(text)
    if text.rstrip().endswith("Action plan:"):
        return "\n1. Follow the instruction to its end.\n2. Stop there."
    if "Previous action:" in text and "Begin!" not in text:
        return " Moved on along the route; the new viewpoint is described above."
    if "\nNavigable viewpoints: " in text:  # the tool chain's own action_maker call
        listed = _ID.findall(text.split("\nNavigable viewpoints: ")[-1])
        return f" Scripted reply: the first way listed.\nFinal Answer: '{listed[0] if listed else ''}'"
    if "\nAction plan: " in text.split("Begin!")[-1]:  # the tool chain's back-tracer call
        earlier = re.findall(r"Viewpoint ID '([0-9a-fA-F]{32})'", text)
        return f" Scripted reply: back to the first viewpoint.\nFinal Answer: '{earlier[0] if earlier else ''}'"
    begun = text.split("Begin!")[-1]
    named = _USED.findall(begun)
    used = [vp for vp in named if vp != INVALID_ID]
    latest = begun[max(begun.rfind("Observation:"), 0) :]
    fresh = [vp for vp in dict.fromkeys(_ID.findall(latest)) if vp not in used and vp != INVALID_ID]
    if len(used) >= MOVES or not fresh:
        return " Scripted reply: I have arrived.\nFinal Answer: Finished!"
    tools = _TOOLS.search(text)
    tool = tools.group(1).split(",")[0].strip() if tools else "action_maker"
    if len(used) == 1 and INVALID_ID not in named and wants_invalid(text):
        return f' Scripted reply: trying a way I was not shown.\nAction: {tool}\nAction Input: "{INVALID_ID}"'
    return f' Scripted reply: {fresh[0]} is the first new way forward.\nAction: {tool}\nAction Input: "{fresh[0]}"'


def navgpt_responder(request_json: dict[str, Any]) -> str:
    """Responder form: the reply to the request's last user message."""
    users = [m for m in request_json.get("messages", []) if isinstance(m, dict) and m.get("role") == "user"]
    return navgpt_reply(message_text(users[-1].get("content")) if users else "")
