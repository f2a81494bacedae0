"""D of the MapGPT prompt: which variant to build (PromptConfig) and the task description.

The task description is the system message: the task, what each input of the user message
means, and the answer format (text parts or a JSON object, with its json_schema).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from mapgpt_cli.config import MapMode, Observations, Output, Planning
from mapgpt_cli.errors import ConfigError

DATASETS = ("r2r", "reverie")
OBSERVATION_MODES = Observations.values()
OUTPUT_MODES = Output.values()
MAP_MODES = MapMode.values()
PLANNING_MODES = Planning.values()


@dataclass(frozen=True)
class PromptConfig:
    """Which variant of the MapGPT prompt to build (dataset, observation and output modes, ablations)."""

    dataset: str = "r2r"
    observations: str = "images"
    output: str = "text"
    map_mode: str = "topological"
    planning: str = "adaptive"
    stop_after: int = 3  # stop is offered from this step on (0: from the first step)
    image_limit: int | None = None  # most images one prompt may carry; None = no limit

    def __post_init__(self) -> None:
        for name, value, allowed in (
            ("dataset", self.dataset, DATASETS),
            ("observations", self.observations, OBSERVATION_MODES),
            ("output", self.output, OUTPUT_MODES),
            ("map mode", self.map_mode, MAP_MODES),
            ("planning", self.planning, PLANNING_MODES),
        ):
            if value not in allowed:
                raise ConfigError(f"unknown {name} {value!r}; choose one of {', '.join(allowed)}")
        if self.stop_after < 0:
            raise ConfigError(f"stop_after must be 0 or more, not {self.stop_after}")
        if self.image_limit is not None and self.image_limit < 0:
            raise ConfigError(f"image limit must be 0 or more, not {self.image_limit}")


def task_description(config: PromptConfig) -> str:
    """The system message: the task, what each input means, and the answer format."""
    reverie = config.dataset == "reverie"
    images = config.observations == "images"
    lines: list[str] = []
    goal = (
        "the place described by the instruction" if not reverie else "a place from which the target object is visible"
    )
    lines.append(
        "You are a robot navigating inside a real building. The places you can move between carry numeric IDs; "
        f"move from place to place and stop once you have reached {goal}."
    )
    if images:
        lines.append(
            "At every step you are given pictures of places you have visited or observed: the picture labelled "
            "'Image i' shows Place i. Places without a picture are described in words."
        )
    else:
        lines.append(
            "At every step you are given a short description of each place you have observed: the scene in its "
            "direction and some objects visible there."
        )
    if reverie:
        lines.append(
            "'Instruction' briefly names a target object and where it is. It may also ask you to do something with "
            "the object; ignore that part: your task is only to reach a place where the object is visible and stop."
        )
    else:
        lines.append(
            "'Instruction' gives directions for the whole route, one step after another. You may already have "
            "carried out some of them, so work out which parts are still left to do."
        )
    lines.append(
        "'History' lists the action you took at each earlier step and the place it led to. It may show landmarks "
        "from the instruction as well as earlier wrong turns."
    )
    if config.map_mode != "none":
        lines.append("'Trajectory' is the sequence of place IDs you have stood on, starting from Place 0.")
    if config.map_mode == "topological":
        lines.append("'Map' tells, for each place you have visited, which places are directly connected to it.")
    elif config.map_mode == "coordinate":
        lines.append(
            "'Map' gives the position in metres of every place you have observed, relative to Place 0: x to the right "
            "of the direction you faced at the start, y ahead of it, z upwards."
        )
    if config.map_mode != "none" or config.planning == "action":
        supplementary = (
            "'Supplementary Info' lists places you have seen but neither visited nor can reach in one step from "
            "here. Turn to them only when you find you went the wrong way and need to go back and explore elsewhere."
        )
        if config.planning == "action":
            supplementary += " Options that go to such a place take you there along the route you already know."
        lines.append(supplementary)
    if reverie:
        lines.append(
            "'Surroundings' lists the objects visible all around your current place. Before you stop, make sure the "
            "target object is among them."
        )
    if config.planning == "adaptive":
        lines.append("'Previous Planning' is the multi-step plan you wrote at the previous step; use it and revise it.")
    stop_rule = (
        f" 'stop' ends the navigation and is offered from step {config.stop_after} on." if config.stop_after else ""
    )
    lines.append(
        f"'Action options' are the actions you can take at this step, each marked with a capital letter.{stop_rule}"
    )
    lines.append(
        "Look closely at each place for scene types, landmarks and objects that the instruction mentions. Compare the "
        "instruction with your history to judge how far along you are"
        + (", and use the map to plan your route." if config.map_mode != "none" else ".")
        + " Check the place IDs you have already visited so that you do not walk in circles, unless you deliberately "
        "go back to a particular place."
    )
    if not reverie:
        lines.append(
            "When you can see the destination, estimate how far away it is in metres. If it is still far, keep moving; "
            "try to stop within 1 metre of it."
        )
    lines.append(_output_description(config))
    return "\n".join(lines)


def _answer_fields(config: PromptConfig) -> list[tuple[str, str, str]]:
    """(text header, JSON key, meaning) of each part of the answer, in order."""
    fields = [("Thought", "thought", "your reasoning about what to do next and why, using all the information above")]
    if config.dataset == "r2r":
        fields.append(
            ("Distance", "distance", "your estimate of the distance to the destination in metres, or 'unknown'")
        )
    if config.planning == "adaptive":
        fields.append(
            (
                "New Planning",
                "new_planning",
                "your updated multi-step plan, based on the map, the previous planning and your thought",
            )
        )
    fields.append(("Action", "action", "the letter of the one option you choose, and nothing else"))
    return fields


def _output_description(config: PromptConfig) -> str:
    fields = _answer_fields(config)
    if config.output == "json":
        keys = ", ".join(f"'{key}' ({meaning})" for _, key, meaning in fields)
        return f'Answer with one JSON object with the keys {keys}. For example: "action": "B".'
    parts = ", ".join(f"'{header}' ({meaning})" for header, _, meaning in fields)
    return (
        f"Your answer must have these parts, each starting on a new line with its name and a colon: {parts}. "
        "'Action' comes last and holds a single letter, for example \"Action: B\"."
    )


def answer_schema(config: PromptConfig, labels: Sequence[str]) -> dict[str, Any]:
    """The json_schema response format for JSON output: the answer fields, action limited to the labels."""
    properties: dict[str, Any] = {}
    for _, key, meaning in _answer_fields(config):
        properties[key] = {"type": "string", "description": meaning}
    properties["action"]["enum"] = list(labels)
    return {
        "name": "navigation_decision",
        "strict": True,
        "schema": {
            "type": "object",
            "properties": properties,
            "required": list(properties),
            "additionalProperties": False,
        },
    }
