"""Chat Completions message content: a string or a list of typed parts (text, images as data URIs)."""

from __future__ import annotations

import base64
from collections.abc import Mapping
from typing import Any


def message_text(content: Any, *, sep: str = "\n") -> str:
    """The text of a message's content: the string itself, or its text parts joined (images skipped)."""
    if content is None:
        return ""
    if isinstance(content, str):
        return content
    if isinstance(content, (list, tuple)):
        return sep.join(
            str(part.get("text", ""))
            for part in content
            if isinstance(part, Mapping) and part.get("type", "text") == "text"
        )
    return str(content)


def image_data_uri(data: bytes, media_type: str = "image/jpeg") -> str:
    """An image's bytes as a base64 data URI, the way every image goes into a request."""
    return f"data:{media_type};base64," + base64.b64encode(data).decode("ascii")


def image_part(data_uri: str, detail: str = "low") -> dict[str, Any]:
    """A Chat Completions image content part (`detail` low: a fixed 85 tokens per image at OpenAI)."""
    return {"type": "image_url", "image_url": {"url": data_uri, "detail": detail}}
