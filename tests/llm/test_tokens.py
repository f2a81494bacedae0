"""Offline token counts: the model's BPE, the chat framing, images, and the prompt-cache rule."""

from __future__ import annotations

import pytest

from mapgpt_cli.agent.mapgpt_options import MapGPTOptions
from mapgpt_cli.agent.task_description import task_description
from mapgpt_cli.llm.tokens import (
    CL100K,
    O200K,
    cached_tokens_for_prefix,
    count_request_tokens,
    count_text_tokens,
    image_tokens,
    request_token_ids,
    shared_prefix_tokens,
    tokenizer_for,
)

# The example conversation of OpenAI's cookbook "How to count tokens with tiktoken", whose
# published counts (checked there against the API's usage.prompt_tokens) are 129 prompt tokens
# for gpt-3.5-turbo / gpt-4 (cl100k) and 124 for gpt-4o / gpt-4o-mini (o200k).
COOKBOOK_MESSAGES = [
    {
        "role": "system",
        "content": "You are a helpful, pattern-following assistant that translates corporate jargon into plain English.",
    },
    {"role": "system", "name": "example_user", "content": "New synergies will help drive top-line growth."},
    {"role": "system", "name": "example_assistant", "content": "Things working well together will increase revenue."},
    {
        "role": "system",
        "name": "example_user",
        "content": "Let's circle back when we have more bandwidth to touch base on opportunities for increased leverage.",
    },
    {
        "role": "system",
        "name": "example_assistant",
        "content": "Let's talk later when we're less busy about how to do better.",
    },
    {
        "role": "user",
        "content": "This late pivot means we don't have time to boil the ocean for the client deliverable.",
    },
]


@pytest.mark.parametrize("encoding", [O200K, CL100K])
def test_known_short_strings(encoding: str) -> None:
    assert count_text_tokens("hello world", encoding) == 2
    assert count_text_tokens("tiktoken is great!", encoding) == 6  # the cookbook's example, in both
    assert count_text_tokens("", encoding) == 0


def test_the_cookbook_conversation_matches_the_published_counts() -> None:
    assert count_request_tokens(COOKBOOK_MESSAGES, CL100K) == 129
    assert count_request_tokens(COOKBOOK_MESSAGES, O200K) == 124


def test_a_real_system_message_is_pinned() -> None:
    # Regression values of bpe-openai's two tables on the R2R image-mode task description
    # (2319 characters): about 4.6 characters a token, as OpenAI quotes for English. A change
    # here means the tables or the prompt changed; the cookbook test above anchors the tables.
    text = task_description(MapGPTOptions())
    assert len(text) == 2319
    assert (count_text_tokens(text, O200K), count_text_tokens(text, CL100K)) == (502, 503)


@pytest.mark.parametrize(
    ("model", "encoding", "guessed"),
    [
        ("gpt-4o-2024-08-06", O200K, False),
        ("gpt-4o-mini", O200K, False),
        ("gpt-4-0613", CL100K, False),
        ("gpt-4-vision-preview", CL100K, False),
        ("gpt-3.5-turbo-0125", CL100K, False),
        ("scripted-gpt", O200K, True),
        ("Qwen/Qwen2.5-7B-Instruct", O200K, True),
    ],
)
def test_tokenizer_per_model(model: str, encoding: str, guessed: bool) -> None:
    tokenizer = tokenizer_for(model)
    assert tokenizer.encoding == encoding
    assert (tokenizer.note is not None) == guessed


def test_image_rule_from_openai_vision_pricing() -> None:
    assert image_tokens("low") == 85
    # OpenAI's worked examples: 1024 x 1024 at high detail is 765 tokens, 2048 x 4096 is 1105.
    assert image_tokens("high", 1024, 1024) == 765
    assert image_tokens("high", 2048, 4096) == 1105
    with pytest.raises(ValueError):
        image_tokens("high")


def test_gpt_4o_mini_bills_images_at_its_own_rate() -> None:
    assert tokenizer_for("gpt-4o-mini-2024-07-18").image_tokens == 2833
    assert tokenizer_for("gpt-4o-2024-08-06").image_tokens == tokenizer_for("gpt-4-vision-preview").image_tokens == 85
    image = {"type": "image_url", "image_url": {"url": "data:image/jpeg;base64,AAAA", "detail": "low"}}
    one = [{"role": "user", "content": [image]}]
    assert count_request_tokens(one, O200K, 2833) - count_request_tokens(one, O200K) == 2833 - 85


def test_images_count_85_each_and_equal_images_give_equal_ids() -> None:
    image = {"type": "image_url", "image_url": {"url": "data:image/jpeg;base64,AAAA", "detail": "low"}}
    other = {"type": "image_url", "image_url": {"url": "data:image/jpeg;base64,BBBB", "detail": "low"}}
    text_only = [{"role": "user", "content": [{"type": "text", "text": "Image 1:"}]}]
    with_two = [{"role": "user", "content": [{"type": "text", "text": "Image 1:"}, image, image]}]
    assert count_request_tokens(with_two) == count_request_tokens(text_only) + 2 * 85
    a = request_token_ids([{"role": "user", "content": [image, {"type": "text", "text": "x"}]}])
    b = request_token_ids([{"role": "user", "content": [image, {"type": "text", "text": "y"}]}])
    c = request_token_ids([{"role": "user", "content": [other, {"type": "text", "text": "x"}]}])
    assert shared_prefix_tokens(a, b) > 85 > shared_prefix_tokens(a, c)


def test_a_string_content_counts_like_one_text_part() -> None:
    as_string = [{"role": "user", "content": "Walk past the sofa."}]
    as_parts = [{"role": "user", "content": [{"type": "text", "text": "Walk past the sofa."}]}]
    assert count_request_tokens(as_string) == count_request_tokens(as_parts) == 3 + 1 + 5 + 3


def test_prompt_cache_rule() -> None:
    assert [cached_tokens_for_prefix(n) for n in (0, 1023, 1024, 1151, 1152, 5000)] == [
        0,
        0,
        1024,
        1024,
        1152,
        1024 + 128 * ((5000 - 1024) // 128),
    ]


def test_shared_prefix() -> None:
    long = list(range(3000))
    assert shared_prefix_tokens(long, long) == 3000
    assert shared_prefix_tokens(long, long[:1500] + [-7] + long[1501:]) == 1500
    assert shared_prefix_tokens(long, []) == 0
    assert shared_prefix_tokens([1, 2, 3], [1, 2]) == 2
