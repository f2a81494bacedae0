"""A scripted answer to NavGPT's prompts, in its ReAct format, for tests and the demo.

It walks to the first listed viewpoint it has not yet named in an Action Input, and writes
'Final Answer: Finished!' after `MOVES` moves or when nothing new is listed. It answers the
planner prompt with a two-step plan, the history prompt with a one-line history, and the tool
chain's own calls with the first viewpoint they list.
"""

from __future__ import annotations

import re
from typing import Any

from mapgpt_cli.llm.messages import message_text

MOVES = 3
_ID = re.compile(r"'([0-9a-fA-F]{32})'")
_USED = re.compile(r"Action\s*\d*\s*Input\s*\d*\s*:\s*\"?([0-9a-fA-F]{32})")
_TOOLS = re.compile(r"Action: [^\n\[]*\[([^\]\n]+)\]")


def is_navgpt_prompt(text: str) -> bool:
    """True for a NavGPT step, planner or history prompt."""
    react = "Action Input:" in text and "Final Answer: Finished!" in text and "Initial Observation:" in text
    chain = "\nNavigable viewpoints: " in text or "\nAction plan: " in text.split("Begin!")[-1]
    return react or chain or text.rstrip().endswith("Action plan:") or "Previous action:" in text


def navgpt_reply(text: str) -> str:
    """The reply to one NavGPT prompt (its whole text)."""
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
    used = _USED.findall(begun)
    latest = begun[max(begun.rfind("Observation:"), 0) :]
    fresh = [vp for vp in dict.fromkeys(_ID.findall(latest)) if vp not in used]
    if len(used) >= MOVES or not fresh:
        return " Scripted reply: I have arrived.\nFinal Answer: Finished!"
    tools = _TOOLS.search(text)
    tool = tools.group(1).split(",")[0].strip() if tools else "action_maker"
    return f' Scripted reply: {fresh[0]} is the first new way forward.\nAction: {tool}\nAction Input: "{fresh[0]}"'


def navgpt_responder(request_json: dict[str, Any]) -> str:
    """Responder form: the reply to the request's last user message."""
    users = [m for m in request_json.get("messages", []) if isinstance(m, dict) and m.get("role") == "user"]
    return navgpt_reply(message_text(users[-1].get("content")) if users else "")
