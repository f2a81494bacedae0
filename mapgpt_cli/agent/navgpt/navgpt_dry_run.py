"""NavGPT in the dry run: replies that walk where the estimate's walk goes, and what the estimate assumes.

The dry backend hands every request to `dry_reply`, which tells the prompt apart by the template
it was filled from: a ReAct turn walks (`action_maker`) to the viewpoint the walk chooses among
the current candidates, never stopping on its own, so an episode runs to the step count the
estimate reads (at most `max_iterations` turns); the planner, history, tool-chain and summary
prompts get short fixed answers.
"""

from __future__ import annotations

import re
import string
from functools import cache

from mapgpt_cli.agent.agent_spec import Choose, OfflinePolicy
from mapgpt_cli.agent.navgpt.policy import NavGPTAgent, NavGPTPolicy
from mapgpt_cli.agent.navgpt.template import NavGPTTemplate
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.llm.messages import message_text
from mapgpt_cli.llm.types import ChatRequest
from mapgpt_cli.sim.scan import Scan

DRY_PLAN = "1. Follow the instruction step by step. 2. Stop where it ends."


@cache
def _pattern(text: str) -> re.Pattern[str]:
    """A template text as a regex: its literal parts kept, every format field matching anything."""
    parts = []
    for literal, field, _, _ in string.Formatter().parse(text):
        parts.append(re.escape(literal))
        if field is not None:
            parts.append(".*?")
    return re.compile("".join(parts), re.DOTALL)


def prompt_kind(template: NavGPTTemplate, text: str) -> str | None:
    """Which of the template's prompts `text` was filled from (None: none of them)."""
    for key, value in template.prompts.items():
        if _pattern(value).fullmatch(text):
            return key
    return None


class DryNavGPT:
    """The NavGPT agent for the walks: each episode's summaries counted as if no episode had asked them."""

    def __init__(self, agent: NavGPTAgent) -> None:
        self.agent = agent
        self.name = agent.name

    def start_episode(self, episode: Episode, scan: Scan) -> NavGPTPolicy:
        """A fresh executor, with a summarizer of its own: every walk counts its own summaries."""
        return self.agent.start_episode(episode, scan)


def dry_reply(policy: OfflinePolicy, request: ChatRequest, choose: Choose) -> str:
    """The reply to one NavGPT request of the dry run (walks where `choose` says)."""
    assert isinstance(policy, NavGPTPolicy), "dry_reply answers NavGPT's policies"
    template = policy.agent.template
    text = message_text(request.messages[-1]["content"])
    kind = prompt_kind(template, text)
    moves = list(policy.state.candidates()) if policy.started else []
    if kind == "planner":
        return DRY_PLAN
    if kind == "history":
        return "Moved on along the plan."
    if kind in ("summary_direction", "summary_viewpoint"):
        return "room with a door ahead."
    if kind == "action":  # the tool chain's own action_maker call
        return f"Dry run.\nFinal Answer: '{choose(moves) if moves else ''}'"
    if kind == "back_trace":
        earlier = policy.walked[:-1] or policy.walked
        return f"Dry run.\nFinal Answer: '{earlier[-1]}'"
    if not moves:
        return " Dry run.\nFinal Answer: Finished!"
    return f' Dry run.\nAction: {template.tools["action_maker"]}\nAction Input: "{choose(moves)}"'


def dry_notes(agent: NavGPTAgent) -> tuple[str, ...]:
    """What the NavGPT estimate assumes, in one line each."""
    options = agent.options
    notes = [
        f"navgpt: one ReAct turn per step, a move at every turn, at most max_iterations={options.max_iterations} "
        "turns per episode"
        + (", plus the planner's call" if options.planner else "")
        + (", plus a history rewrite after each move" if options.history_chain else "")
    ]
    if options.summarize and agent.captions:
        notes.append(
            "navgpt summaries: one request per captioned direction and one per viewpoint, for each viewpoint an "
            "episode first stands on, counted per episode (a run asks each once and shares it across episodes)"
        )
    elif options.summarize:
        notes.append("navgpt summaries: none counted, no --captions given (nothing to summarise)")
    return tuple(notes)
