"""The captions file: key forms, value shapes, one error line naming the file and the first bad key, atomic writes."""

from __future__ import annotations

import json

import pytest

from mapgpt_cli.data.captions import SceneCaption, is_caption_key, read_captions, write_captions
from mapgpt_cli.errors import DataError

VP = "c9e8dc09263e4d0da77d16de0ecddd39"


@pytest.mark.parametrize(
    "key, ok",
    [
        (f"8194nk5LbLH_{VP}_14", True),
        (f"8194nk5LbLH_{VP}_0", True),
        (f"8194nk5LbLH_{VP}_35", True),
        (f"8194nk5LbLH_{VP}", True),  # a place as a whole
        (f"demo_house_{VP}_3", True),  # the demo scan's id holds an underscore
        (f"8194nk5LbLH_{VP}_36", True),  # NavGPT's views follow the 36: 36..59
        (f"8194nk5LbLH_{VP}_60", False),
        (f"8194nk5LbLH_{VP}_-1", False),
        ("kitchen", False),
        (f"8194nk5LbLH {VP}_3", False),
        (f"_{VP}_3", False),
        ("", False),
    ],
)
def test_caption_keys(key, ok):
    assert is_caption_key(key) is ok


def test_strings_and_dicts_are_read(tmp_path):
    path = tmp_path / "captions.json"
    path.write_text(
        json.dumps(
            {
                f"s1_{VP}_3": "a kitchen",
                f"s1_{VP}_4": {"scene": "a hall", "objects": ["door", "lamp"]},
                f"s1_{VP}_5": {"scene": "a bedroom"},
                f"s1_{VP}": "a house",
            }
        )
    )
    assert read_captions(path) == {
        f"s1_{VP}_3": SceneCaption("a kitchen"),
        f"s1_{VP}_4": SceneCaption("a hall", ("door", "lamp")),
        f"s1_{VP}_5": SceneCaption("a bedroom"),
        f"s1_{VP}": SceneCaption("a house"),
    }


@pytest.mark.parametrize(
    "content, fragment",
    [
        ('["a kitchen"]', "not a JSON list"),
        ('"a kitchen"', "not a JSON str"),
        (f'{{"s1_{VP}_3": "a hall", "s1_{VP}_4": ["a kitchen"]}}', f"the value of 's1_{VP}_4' must be"),
        (f'{{"s1_{VP}_3": {{"scene": 3}}}}', f"the value of 's1_{VP}_3' must be"),
        (f'{{"s1_{VP}_3": {{"objects": ["door"]}}}}', f"the value of 's1_{VP}_3' must be"),
        (f'{{"s1_{VP}_3": {{"scene": "a hall", "objects": "door"}}}}', f"the value of 's1_{VP}_3' must be"),
        (f'{{"s1_{VP}_3": {{"scene": "a hall", "object": ["door"]}}}}', f"the value of 's1_{VP}_3' must be"),
        (f'{{"s1_{VP}_3": "a", "kitchen": "a kitchen", "hall": "a hall"}}', "key 'kitchen' is not of the form"),
        (f'{{"s1_{VP}_99": "a hall"}}', f"key 's1_{VP}_99' is not of the form"),
        ('{"s1_x": "a hall"', "not valid JSON"),
    ],
)
def test_a_misshapen_file_is_one_error_naming_it_and_the_first_bad_key(tmp_path, content, fragment):
    path = tmp_path / "captions.json"
    path.write_text(content)
    with pytest.raises(DataError) as info:
        read_captions(path)
    message = str(info.value)
    assert str(path) in message and fragment in message and "\n" not in message


def test_write_is_sorted_one_entry_per_line_and_reads_back(tmp_path):
    path = tmp_path / "captions.json"
    captions = {f"s1_{VP}_7": SceneCaption("a hall", ("door",)), f"s1_{VP}_2": SceneCaption("a kitchen, bright")}
    write_captions(path, captions)
    lines = path.read_text().splitlines()
    assert lines[0] == "{" and lines[-1] == "}" and len(lines) == 4
    assert lines[1].startswith(f' "s1_{VP}_2": ') and lines[2].startswith(f' "s1_{VP}_7": ')
    assert read_captions(path) == captions
    assert json.loads(path.read_text())[f"s1_{VP}_7"] == {"scene": "a hall", "objects": ["door"]}
    write_captions(path, {})
    assert read_captions(path) == {}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["captions.json"]  # no temp file left behind


def test_a_write_that_fails_leaves_the_old_file(tmp_path):
    path = tmp_path / "captions.json"
    write_captions(path, {f"s1_{VP}_2": SceneCaption("a kitchen")})
    with pytest.raises(DataError, match="cannot be written"):
        write_captions(tmp_path / "no" / "such" / "captions.json", {})
    assert read_captions(path) == {f"s1_{VP}_2": SceneCaption("a kitchen")}
