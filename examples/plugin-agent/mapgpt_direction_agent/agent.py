"""The `direction` agent: each step the model picks, by letter, the direction that fits the instruction next.

Written only against `mapgpt_cli.agent.api`, so `mapgpt run --agent direction` gets the harness
(cache, resume, retries, rate limits, sweeps, replay, the report) and `--dry-run` can estimate it.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

from mapgpt_cli.agent.api import (
    PARSE_OK,
    ActionOption,
    AgentSpec,
    BuildContext,
    Decision,
    Episode,
    Grounding,
    Model,
    ObjectSighting,
    OfflineBuild,
    OfflineContext,
    Prompt,
    Scan,
    Simulator,
    StepRecord,
    direction_phrase,
    ground_record,
)

TASK = (
    "You guide a robot through a building along a route instruction. Each step you get the directions it "
    "can move in, as lettered options. Pick the one that best matches the next part of the instruction, or "
    "stop when the instruction's goal is reached. Answer in two lines:\n"
    "Thought: <one short sentence>\nAction: <the letter>"
)
GROUND_TASK = (
    "The robot has stopped where it thinks the instruction's goal is. Below are the objects it can see, as "
    "lettered options. Pick the object the instruction asks for. Answer in two lines:\n"
    "Thought: <one short sentence>\nAction: <the letter>"
)
ACTION = re.compile(r"^\s*Action\s*:\s*\(?([A-Z]{1,2})\b", re.IGNORECASE | re.MULTILINE)
THOUGHT = re.compile(r"^\s*Thought\s*:\s*(.+)$", re.IGNORECASE | re.MULTILINE)


@dataclass(frozen=True)
class DirectionOptions:
    """What `--agent-option` sets for this agent."""

    temperature: float = field(default=0.0, metadata={"help": "sampling temperature of every request"})
    show_distance: bool = field(default=True, metadata={"help": "show each direction's distance in metres"})
    max_steps: int = field(default=10, metadata={"help": "stop after this many moves without asking"})


def _label(k: int) -> str:
    """A, B, ..., Z, AA, AB, ...: a stop viewpoint may show more objects than there are letters."""
    return chr(ord("A") + k) if k < 26 else _label(k // 26 - 1) + chr(ord("A") + k % 26)


class DirectionPolicy:
    """One episode: the instruction, the moves made so far, and the prompt last sent (the dry run reads it)."""

    def __init__(self, episode: Episode, model: Model, options: DirectionOptions) -> None:
        self.episode, self.model, self.options = episode, model, options
        self.history: list[str] = []
        self.last_prompt: Prompt | None = None
        self.walked: list[str] = [episode.start_viewpoint]

    def prompt(self, sim: Simulator, step: int) -> Prompt:
        """The lettered options at the current viewpoint (stop from step 1 on) and the messages that show them."""
        options = [ActionOption("A", "stop (the goal is reached)", "stop")] if step > 0 else []
        for cand in sim.candidates():
            phrase = direction_phrase(cand.heading_rad, sim.state.heading_rad, cand.elevation_rad).removesuffix(" to")
            text = f"{phrase} ({cand.distance_m:.1f} m)" if self.options.show_distance else phrase
            label = chr(ord("A") + len(options))
            options.append(ActionOption(label, text, text, len(options), cand.viewpoint, (cand.viewpoint,), phrase))
        lines = [f"{o.label}. {o.text}" for o in options]
        done = "; ".join(self.history) or "nothing yet"
        user = f"Instruction: {self.episode.instruction}\nStep {step}. Done so far: {done}.\nAction options:\n"
        sections = {"instruction": self.episode.instruction, "history": done, "action_options": "\n".join(lines)}
        messages = ({"role": "system", "content": TASK}, {"role": "user", "content": user + "\n".join(lines)})
        return Prompt(messages, sections, tuple(options), stop_allowed=step > 0)

    async def decide(self, sim: Simulator, step: int) -> Decision:
        """Ask the model for a letter and walk there; stop on "stop", on its own max_steps, or at a dead end."""
        here = sim.state.viewpoint
        self.walked = [entry[0] for entry in sim.trajectory]
        if step >= self.options.max_steps or not sim.candidates():
            why = "max_steps reached" if step >= self.options.max_steps else "no way on"
            return Decision(
                stop=True, record=StepRecord(step=step, viewpoint=here, action="stop", extra={"reason": why})
            )
        prompt = self.last_prompt = self.prompt(sim, step)
        request = prompt.request(self.model.name, temperature=self.options.temperature, max_tokens=None)
        response = await self.model.complete(request)
        letters = ACTION.findall(response.text)
        chosen = prompt.option(letters[-1].upper()) if letters else None
        thought = THOUGHT.search(response.text)
        reason = thought.group(1).strip() if thought else ""
        status = PARSE_OK
        if chosen is None:  # no offered letter: the step is logged as a fallback and the episode stops
            status, chosen = "fallback:no offered letter", prompt.options[0] if prompt.stop_allowed else None
        extra = {"offered": list(prompt.labels), "reason": reason}
        record = StepRecord(
            step=step,
            viewpoint=here,
            action=chosen.action if chosen else "stop",
            action_label=chosen.label if chosen else None,
            moved_to=() if chosen is None or chosen.is_stop else chosen.path,
            parse_status=status,
            prompt=prompt.sections,
            raw_reply=response.text,
            extra=extra,
            **self.model.usage(response),
        )
        if chosen is None or chosen.is_stop:
            return Decision(stop=True, record=record)
        self.history.append(chosen.text)
        return Decision(stop=False, path=chosen.path, record=record)

    async def ground(self, sim: Simulator, step: int, objects: Sequence[ObjectSighting]) -> Grounding:
        """--grounding (REVERIE): ask the model, by letter, which visible object the instruction means."""
        here = sim.state.viewpoint
        if not objects:  # nothing in view: no request, no object
            return Grounding(None, ground_record(step, here, None))
        options = tuple(ActionOption(_label(k), obj.name, "ground") for k, obj in enumerate(objects))
        lines = "\n".join(f"{o.label}. {o.text}" for o in options)
        user = f"Instruction: {self.episode.instruction}\nObjects in view:\n{lines}"
        messages = ({"role": "system", "content": GROUND_TASK}, {"role": "user", "content": user})
        prompt = self.last_prompt = Prompt(
            messages, {"instruction": self.episode.instruction, "objects": lines}, options
        )
        request = prompt.request(self.model.name, temperature=self.options.temperature, max_tokens=None)
        response = await self.model.complete(request)
        letters = ACTION.findall(response.text)
        picked = prompt.option(letters[-1].upper()) if letters else None
        obj = objects[options.index(picked)] if picked is not None else None
        record = replace(
            ground_record(step, here, obj),
            action_label=picked.label if picked else None,
            parse_status=PARSE_OK if obj is not None else "fallback:no offered letter",
            prompt=prompt.sections,
            raw_reply=response.text,
            **self.model.usage(response),
        )
        return Grounding(obj.obj_id if obj is not None else None, record)


class DirectionAgent:
    """Starts one DirectionPolicy per episode, all asking the same model."""

    name = "direction"

    def __init__(self, model: Model, options: DirectionOptions) -> None:
        self.model, self.options = model, options

    def start_episode(self, episode: Episode, scan: Scan) -> DirectionPolicy:
        return DirectionPolicy(episode, self.model, self.options)


def build(ctx: BuildContext[DirectionOptions]) -> DirectionAgent:
    """The agent on the run's model (needs_model: the harness always hands one)."""
    assert ctx.model is not None
    return DirectionAgent(ctx.model, ctx.options)


def offline(ctx: OfflineContext[DirectionOptions]) -> OfflineBuild:
    """The agent on the dry run's local backend: `--dry-run` walks it and counts its prompts' tokens."""
    return OfflineBuild(DirectionAgent(Model(ctx.model, ctx.backend), ctx.options), stop_after=1, image_root=Path("."))


SPEC: AgentSpec[DirectionOptions] = AgentSpec(
    name="direction",
    description="asks the model which lettered direction fits the instruction next (example plug-in)",
    build=build,
    options=DirectionOptions,
    needs_model=True,
    observations="graph",
    offline=offline,
    grounds=True,
)
