"""D of the MapGPT prompt: the task description, for the prompt variant MapGPTOptions selects.

The task description is the system message: the task, what each input of the user message
means, and the answer format (text parts or a JSON object, with its json_schema). Its words come
from the prompt template (agent/prompt_template.py); which parts apply is decided here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from mapgpt_cli.agent.mapgpt_options import MapGPTOptions
from mapgpt_cli.agent.prompt_template import PromptTemplate, builtin_template
from mapgpt_cli.config import MapMode, Observations, Output, Planning

OBSERVATION_MODES = Observations.values()
OUTPUT_MODES = Output.values()
MAP_MODES = MapMode.values()
PLANNING_MODES = Planning.values()


def prompt_settings(config: MapGPTOptions) -> dict[str, str]:
    """The settings a template's `when` tables select on."""
    return {
        "dataset": config.prompt_dataset,
        "observations": config.observations,
        "output": config.output,
        "map": config.map_mode,
        "planning": config.planning,
    }


def user_sections(config: MapGPTOptions) -> list[str]:
    """The sections the user message of this prompt variant has, in the paper's order."""
    sections = ["instruction", "history"]
    if config.map_mode != "none":
        sections += ["trajectory", "map"]
    if config.map_mode != "none" or config.planning == "action":
        sections.append("supplementary")
    if config.prompt_dataset == "reverie":
        sections.append("surroundings")
    if config.planning == "adaptive":
        sections.append("previous_planning")
    return [*sections, "action_options"]


def task_description(config: MapGPTOptions, template: PromptTemplate | None = None) -> str:
    """The system message: the task, what each input means, and the answer format (`template`'s wording, default mapgpt's own)."""
    template = template or builtin_template()
    settings = prompt_settings(config)
    sections = user_sections(config)
    answer = _output_description(config, template)
    text: str | None = None
    for part in template.system_variant(settings).parts:
        if not part.when.holds(settings, sections, config.stop_after):
            continue
        filled = part.text.format(stop_after=config.stop_after, answer=answer)
        text = filled if text is None else text + part.join + filled
    return text or ""


def _answer_fields(config: MapGPTOptions, template: PromptTemplate) -> list[tuple[str, str, str]]:
    """(text header, JSON key, meaning) of each part of the answer, in order.

    The headers and keys are what parse.py reads back, so they are fixed here; the template words
    only their meanings.
    """
    meaning = template.answer.meaning_of
    fields = [("Thought", "thought", meaning("thought"))]
    if config.prompt_dataset == "r2r":
        fields.append(("Distance", "distance", meaning("distance")))
    if config.planning == "adaptive":
        fields.append(("New Planning", "new_planning", meaning("new_planning")))
    fields.append(("Action", "action", meaning("action")))
    return fields


def _output_description(config: MapGPTOptions, template: PromptTemplate) -> str:
    answer = template.answer
    items = _answer_fields(config, template)
    if config.output == "json":
        listed = answer.field_join.join(answer.json_field.format(header=h, key=k, meaning=m) for h, k, m in items)
        return answer.json.format(fields=listed)
    listed = answer.field_join.join(answer.text_field.format(header=h, key=k, meaning=m) for h, k, m in items)
    return answer.text.format(fields=listed)


def answer_schema(
    config: MapGPTOptions, labels: Sequence[str], template: PromptTemplate | None = None
) -> dict[str, Any]:
    """The json_schema response format for JSON output: the answer fields, action limited to the labels."""
    properties: dict[str, Any] = {}
    for _, key, meaning in _answer_fields(config, template or builtin_template()):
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
