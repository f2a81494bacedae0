"""A captioning responder for the scripted Chat Completions server (tests, offline examples).

It reads the one image of a captioning request, hashes its bytes and answers with a scene and
objects drawn from that hash, so the same image always gets the same caption and different
images (almost always) different ones. The reply follows the requested response format: a JSON
object for json_schema / json_object, "Scene: ... / Objects: ..." lines for text.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import json
from collections.abc import Mapping
from typing import Any

from mapgpt_cli.testing.responders import ScriptedHTTPError

SCENES = (
    "a kitchen with a wooden table",
    "a bedroom with a large bed",
    "a hallway with framed pictures",
    "a living room with a grey sofa",
    "a bathroom with a white bathtub",
    "a staircase with a metal railing",
    "an office with a desk and a chair",
    "a dining room with a chandelier",
)
OBJECTS = ("chair", "lamp", "plant", "rug", "door", "window", "shelf", "mirror", "painting", "cabinet", "vase", "clock")
OBJECTS_PER_VIEW = 3


def _image_urls(request_json: Mapping[str, Any]) -> list[str]:
    urls = []
    for message in request_json.get("messages", []) or []:
        content = message.get("content") if isinstance(message, Mapping) else None
        for part in content if isinstance(content, list) else []:
            if isinstance(part, Mapping) and part.get("type") == "image_url":
                image = part.get("image_url")
                urls.append(str(image.get("url", "")) if isinstance(image, Mapping) else "")
    return urls


def image_digest(data_uri: str) -> str:
    """sha256 hex of a base64 data URI's bytes."""
    head, sep, payload = data_uri.partition(";base64,")
    if not sep or not head.startswith("data:"):
        raise ScriptedHTTPError(400, "image_url must be a base64 data URI")
    try:
        data = base64.b64decode(payload, validate=True)
    except (binascii.Error, ValueError):
        raise ScriptedHTTPError(400, "image_url carries invalid base64") from None
    return hashlib.sha256(data).hexdigest()


def caption_for_digest(digest: str) -> dict[str, Any]:
    """The scripted caption of an image whose bytes hash to `digest`: {"scene", "objects"}."""
    number = int(digest, 16)
    scene = SCENES[number % len(SCENES)]
    number //= len(SCENES)
    objects: list[str] = []
    while len(objects) < OBJECTS_PER_VIEW:
        name = OBJECTS[number % len(OBJECTS)]
        number //= len(OBJECTS)
        if name not in objects:
            objects.append(name)
        elif number == 0:
            break
    return {"scene": scene, "objects": objects}


def caption_responder(request_json: dict[str, Any]) -> str:
    """Answer a one-image captioning request; a request with no image or several is a 400."""
    urls = _image_urls(request_json)
    if len(urls) != 1:
        raise ScriptedHTTPError(400, f"a captioning request must carry exactly one image, this one has {len(urls)}")
    caption = caption_for_digest(image_digest(urls[0]))
    fmt = request_json.get("response_format")
    if isinstance(fmt, Mapping) and fmt.get("type") in ("json_schema", "json_object"):
        return json.dumps(caption)
    return f"Scene: {caption['scene']}\nObjects: {', '.join(caption['objects'])}"
