"""Is the server reading the whole prompt? Its reported prompt tokens against mapgpt's own count.

A chat template without a system role (llama-cpp-python's `--chat_format gemma`, some gateways')
drops the system message without a word, and a context window smaller than the prompt truncates
it; either way the server's `usage.prompt_tokens` comes back far below what the request holds.
Tokenizers differ by well under a factor of two on English text, so half of mapgpt's own count is
a safe line. That count is of the text only (every server counts images its own way), at four
characters a token: the BPE tables would cost a CLI process 1.5 s to load for a check this coarse.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from mapgpt_cli.llm.messages import message_text
from mapgpt_cli.llm.tokens import TOKENS_PER_MESSAGE

# Below this share of mapgpt's count, part of the prompt did not reach the model.
MIN_REPORTED_SHARE = 0.5
# Short requests (a probe, a test's "Say hi.") are too small for the comparison to mean anything.
MIN_CHECKED_TOKENS = 64
# The first answers are checked: a template or a context size drops the same on every request.
CHECKED_ANSWERS = 3
CHARS_PER_TOKEN = 4


def text_tokens(messages: list[Mapping[str, Any]]) -> int:
    """About how many tokens the messages' text holds (chat framing included, images left out)."""
    return sum(TOKENS_PER_MESSAGE + len(message_text(m.get("content"))) // CHARS_PER_TOKEN for m in messages)


def dropped_prompt(body: Mapping[str, Any], reported_prompt_tokens: int) -> str | None:
    """Why the server read far less than `body` holds (one clause with the fix), or None when it read it all."""
    messages = [m for m in body.get("messages", []) or [] if isinstance(m, Mapping)]
    own = text_tokens(messages)
    if own < MIN_CHECKED_TOKENS or reported_prompt_tokens >= MIN_REPORTED_SHARE * own:
        return None
    system = [m for m in messages if m.get("role") == "system"]
    without_system = text_tokens([m for m in messages if m.get("role") != "system"])
    counted = f"the server counted {reported_prompt_tokens} prompt tokens for a request of about {own}"
    if system and reported_prompt_tokens <= 1.5 * without_system:
        return (
            f"{counted}: it dropped the system message (about {own - without_system} tokens), as a chat template "
            "without a system role does (llama-cpp-python's --chat_format gemma); give the server a chat template "
            "that keeps it (scripts/llama_server.sh does), or pass --system-message as-user"
        )
    return (
        f"{counted}: it dropped or truncated part of the prompt, most likely a context window smaller than the "
        "prompt; raise the server's context size (llama-cpp-python: --n_ctx)"
    )
