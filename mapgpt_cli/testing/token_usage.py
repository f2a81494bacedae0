"""Real token usage for the loopback Chat Completions server: billed counts and prompt-cache hits.

`TokenUsage` counts a request's prompt with the model's real tokenizer (llm/tokens: o200k or
cl100k, 85 per low-detail image) and its reply likewise, and reports as `cached_tokens` the
longest prefix it shares with an earlier request, in OpenAI's steps (nothing below 1024 tokens,
then whole 128-token blocks), as OpenAI's automatic prompt caching does. Pass one as
`ScriptedChatServer(usage=TokenUsage())`.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Mapping
from typing import Any

from mapgpt_cli.llm.tokens import (
    cached_tokens_for_prefix,
    count_text_tokens,
    load_encodings,
    request_token_ids,
    shared_prefix_tokens,
    tokenizer_for,
)

# How many earlier prompts a cache lookup compares with (a provider keeps them minutes, not forever).
DEFAULT_REMEMBERED_PROMPTS = 512


class TokenUsage:
    """`usage(body, reply)` -> the `usage` object of a chat.completion, counted with the real tokenizer."""

    def __init__(self, *, report_cached: bool = True, remembered_prompts: int = DEFAULT_REMEMBERED_PROMPTS) -> None:
        self.report_cached = report_cached
        self._seen: deque[list[int]] = deque(maxlen=max(1, remembered_prompts))
        self._lock = threading.Lock()
        # Read the tables before the server answers anything: a first reply that waits seconds for
        # them would look like a slow server to a client with a short timeout.
        load_encodings()

    def __call__(self, body: Mapping[str, Any], reply: str) -> dict[str, Any]:
        tokenizer = tokenizer_for(str(body.get("model", "")))
        encoding = tokenizer.encoding
        messages = [m for m in body.get("messages", []) or [] if isinstance(m, Mapping)]
        ids = request_token_ids(messages, encoding, tokenizer.image_tokens)
        with self._lock:
            prefix = max((shared_prefix_tokens(ids, seen) for seen in self._seen), default=0)
            self._seen.append(ids)
        prompt_tokens = len(ids)
        completion_tokens = max(1, count_text_tokens(reply, encoding))
        usage: dict[str, Any] = {
            "prompt_tokens": prompt_tokens,
            "completion_tokens": completion_tokens,
            "total_tokens": prompt_tokens + completion_tokens,
        }
        if self.report_cached:
            # The whole prompt is never served from the cache: the model reads at least its last token.
            cached = cached_tokens_for_prefix(min(prefix, prompt_tokens - 1))
            usage["prompt_tokens_details"] = {"cached_tokens": cached}
        return usage
