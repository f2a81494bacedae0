"""D of the MapGPT prompt: which variant to build (PromptConfig) and the task description.

The task description is the system message: the task, what each input of the user message
means, and the answer format (text parts or a JSON object, with its json_schema). Its words come
from the prompt template (agent/prompt_template.py); which parts apply is decided here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from mapgpt_cli.agent.prompt_template import PromptTemplate, builtin_template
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
    template: PromptTemplate = field(default_factory=builtin_template)  # the wording (built-in: mapgpt's own)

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


def prompt_settings(config: PromptConfig) -> dict[str, str]:
    """The settings a template's `when` tables select on."""
    return {
        "dataset": config.dataset,
        "observations": config.observations,
        "output": config.output,
        "map": config.map_mode,
        "planning": config.planning,
    }


def user_sections(config: PromptConfig) -> list[str]:
    """The sections the user message of this prompt variant has, in the paper's order."""
    sections = ["instruction", "history"]
    if config.map_mode != "none":
        sections += ["trajectory", "map"]
    if config.map_mode != "none" or config.planning == "action":
        sections.append("supplementary")
    if config.dataset == "reverie":
        sections.append("surroundings")
    if config.planning == "adaptive":
        sections.append("previous_planning")
    return [*sections, "action_options"]


def task_description(config: PromptConfig) -> str:
    """The system message: the task, what each input means, and the answer format (the template's wording)."""
    settings = prompt_settings(config)
    sections = user_sections(config)
    answer = _output_description(config)
    text: str | None = None
    for part in config.template.system_variant(settings).parts:
        if not part.when.holds(settings, sections, config.stop_after):
            continue
        filled = part.text.format(stop_after=config.stop_after, answer=answer)
        text = filled if text is None else text + part.join + filled
    return text or ""


def _answer_fields(config: PromptConfig) -> list[tuple[str, str, str]]:
    """(text header, JSON key, meaning) of each part of the answer, in order.

    The headers and keys are what parse.py reads back, so they are fixed here; the template words
    only their meanings.
    """
    meaning = config.template.answer.meaning_of
    fields = [("Thought", "thought", meaning("thought"))]
    if config.dataset == "r2r":
        fields.append(("Distance", "distance", meaning("distance")))
    if config.planning == "adaptive":
        fields.append(("New Planning", "new_planning", meaning("new_planning")))
    fields.append(("Action", "action", meaning("action")))
    return fields


def _output_description(config: PromptConfig) -> str:
    answer = config.template.answer
    items = _answer_fields(config)
    if config.output == "json":
        listed = answer.field_join.join(answer.json_field.format(header=h, key=k, meaning=m) for h, k, m in items)
        return answer.json.format(fields=listed)
    listed = answer.field_join.join(answer.text_field.format(header=h, key=k, meaning=m) for h, k, m in items)
    return answer.text.format(fields=listed)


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
