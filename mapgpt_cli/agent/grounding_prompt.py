"""MapGPT's grounding request (`--grounding`, REVERIE): which of the objects in view the instruction means.

One more request after the agent stops, in MapGPT's own style: a system message with the task and
the reply format, a user message with the instruction and the candidate objects as lettered
options (their name and direction from where the agent stands, "turn left to a kitchen cabinet"),
preceded by the view that shows each object best when the run uses images. The reply is read by
the navigation parser (`Thought: ... Action: B`, or its JSON object); one that names no option
grounds nothing (predObjId none). MapGPT itself (chen-judge/MapGPT) navigates only: this wording
is the project's, and `--prompts` templates do not change it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mapgpt_cli.agent.observations import ImageRef, image_file
from mapgpt_cli.agent.prompts import ActionOption, Prompt, option_label
from mapgpt_cli.data.objects import ObjectSighting
from mapgpt_cli.llm.messages import image_part
from mapgpt_cli.sim.geometry import view_elevation, view_heading
from mapgpt_cli.sim.simulator import direction_phrase

GROUNDING_TASK = (
    "You are an embodied robot that navigates in the real world and has now stopped where it believes the "
    "instruction's target object is. Your task is to identify that object among the objects you can see "
    "from where you stand. Each candidate object is given as an option: a letter, its name and the "
    "direction in which you see it{images}. Read the instruction, decide which object it refers to, and "
    "answer with the option's letter."
)
_IMAGES_CLAUSE = ", and the image of the view that shows it is given before the options, labelled with its letter"
_TEXT_FORMAT = "Your answer must be in this format:\nThought: your reasoning\nAction: the letter of one option"
_JSON_FORMAT = 'Your answer must be a JSON object: {"thought": "your reasoning", "action": "the letter of one option"}'


@dataclass(frozen=True)
class GroundingOption:
    """One candidate object: its option, the annotation it stands for, and the view that shows it best."""

    option: ActionOption
    obj: ObjectSighting
    view_index: int


def best_view(obj: ObjectSighting) -> int:
    """The view with the object's largest box (the lowest index on a tie)."""
    return min(obj.area_by_view, key=lambda view: (-obj.area_by_view[view], view))


def grounding_options(objects: Sequence[ObjectSighting], heading_rad: float) -> list[GroundingOption]:
    """The lettered options, one per visible object, with the direction of its best view from `heading_rad`."""
    out = []
    for k, obj in enumerate(objects):
        view = best_view(obj)
        direction = direction_phrase(view_heading(view), heading_rad, view_elevation(view))
        label = option_label(k)
        # place_id is the option's index: an object option is never the navigation parser's "stop".
        option = ActionOption(label, f"{direction} {obj.name}", obj.name, place_id=k, direction=direction)
        out.append(GroundingOption(option, obj, view))
    return out


def _schema(labels: Sequence[str]) -> dict[str, Any]:
    properties = {
        "thought": {"type": "string", "description": "your reasoning"},
        "action": {"type": "string", "description": "the letter of one option", "enum": list(labels)},
    }
    return {
        "name": "grounding_decision",
        "strict": True,
        "schema": {
            "type": "object",
            "properties": properties,
            "required": list(properties),
            "additionalProperties": False,
        },
    }


def grounding_prompt(
    instruction: str,
    options: Sequence[GroundingOption],
    *,
    output: str,
    images: tuple[Path, str, str] | None = None,
    image_loader: Callable[[int, Path], ImageRef] | None = None,
) -> Prompt:
    """The grounding request's messages; `images` = (images folder, scan, viewpoint) when the run shows views."""
    json_mode = output == "json"
    task = GROUNDING_TASK.format(images=_IMAGES_CLAUSE if images is not None else "")
    task += "\n" + (_JSON_FORMAT if json_mode else _TEXT_FORMAT)
    lines = "\n".join(f"{o.option.label}. {o.option.text}" for o in options)
    text = f"Instruction: {instruction}\nCandidate objects:\n{lines}"
    refs: list[ImageRef] = []
    content: str | list[dict[str, Any]] = text
    if images is not None and image_loader is not None:
        folder, scan, viewpoint = images
        parts: list[dict[str, Any]] = []
        for k, o in enumerate(options):
            ref = image_loader(k, image_file(folder, scan, viewpoint, o.view_index))
            refs.append(ref)
            parts += [{"type": "text", "text": f"Option {o.option.label}:"}, image_part(ref.data_uri, "low")]
        content = [*parts, {"type": "text", "text": text}]
    messages = ({"role": "system", "content": task}, {"role": "user", "content": content})
    labels = [o.option.label for o in options]
    return Prompt(
        messages=messages,
        sections={"task": task, "instruction": instruction, "objects": lines},
        options=tuple(o.option for o in options),
        images=tuple(refs),
        stop_allowed=False,
        response_format="json_schema" if json_mode else "text",
        json_schema=_schema(labels) if json_mode else None,
    )
