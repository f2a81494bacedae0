"""Reading Chat Completions messages, whose content is a string or a list of typed parts."""

from __future__ import annotations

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
