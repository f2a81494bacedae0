"""`prompts import-official` on a synthetic manager of the official shape: same prompts, one-line refusals."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from mapgpt_cli.agent.mapgpt_import import import_official
from mapgpt_cli.agent.mapgpt_options import MapGPTOptions
from mapgpt_cli.agent.observations import ImageRef, PlaceObservation
from mapgpt_cli.agent.prompt_template import template_from_data
from mapgpt_cli.agent.prompts import CandidateView, HistoryEntry, build_prompt
from mapgpt_cli.agent.topo_map import Sighting, TopologicalMap
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.sim.simulator import Simulator, direction_phrase

SHAPE = Path(__file__).parent / "official_shape"


def _manager() -> Any:
    spec = importlib.util.spec_from_file_location("shape_manager", SHAPE / "GPT" / "one_stage_prompt_manager.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.OneStagePromptManager(SimpleNamespace(stop_after=3))


def _image(place_id: int, path: Path) -> ImageRef:
    return ImageRef(place_id=place_id, path=path, sha256="-", data_uri=f"data:image/jpeg;base64,{path}")


@pytest.mark.parametrize("output", ["text", "json"])
def test_the_imported_template_words_each_step_as_the_manager_does(scan, episode, output: str) -> None:
    template = template_from_data(import_official(SHAPE), "imported")
    config = MapGPTOptions(output=output)
    manager = _manager()
    sim = Simulator(scan, episode.start_viewpoint, episode.start_heading_rad)
    start = episode.start_viewpoint
    topo = TopologicalMap(start, tuple(scan.positions_f32[scan.idx(start)]), episode.start_heading_rad)
    instruction = episode.instruction + " "  # the official prompt keeps the annotation's spaces
    history: list[HistoryEntry] = []
    for step, target in enumerate(episode.gt_path[1:]):
        state, cands = sim.state, sim.candidates()
        images = {c.viewpoint: Path(state.viewpoint) / f"{c.view_index}.jpg" for c in cands}
        topo.observe_step(
            state.viewpoint,
            [
                Sighting(
                    c.viewpoint,
                    c.position,
                    PlaceObservation(c.viewpoint, state.viewpoint, c.view_index, None, images[c.viewpoint]),
                )
                for c in cands
            ],
        )
        views = [
            CandidateView(
                topo.place_id(c.viewpoint),
                c.viewpoint,
                direction_phrase(c.heading_rad, state.heading_rad, c.elevation_rad),
            )
            for c in cands
        ]
        ob = {
            "viewpoint": state.viewpoint,
            "instruction": instruction,
            "candidate": [
                {
                    "viewpointId": v.viewpoint,
                    "image": str(images[v.viewpoint]),
                    "direction": v.direction.removesuffix(" to"),
                }
                for v in views
            ],
        }
        cand_inputs = manager.make_action_prompt([ob], None)
        make = manager.make_r2r_json_prompts if output == "json" else manager.make_r2r_prompts
        nav_input = make([ob], cand_inputs, step)
        prompt = build_prompt(
            config,
            instruction=instruction,
            step=step,
            topo_map=topo,
            candidates=views,
            history=history,
            image_loader=_image,
            template=template,
        )
        content = prompt.messages[1]["content"]
        assert prompt.messages[0]["content"] == nav_input["task_description"]
        if output == "text" or step == 0:  # the synthetic JSON prompt, like the official one, is laid out once
            assert content[-1]["text"] == nav_input["prompts"][0]
        labels = [part["text"] for part in content[:-1:2]]
        assert labels == [f"Image {i}:" for i, img in enumerate(manager.node_imgs[0]) if img is not None]
        chosen = next(i for i, v in enumerate(views) if v.viewpoint == target)
        manager.make_history([chosen], nav_input, step)
        history.append(HistoryEntry(step, views[chosen].direction, views[chosen].place_id))
        sim.move_to(target)
        if step == 3:
            break


def test_the_importer_finds_every_part_of_the_shape() -> None:
    data = import_official(SHAPE)
    phrases, lists = data["phrases"], data["lists"]
    assert phrases["stop"] == "halt" and lists["option"] == "{label}) {text}" and lists["options"] == "python_list"
    assert phrases["move_image"] == "{direction} Spot {place}{via} shown in Picture {place}"
    assert (phrases["history_item"], phrases["history_join"]) == ("move {step} = {action}", "; ")
    assert (phrases["trajectory"], phrases["trajectory_join"]) == ("Spots -> {places}", " -> ")
    assert (phrases["connectivity"], phrases["connectivity_join"]) == ("Spot {place} touches spots {places}", "; ")
    assert data["planning"] == {"rewrite_text": [["soon", "earlier"], ["Soon", "Earlier"]], "rewrite_json": []}
    assert (phrases["initial_planning"], phrases["no_plan"]) == ("No route drafted so far.", "Plan missing.")
    # Literal braces of the official text are escaped, so the template shows them as written.
    template = template_from_data(data, "imported")
    system = template.system_variant(
        {"dataset": "r2r", "observations": "images", "output": "text", "map": "topological", "planning": "adaptive"}
    )
    assert "{{named}}" in system.parts[0].text
    assert template.carried_plan("Soon: the soon door", "text") == "Earlier: the earlier door"
    assert template.carried_plan("Soon: the soon door", "json") == "Soon: the soon door"
    # Settings the official code has no wording for keep mapgpt's own.
    reverie = template.system_variant(
        {"dataset": "reverie", "observations": "images", "output": "text", "map": "topological", "planning": "adaptive"}
    )
    assert len(reverie.parts) > 10


def _copy(tmp_path: Path, replace: tuple[str, str] | None = None, text: str | None = None) -> Path:
    shutil.copytree(SHAPE, tmp_path / "checkout")
    path = tmp_path / "checkout" / "GPT" / "one_stage_prompt_manager.py"
    if text is not None:
        path.write_text(text)
    if replace is not None:
        path.write_text(path.read_text().replace(*replace))
    return tmp_path / "checkout"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("def make_history", "def make_story"), "could not find method OneStagePromptManager.make_history"),
        (
            ("task_description = ", "description = "),
            "could not find the task description (task_description) of make_r2r_prompts",
        ),
        (('["halt"] + ', ""), "could not find the stop option"),
        (("class OneStagePromptManager", "class Other"), "could not find class OneStagePromptManager"),
    ],
)
def test_a_missing_part_is_named_in_one_line(tmp_path: Path, change: tuple[str, str], message: str) -> None:
    with pytest.raises(ConfigError) as err:
        import_official(_copy(tmp_path, replace=change))
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_missing_file_and_a_file_that_is_not_python_are_refused_in_one_line(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"does not exist; give the folder of your chen-judge/MapGPT checkout"):
        import_official(tmp_path)
    with pytest.raises(ConfigError, match=r"is not Python \(line 1"):
        import_official(_copy(tmp_path, text="def broken(:\n"))
