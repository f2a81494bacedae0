"""MapGPT prompts over a real R2R / REVERIE episode: sections, templates, ablations, images."""

from __future__ import annotations

import base64
import re

import pytest
from PIL import Image

from mapgpt_cli.agent.mapgpt_options import MapGPTOptions
from mapgpt_cli.agent.observations import (
    MAX_OBJECTS_PER_VIEW,
    NO_DESCRIPTION,
    ObservationSource,
    load_captions,
    text_observation,
)
from mapgpt_cli.agent.prompts import (
    INITIAL_HISTORY,
    INITIAL_PLANNING,
    CandidateView,
    HistoryEntry,
    build_prompt,
    option_label,
)
from mapgpt_cli.agent.task_description import task_description
from mapgpt_cli.agent.topo_map import Sighting, TopologicalMap
from mapgpt_cli.data.captions import SceneCaption
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.objects import objects_in_view
from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import Simulator, direction_phrase

OPTION_LINE = re.compile(
    r"^([A-Z]+)\. (stop|(go forward|turn left|turn right|turn around|go up|go down) to Place (\d+)(.*))$"
)


class Walk:
    """Walks the annotated path like the agent does, keeping the map and history for prompts."""

    def __init__(self, scan, episode, source: ObservationSource) -> None:
        self.scan, self.episode, self.source = scan, episode, source
        self.sim = Simulator(scan, episode.start_viewpoint, episode.start_heading_rad)
        start = episode.start_viewpoint
        self.topo = TopologicalMap(start, tuple(scan.positions_f32[scan.idx(start)]), episode.start_heading_rad)
        self.history: list[HistoryEntry] = []
        self.step = -1
        self.views: list[CandidateView] = []
        self._observe()

    def _observe(self) -> None:
        self.step += 1
        state = self.sim.state
        cands = self.sim.candidates()
        self.topo.observe_step(
            state.viewpoint,
            [
                Sighting(c.viewpoint, c.position, self.source.observe(state.viewpoint, c.view_index, c.viewpoint))
                for c in cands
            ],
        )
        self.views = [
            CandidateView(
                self.topo.place_id(c.viewpoint),
                c.viewpoint,
                direction_phrase(c.heading_rad, state.heading_rad, c.elevation_rad),
            )
            for c in cands
        ]

    def move(self, viewpoint: str) -> None:
        view = next(v for v in self.views if v.viewpoint == viewpoint)
        self.history.append(HistoryEntry(self.step, view.direction, view.place_id))
        self.sim.move_to(viewpoint)
        self._observe()

    def prompt(self, config: MapGPTOptions, **kwargs):
        return build_prompt(
            config,
            instruction=self.episode.instruction,
            step=self.step,
            topo_map=self.topo,
            candidates=self.views,
            history=self.history,
            **kwargs,
        )


def _walk(scan, episode, data_dir, moves: int, **source_kwargs) -> Walk:
    walk = Walk(scan, episode, ObservationSource(data_dir, episode.scan, **source_kwargs))
    for vp in episode.gt_path[1 : moves + 1]:
        walk.move(vp)
    return walk


def _user_text(prompt) -> str:
    content = prompt.messages[1]["content"]
    return content if isinstance(content, str) else content[-1]["text"]


def test_task_description_explains_every_input_and_output():
    r2r = task_description(MapGPTOptions(dataset="r2r"))
    for name in (
        "'Instruction'",
        "'History'",
        "'Trajectory'",
        "'Map'",
        "'Supplementary Info'",
        "'Previous Planning'",
        "'Action options'",
        "'Thought'",
        "'Distance'",
        "'New Planning'",
        "'Action'",
        "Image i",
    ):
        assert name in r2r, name
    assert "step after another" in r2r and "Surroundings" not in r2r
    reverie = task_description(MapGPTOptions(dataset="reverie", observations="text"))
    assert "'Surroundings'" in reverie and "ignore that part" in reverie
    assert "'Distance'" not in reverie and "Image i" not in reverie
    bare = task_description(MapGPTOptions(map_mode="none", planning="none", output="json"))
    for absent in ("'Trajectory'", "'Map'", "'Supplementary Info'", "'Previous Planning'", "'new_planning'"):
        assert absent not in bare, absent
    assert "JSON" in bare and "'action'" in bare


def test_first_step_prompt_has_the_paper_sections(scan, episode, data_dir):
    walk = _walk(scan, episode, data_dir, 0)
    prompt = walk.prompt(MapGPTOptions(observations="text"))
    text = _user_text(prompt)
    assert prompt.messages[0] == {"role": "system", "content": prompt.sections["task"]}
    assert text.startswith(
        # mapgpt's own wording strips the annotation's text (val_unseen's ends in a space)
        f"Instruction: {episode.instruction.strip()}\nHistory: {INITIAL_HISTORY}\nTrajectory: Place 0\nMap:\n"
    )
    assert f"Previous Planning:\n{INITIAL_PLANNING}\n" in text
    assert "Supplementary Info:\nNothing yet.\n" in text
    assert "Action options (step 0):\n" in text
    assert prompt.sections["map"] == "Place 0 is connected with Places " + ", ".join(
        str(i) for i in range(1, len(walk.views) + 1)
    )
    # Before stop_after, no stop: every option moves to a candidate, labelled from A.
    assert not prompt.stop_allowed
    lines = prompt.sections["action_options"].splitlines()
    assert len(lines) == len(walk.views) == len(prompt.options)
    for k, (line, view, option) in enumerate(zip(lines, walk.views, prompt.options, strict=False)):
        match = OPTION_LINE.match(line)
        assert match, line
        assert match.group(1) == option_label(k) == option.label
        assert int(match.group(4)) == view.place_id == option.place_id
        assert (
            line
            == f"{option.label}. {view.direction} Place {view.place_id}: {walk.topo.observation(view.place_id).text}"
        )
        assert option.path == (view.viewpoint,) and option.viewpoint == view.viewpoint
        assert option.action == f"{view.direction} Place {view.place_id}"


def test_stop_is_offered_from_stop_after(scan, episode, data_dir):
    walk = _walk(scan, episode, data_dir, 3)
    prompt = walk.prompt(MapGPTOptions(observations="text"))
    assert prompt.stop_allowed and prompt.options[0].is_stop
    assert prompt.sections["action_options"].splitlines()[0] == "A. stop"
    assert len(prompt.options) == len(walk.views) + 1
    early = walk.prompt(MapGPTOptions(observations="text", stop_after=4))
    assert not early.stop_allowed and all(not o.is_stop for o in early.options)
    assert walk.prompt(MapGPTOptions(observations="text", stop_after=0)).stop_allowed


def test_history_trajectory_map_and_supplementary_after_moves(scan, episode, data_dir):
    walk = _walk(scan, episode, data_dir, 2)
    prompt = walk.prompt(MapGPTOptions(observations="text"), previous_planning="Go past the bar, then left.")
    topo = walk.topo
    p1, p2 = topo.place_id(episode.gt_path[1]), topo.place_id(episode.gt_path[2])
    history = prompt.sections["history"]
    assert re.fullmatch(rf"step 0: [a-z ]+ to Place {p1}: .+, step 1: [a-z ]+ to Place {p2}: .+", history), history
    assert prompt.sections["trajectory"] == f"Place 0 {p1} {p2}"
    assert prompt.sections["map"].splitlines() == topo.connectivity_lines()
    assert len(topo.connectivity_lines()) == 3
    supp = prompt.sections["supplementary"].splitlines()
    assert [int(re.match(r"Place (\d+): ", s).group(1)) for s in supp] == topo.supplementary_ids()
    assert prompt.sections["previous_planning"] == "Go past the bar, then left."


def test_map_ablations(scan, episode, data_dir):
    walk = _walk(scan, episode, data_dir, 2)
    none = walk.prompt(MapGPTOptions(observations="text", map_mode="none"))
    assert not {"trajectory", "map", "supplementary"} & set(none.sections)
    assert "Map:" not in _user_text(none) and "Trajectory:" not in _user_text(none)
    coord = walk.prompt(MapGPTOptions(observations="text", map_mode="coordinate"))
    lines = coord.sections["map"].splitlines()
    assert len(lines) == len(walk.topo) and lines[0] == "Place 0 is at x=0.0, y=0.0, z=0.0"
    assert all(re.fullmatch(r"Place \d+ is at x=-?\d+\.\d, y=-?\d+\.\d, z=-?\d+\.\d", line) for line in lines)
    assert "is connected with" not in _user_text(coord)


def test_planning_ablations(scan, episode, data_dir):
    walk = _walk(scan, episode, data_dir, 3)
    none = walk.prompt(MapGPTOptions(observations="text", planning="none"))
    assert "previous_planning" not in none.sections and "New Planning" not in none.sections["task"]
    assert all(len(o.path) <= 1 for o in none.options)
    action = walk.prompt(MapGPTOptions(observations="text", planning="action"))
    jumps = [o for o in action.options if len(o.path) > 1]
    assert {o.place_id for o in jumps} == set(walk.topo.supplementary_ids())
    here = walk.sim.state.viewpoint
    for option in jumps:
        assert option.text.startswith(f"go to Place {option.place_id} via Place")
        walked = [here, *option.path]
        assert all(scan.is_edge(a, b) for a, b in zip(walked, walked[1:], strict=False))
        assert option.path[-1] == walk.topo.viewpoint_of(option.place_id)
    assert "previous_planning" not in action.sections


def test_json_output_asks_for_a_schema_limited_to_the_labels(scan, episode, data_dir):
    walk = _walk(scan, episode, data_dir, 3)
    prompt = walk.prompt(MapGPTOptions(observations="text", output="json"))
    assert prompt.response_format == "json_schema"
    schema = prompt.json_schema["schema"]
    assert schema["required"] == ["thought", "distance", "new_planning", "action"]
    assert schema["properties"]["action"]["enum"] == list(prompt.labels)
    assert "JSON" in prompt.sections["task"]
    assert walk.prompt(MapGPTOptions(observations="text")).response_format == "text"


def test_reverie_prompt_has_surroundings(data_dir):
    episode = load_episodes(data_dir, "reverie", "val_unseen")[0]
    scan = load_scan(data_dir, episode.scan)
    source = ObservationSource(data_dir, episode.scan)
    walk = Walk(scan, episode, source)
    config = MapGPTOptions(dataset="reverie", observations="text", output="json")
    prompt = walk.prompt(config, surroundings=source.surroundings(episode.start_viewpoint))
    text = _user_text(prompt)
    assert f"Surroundings: {prompt.sections['surroundings']}\n" in text
    assert prompt.sections["surroundings"] == source.surroundings(episode.start_viewpoint)
    assert "distance" not in prompt.json_schema["schema"]["properties"]
    assert "target object" in prompt.sections["task"]


def test_observations_come_from_the_observing_viewpoints_view(scan, episode, data_dir, tmp_path):
    start = episode.start_viewpoint
    source = ObservationSource(data_dir, episode.scan, images_dir=tmp_path)
    cands = Simulator(scan, start, 0.0).candidates()
    with_objects = [c for c in cands if objects_in_view(data_dir, episode.scan, start, c.view_index)]
    assert with_objects, "some view of this start should show annotated objects"
    for cand in with_objects:
        obs = source.observe(start, cand.view_index, cand.viewpoint)
        names = objects_in_view(data_dir, episode.scan, start, cand.view_index)[:MAX_OBJECTS_PER_VIEW]
        assert obs.text == text_observation(None, names)
        assert obs.image_path == tmp_path / episode.scan / start / f"{cand.view_index}.jpg"
        assert (obs.viewpoint, obs.seen_from) == (cand.viewpoint, start)


def test_captions_make_the_scene_part(scan, episode, data_dir):
    start = episode.start_viewpoint
    cand = Simulator(scan, start, 0.0).candidates()[0]
    captions = {
        f"{episode.scan}_{start}_{cand.view_index}": "a hotel lobby with a bar.",
        f"{episode.scan}_{cand.viewpoint}": "a lobby",
    }
    source = ObservationSource(data_dir, episode.scan, captions=captions)
    assert source.observe(start, cand.view_index, cand.viewpoint).text.startswith("a hotel lobby with a bar")
    # Without a caption of that view, the place's own caption is used.
    other_view = (cand.view_index + 1) % 36
    assert source.observe(start, other_view, cand.viewpoint).text.startswith("a lobby")
    assert text_observation("a hall", ["door", "lamp"]) == "a hall, which also includes door, lamp"
    assert text_observation(None, ["door"]) == "a view which includes door"
    assert text_observation(None, []) == "no description available"


def test_captions_file_format_is_checked(tmp_path):
    good = tmp_path / "captions.json"
    good.write_text('{"scan_vp_3": "a kitchen", "scan_vp_4": {"scene": "a hall", "objects": ["door"]}}')
    assert load_captions(good) == {
        "scan_vp_3": SceneCaption("a kitchen"),
        "scan_vp_4": SceneCaption("a hall", ("door",)),
    }
    bad = tmp_path / "bad.json"
    bad.write_text('{"scan_vp_3": ["a kitchen"]}')
    with pytest.raises(DataError, match=r"bad.json: the value of 'scan_vp_3' must be"):
        load_captions(bad)
    with pytest.raises(DataError, match="missing"):
        load_captions(tmp_path / "absent.json")


# -- images ----------------------------------------------------------------------------


def _write_images(root, scan, route) -> None:
    """A tiny distinct JPEG for every candidate view seen along the route."""
    colour = 0
    for vp in route:
        sim = Simulator(scan, vp, 0.0)
        for cand in sim.candidates():
            path = root / scan.scan_id / vp / f"{cand.view_index}.jpg"
            if not path.exists():
                path.parent.mkdir(parents=True, exist_ok=True)
                colour += 7
                Image.new("RGB", (4, 4), (colour % 256, 40, 90)).save(path, "JPEG")


def _image_parts(prompt):
    content = prompt.messages[1]["content"]
    labels = [p["text"] for p in content if p["type"] == "text"][:-1]
    images = [p["image_url"] for p in content if p["type"] == "image_url"]
    return labels, images


def test_images_are_labelled_and_embedded_as_data_uris(scan, episode, data_dir, tmp_path):
    _write_images(tmp_path, scan, episode.gt_path)
    walk = _walk(scan, episode, data_dir, 2, images_dir=tmp_path)
    prompt = walk.prompt(MapGPTOptions(observations="images"))
    labels, images = _image_parts(prompt)
    # Every place with an observation gets its image: all but the start, which was never a candidate here.
    with_image = [i for i in range(len(walk.topo)) if walk.topo.observation(i) is not None]
    assert labels == [f"Image {i}:" for i in with_image]
    assert all(img["detail"] == "low" and img["url"].startswith("data:image/jpeg;base64,") for img in images)
    first = walk.topo.observation(with_image[0]).image_path
    assert base64.b64decode(images[0]["url"].split(",", 1)[1]) == first.read_bytes()
    for view in walk.views:
        assert (
            f"Place {view.place_id}, which is corresponding to Image {view.place_id}"
            in prompt.sections["action_options"]
        )
    # Logs reference images by path and digest, never by their bytes.
    assert "base64" not in "".join(prompt.sections.values())
    assert f"Image {with_image[0]}: {first} sha256:" in prompt.sections["images"]


def test_image_budget_keeps_candidates_first_then_recent_supplementary(scan, episode, data_dir, tmp_path):
    _write_images(tmp_path, scan, episode.gt_path)
    walk = _walk(scan, episode, data_dir, 3, images_dir=tmp_path)
    cand_ids = [v.place_id for v in walk.views]
    supp = walk.topo.supplementary_ids()
    assert len(supp) >= 2
    newest_supp = max(supp, key=lambda i: (walk.topo.last_seen_step(i), i))
    limit = len(cand_ids) + 1
    prompt = walk.prompt(MapGPTOptions(observations="images", image_limit=limit))
    shown = sorted(img.place_id for img in prompt.images)
    assert shown == sorted([*cand_ids, newest_supp])
    assert len(_image_parts(prompt)[1]) == limit
    # Places left without a picture are described in text instead.
    for place_id in supp:
        line = next(s for s in prompt.sections["supplementary"].splitlines() if s.startswith(f"Place {place_id}"))
        if place_id == newest_supp:
            assert line.endswith(f"Image {place_id}")
        else:
            assert line == f"Place {place_id}: {walk.topo.observation(place_id).text}"


def test_image_budget_smaller_than_candidates_never_forces_a_stop(scan, episode, data_dir, tmp_path):
    _write_images(tmp_path, scan, episode.gt_path)
    walk = _walk(scan, episode, data_dir, 2, images_dir=tmp_path)
    prompt = walk.prompt(MapGPTOptions(observations="images", image_limit=1))
    assert [img.place_id for img in prompt.images] == [walk.views[0].place_id]
    assert not prompt.stop_allowed and len(prompt.options) == len(walk.views)
    second = walk.views[1]
    assert (
        f"Place {second.place_id}: {walk.topo.observation(second.place_id).text}" in prompt.sections["action_options"]
    )
    none = walk.prompt(MapGPTOptions(observations="images", image_limit=0))
    assert none.images == () and isinstance(none.messages[1]["content"], str)


def test_text_beyond_the_image_budget_follows_the_object_source(scan, episode, data_dir, tmp_path):
    _write_images(tmp_path, scan, episode.gt_path)
    config = MapGPTOptions(observations="images", image_limit=1)
    rows = {}
    for objects in ("annotations", "captions", "none"):
        walk = _walk(scan, episode, data_dir, 2, images_dir=tmp_path, objects=objects)
        described = [row for row in walk.prompt(config).sections["action_options"].splitlines() if ": " in row]
        assert described, objects  # the places past the budget are described in text
        rows[objects] = described
    # Without captions, R2R's default source (captions) and none name nothing: no ground truth leaks in.
    for objects in ("captions", "none"):
        assert all(row.endswith(f": {NO_DESCRIPTION}") for row in rows[objects]), rows[objects]
    assert any("includes" in row for row in rows["annotations"])


def test_missing_image_names_the_file(scan, episode, data_dir, tmp_path):
    walk = _walk(scan, episode, data_dir, 0, images_dir=tmp_path)
    with pytest.raises(DataError, match=re.escape(str(tmp_path / episode.scan / episode.start_viewpoint))):
        walk.prompt(MapGPTOptions(observations="images"))


def test_bad_config_is_a_config_error():
    with pytest.raises(ConfigError, match="map mode"):
        MapGPTOptions(map_mode="grid")
    with pytest.raises(ConfigError, match="planning"):
        MapGPTOptions(planning="greedy")


def test_option_labels_go_past_z():
    assert [option_label(i) for i in (0, 1, 25, 26, 27, 51, 52)] == ["A", "B", "Z", "AA", "AB", "AZ", "BA"]
