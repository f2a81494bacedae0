"""Offline token counts of Chat Completions requests, as OpenAI bills them.

Text goes through the model's own BPE (`bpe-openai` ships o200k_base and cl100k_base, so nothing
is downloaded). Each message costs 3 tokens of chat framing (`<|start|>role<|message|>...<|end|>`)
plus its role and content, a `name` one more, and the reply is primed with 3 (OpenAI cookbook,
"How to count tokens with tiktoken"). A low-detail image costs a flat 85 tokens (OpenAI vision
pricing); a high-detail one 85 + 170 per 512-px tile. The JSON schema of a structured-output
request is not counted: OpenAI does not publish how it is rendered.

`request_token_ids` lays the request out as one token sequence (framing tokens and images get
stand-in ids), so two requests can be compared for the prefix a provider's prompt cache reuses.
"""

from __future__ import annotations

import hashlib
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Protocol

O200K = "o200k_base"
CL100K = "cl100k_base"
TOKENS_PER_MESSAGE = 3
TOKENS_PER_NAME = 1
REPLY_PRIMING_TOKENS = 3
LOW_DETAIL_IMAGE_TOKENS = 85
# gpt-4o-mini bills images at about 33 times the text-token count, so that an image costs what
# it costs on gpt-4o: 2833 tokens at detail low (OpenAI's vision pricing).
MINI_LOW_DETAIL_IMAGE_TOKENS = 2833
HIGH_DETAIL_TILE_TOKENS = 170
# OpenAI's prompt cache: only prompts of 1024 tokens or more are cached, in 128-token steps.
CACHE_MIN_TOKENS = 1024
CACHE_BLOCK_TOKENS = 128

# Model-name prefixes, most specific first (gpt-4o before gpt-4).
_ENCODING_PREFIXES: tuple[tuple[str, str], ...] = (
    ("gpt-4o", O200K),
    ("gpt-4.1", O200K),
    ("gpt-4.5", O200K),
    ("gpt-5", O200K),
    ("chatgpt-4o", O200K),
    ("o1", O200K),
    ("o3", O200K),
    ("o4", O200K),
    ("gpt-4", CL100K),
    ("gpt-3.5", CL100K),
    ("gpt-35", CL100K),
)
# Stand-in token ids for what is not text: negative, so they never equal a BPE id.
_START, _MESSAGE, _END, _NAME, _REPLY = -1, -2, -3, -4, -5


class _Encoding(Protocol):
    def encode_ordinary(self, text: str) -> list[int]: ...


@dataclass(frozen=True)
class Tokenizer:
    """Which BPE counts a model's tokens; `note` says when the choice is a guess."""

    encoding: str
    note: str | None = None
    image_tokens: int = LOW_DETAIL_IMAGE_TOKENS  # per low-detail image


def tokenizer_for(model: str) -> Tokenizer:
    """The encoding OpenAI uses for `model` (an API model name); unknown models get o200k with a note."""
    name = model.strip().lower()
    for prefix, encoding in _ENCODING_PREFIXES:
        if name.startswith(prefix):
            mini = name.startswith("gpt-4o-mini")
            return Tokenizer(encoding, image_tokens=MINI_LOW_DETAIL_IMAGE_TOKENS if mini else LOW_DETAIL_IMAGE_TOKENS)
    return Tokenizer(O200K, note=f"model {model!r} is not an OpenAI model: its tokens are counted with o200k_base")


@lru_cache(maxsize=4)
def _encoding(name: str) -> _Encoding:
    with warnings.catch_warnings():
        # bpe-openai 0.1.4 reads its tables (about 1.5 s, on first use only) with
        # importlib.resources.open_binary, deprecated since Python 3.11.
        warnings.simplefilter("ignore", DeprecationWarning)
        import bpe_openai  # type: ignore[import-untyped]

        enc: _Encoding = bpe_openai.get_encoding(name)
    return enc


def load_encodings(*names: str) -> None:
    """Read these BPE tables now (about 1.5 s each, once per process) rather than at their first count."""
    for name in names or (O200K, CL100K):
        _encoding(name)


@lru_cache(maxsize=4096)
def _text_ids(encoding: str, text: str) -> tuple[int, ...]:
    # Prompts repeat whole strings (the task description, option lines) across steps and episodes.
    return tuple(_encoding(encoding).encode_ordinary(text))


def count_text_tokens(text: str, encoding: str = O200K) -> int:
    """Tokens of a plain string (special-token text is counted as ordinary text, as the API does)."""
    return len(_text_ids(encoding, text))


def image_tokens(detail: str = "low", width_px: int | None = None, height_px: int | None = None) -> int:
    """OpenAI's image rule: low detail 85; high detail 85 + 170 per 512-px tile after scaling."""
    if detail == "low":
        return LOW_DETAIL_IMAGE_TOKENS
    if width_px is None or height_px is None:
        raise ValueError(f"an image of detail {detail!r} needs its size to be counted")
    # Fit within 2048 x 2048, then scale the shortest side to 768.
    scale = min(1.0, 2048 / max(width_px, height_px))
    w, h = width_px * scale, height_px * scale
    scale = min(1.0, 768 / min(w, h))
    w, h = w * scale, h * scale
    tiles = math.ceil(w / 512) * math.ceil(h / 512)
    return LOW_DETAIL_IMAGE_TOKENS + HIGH_DETAIL_TILE_TOKENS * tiles


def _image_ids(part: Mapping[str, Any], per_image: int) -> tuple[int, ...]:
    image = part.get("image_url")
    url = image.get("url", "") if isinstance(image, Mapping) else str(image or "")
    detail = image.get("detail", "auto") if isinstance(image, Mapping) else "auto"
    return _image_ids_for(str(url), str(detail), per_image)


@lru_cache(maxsize=4096)
def _image_ids_for(url: str, detail: str, per_image: int) -> tuple[int, ...]:
    # The agent always sends detail low; an image of unknown size at another detail is counted
    # as low too rather than guessed at.
    count = per_image
    seed = int.from_bytes(hashlib.blake2b(url.encode(), digest_size=6).digest(), "big")
    # Equal images give equal stand-in ids, so a repeated image extends a shared prefix.
    return tuple(-(1_000 + seed + i) for i in range(count))


def _content_ids(content: Any, encoding: str, per_image: int) -> list[int]:
    if content is None:
        return []
    if isinstance(content, str):
        return list(_text_ids(encoding, content))
    ids: list[int] = []
    for part in content if isinstance(content, (list, tuple)) else [content]:
        if not isinstance(part, Mapping):
            ids.extend(_text_ids(encoding, str(part)))
        elif part.get("type", "text") == "text":
            ids.extend(_text_ids(encoding, str(part.get("text", ""))))
        elif part.get("type") == "image_url":
            ids.extend(_image_ids(part, per_image))
    return ids


def request_token_ids(
    messages: Sequence[Mapping[str, Any]], encoding: str = O200K, tokens_per_image: int = LOW_DETAIL_IMAGE_TOKENS
) -> list[int]:
    """The request as the model reads it: framing, role, name and content of each message, then the reply priming.

    `tokens_per_image` is what one low-detail image costs on the model (`Tokenizer.image_tokens`).
    """
    ids: list[int] = []
    for message in messages:
        ids.append(_START)
        ids.extend(_text_ids(encoding, str(message.get("role", ""))))
        if message.get("name"):
            ids.append(_NAME)
            ids.extend(_text_ids(encoding, str(message["name"])))
        ids.append(_MESSAGE)
        ids.extend(_content_ids(message.get("content"), encoding, tokens_per_image))
        ids.append(_END)
    # "Every reply is primed with <|start|>assistant<|message|>": 3 tokens.
    ids.extend((_START, _REPLY, _MESSAGE)[:REPLY_PRIMING_TOKENS])
    return ids


def count_request_tokens(
    messages: Sequence[Mapping[str, Any]], encoding: str = O200K, tokens_per_image: int = LOW_DETAIL_IMAGE_TOKENS
) -> int:
    """Billed prompt tokens of a Chat Completions request's messages."""
    return len(request_token_ids(messages, encoding, tokens_per_image))


def shared_prefix_tokens(a: Sequence[int], b: Sequence[int]) -> int:
    """Length of the common prefix of two token sequences."""
    n = min(len(a), len(b))
    i = 0
    # Compare in chunks first: prompts share thousands of tokens and slices compare in C.
    step = 256
    while i + step <= n and a[i : i + step] == b[i : i + step]:
        i += step
    while i < n and a[i] == b[i]:
        i += 1
    return i


def cached_tokens_for_prefix(prefix_tokens: int) -> int:
    """Tokens a provider's prompt cache serves for a reused prefix: 0 below 1024, else whole 128-token blocks."""
    if prefix_tokens < CACHE_MIN_TOKENS:
        return 0
    return prefix_tokens - (prefix_tokens - CACHE_MIN_TOKENS) % CACHE_BLOCK_TOKENS
