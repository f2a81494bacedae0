"""Captioning one view: the request (one image, detail low, a JSON schema) and tolerant reading of replies."""

from __future__ import annotations

import base64
import hashlib
import json

import pytest

from mapgpt_cli.data.captions import SceneCaption
from mapgpt_cli.llm.cache import request_key
from mapgpt_cli.testing import ScriptedHTTPError
from mapgpt_cli.testing.scripted_captions import caption_for_digest, caption_responder
from mapgpt_cli.views.caption import CAPTION_SCHEMA, MAX_OBJECTS, caption_request, parse_caption_reply

JPEG = b"\xff\xd8\xff\xe0 not really a jpeg \xff\xd9"


def test_the_request_carries_one_image_at_detail_low_and_asks_for_json():
    request = caption_request("gpt-4o", JPEG, max_tokens=200)
    assert request.model == "gpt-4o" and request.max_tokens == 200 and request.temperature == 0.0
    assert request.response_format == "json_schema" and request.json_schema == CAPTION_SCHEMA
    parts = [p for m in request.messages if isinstance(m["content"], list) for p in m["content"]]
    images = [p for p in parts if p["type"] == "image_url"]
    assert len(images) == 1 and images[0]["image_url"]["detail"] == "low"
    url = images[0]["image_url"]["url"]
    assert url.startswith("data:image/jpeg;base64,") and base64.b64decode(url.split(",", 1)[1]) == JPEG
    text = " ".join(p["text"] for p in parts if p["type"] == "text")
    assert '"scene"' in text and '"objects"' in text
    # The cache key depends on the image bytes, not on where the file was.
    assert request_key(request, "http://x/v1") == request_key(
        caption_request("gpt-4o", JPEG, max_tokens=200), "http://x/v1"
    )
    assert request_key(request, "http://x/v1") != request_key(
        caption_request("gpt-4o", JPEG + b"!", max_tokens=200), "http://x/v1"
    )


@pytest.mark.parametrize(
    "reply, expected",
    [
        (
            '{"scene": "a kitchen with a table", "objects": ["table", "chair"]}',
            ("a kitchen with a table", ("table", "chair")),
        ),
        ('```json\n{"scene": "A hallway.", "objects": ["Door", "door", " rug "]}\n```', ("A hallway", ("door", "rug"))),
        (
            'Here you go: {"Scene": "a bedroom", "Objects": "bed, lamp; window"} Hope it helps.',
            ("a bedroom", ("bed", "lamp", "window")),
        ),
        ('{"description": "an office", "items": ["desk"]}', ("an office", ("desk",))),
        ('{"scene": "a bathroom"}', ("a bathroom", ())),
        ('{"objects": ["sofa"]}', ("", ("sofa",))),
        (
            "Scene: a living room with a sofa\nObjects: sofa, lamp, rug",
            ("a living room with a sofa", ("sofa", "lamp", "rug")),
        ),
        ("**Scene:** a staircase.\n**Objects:**\n", ("a staircase", ())),
        ("- Objects: none", None),
        ("A dining room with a long table.\nThere is also a window.", ("A dining room with a long table", ())),
        ('{"scene": "a hall", "objects": ["none"]}', ("a hall", ())),
        ("", None),
        ("I'm sorry, I can't help with identifying this image.", None),
        ("I cannot describe this image.", None),
        ("Sorry - no.", None),
        ("   ", None),
        ('{"scene": "", "objects": []}', None),
    ],
)
def test_replies_are_read_tolerantly(reply, expected):
    caption = parse_caption_reply(reply)
    if expected is None:
        assert caption is None
    else:
        assert caption == SceneCaption(expected[0], expected[1])


def test_at_most_max_objects_are_kept():
    reply = json.dumps({"scene": "a store room", "objects": [f"box {i}" for i in range(20)]})
    caption = parse_caption_reply(reply)
    assert caption is not None and len(caption.objects) == MAX_OBJECTS


def _scripted(request, fmt=None):
    body = {"model": request.model, "messages": list(request.messages)}
    if fmt:
        body["response_format"] = {"type": fmt}
    return caption_responder(body)


def test_the_scripted_captioner_answers_from_the_image_hash_in_each_format():
    request = caption_request("m", JPEG)
    expected = caption_for_digest(hashlib.sha256(JPEG).hexdigest())
    assert json.loads(_scripted(request, "json_object")) == expected
    assert parse_caption_reply(_scripted(request)) == SceneCaption(expected["scene"], tuple(expected["objects"]))
    scenes = {caption_for_digest(hashlib.sha256(bytes([i])).hexdigest())["scene"] for i in range(40)}
    assert len(scenes) > 4  # different images get different captions


def test_the_scripted_captioner_refuses_a_request_without_exactly_one_image():
    with pytest.raises(ScriptedHTTPError, match="exactly one image, this one has 0"):
        caption_responder({"messages": [{"role": "user", "content": "describe"}]})
    request = caption_request("m", JPEG)
    two = {"messages": [{"role": "user", "content": request.messages[1]["content"] * 2}]}
    with pytest.raises(ScriptedHTTPError, match="this one has 2"):
        caption_responder(two)
