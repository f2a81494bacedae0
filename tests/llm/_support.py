"""Shared pieces of the LLM tests: a fast client configuration and prompts like the agent's."""

from __future__ import annotations

import asyncio
import base64
from collections.abc import Awaitable
from typing import Any, TypeVar

from mapgpt_cli.llm import ChatClient, ChatRequest

T = TypeVar("T")

API_KEY = "sk-test-Zq8vW3rT6yU1iO4pA7sD9fG2hJ5kL0xC"
# Backoffs small enough that a test with several retries stays well under a second.
FAST = {"backoff_base_s": 0.005, "backoff_max_s": 0.02, "timeout_s": 2.0}

OPTIONS_PROMPT = (
    "Instruction: Walk past the sofa and stop at the kitchen door.\n"
    "History: The navigation has just begun, with no history.\n"
    "Action options (step 1):\n"
    "A. stop\n"
    "B. turn left to Place 1: a hallway with a rug\n"
    "C. go forward to Place 2: a kitchen with a table\n"
)


def run(coro: Awaitable[T]) -> T:
    return asyncio.run(coro)  # type: ignore[arg-type]


def user_request(text: str = OPTIONS_PROMPT, **kwargs: Any) -> ChatRequest:
    kwargs.setdefault("model", "scripted-model")
    return ChatRequest(messages=({"role": "user", "content": text},), **kwargs)


def image_part(data: bytes, detail: str = "low") -> dict[str, Any]:
    uri = "data:image/jpeg;base64," + base64.b64encode(data).decode()
    return {"type": "image_url", "image_url": {"url": uri, "detail": detail}}


def fast_client(base_url: str, api_key: str | None = API_KEY, **kwargs: Any) -> ChatClient:
    options = {**FAST, "cache": None, **kwargs}
    return ChatClient(base_url, api_key, **options)
