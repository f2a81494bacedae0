"""Chat Completions message content: a string or a list of typed parts (text, images as data URIs)."""

from __future__ import annotations

import base64
import json
import re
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


def reply_json_object(text: str) -> dict[str, Any] | None:
    """The JSON object a reply holds (from its first `{` to its last `}`, so fences and prose around it pass), or None."""
    start, end = text.find("{"), text.rfind("}")
    if start < 0 or end <= start:
        return None
    try:
        data = json.loads(text[start : end + 1])
    except json.JSONDecodeError:
        return None
    return data if isinstance(data, dict) else None


def plain_key(key: object) -> str:
    """A reply's JSON key as letters only, lower case: 'New Planning', 'new_planning' -> 'newplanning'."""
    return re.sub(r"[^a-z]", "", str(key).lower())


def fold_system_messages(messages: tuple[Any, ...]) -> tuple[Any, ...]:
    """The messages with every system message's text put before the first user message's content.

    For servers whose chat template has no system role (Gemma's, llama-cpp-python's `--chat_format gemma`),
    which would otherwise drop it; the texts are joined by a blank line, as Gemma's own template joins them.
    """
    system = [m for m in messages if isinstance(m, Mapping) and m.get("role") == "system"]
    if not system:
        return messages
    preamble = "\n\n".join(message_text(m.get("content")) for m in system)
    rest = [m for m in messages if not (isinstance(m, Mapping) and m.get("role") == "system")]
    at = next((i for i, m in enumerate(rest) if isinstance(m, Mapping) and m.get("role") == "user"), None)
    if at is None:
        return ({"role": "user", "content": preamble}, *rest)
    first = rest[at]
    content = first.get("content")
    if isinstance(content, (list, tuple)):
        folded: Any = [{"type": "text", "text": preamble + "\n\n"}, *content]
    else:
        folded = preamble + "\n\n" + message_text(content)
    rest[at] = {**first, "content": folded}
    return tuple(rest)
