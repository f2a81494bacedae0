"""The prompt-token check: a dropped system message or a truncated prompt is named; a whole one passes."""

from __future__ import annotations

from mapgpt_cli.llm.messages import fold_system_messages
from mapgpt_cli.llm.prompt_check import dropped_prompt, text_tokens

SYSTEM = {"role": "system", "content": "You navigate a house by choosing one of the lettered options. " * 20}
USER = {"role": "user", "content": "Instruction: walk past the sofa and stop at the stairs. Options: A. stop " * 4}
BODY = {"model": "m", "messages": [SYSTEM, USER]}


def test_a_server_that_read_the_whole_prompt_passes_even_with_another_tokenizer() -> None:
    own = text_tokens(BODY["messages"])
    assert dropped_prompt(BODY, own) is None
    assert dropped_prompt(BODY, int(own * 0.6)) is None  # a tokenizer 40 % leaner still passes


def test_a_missing_system_message_is_named_with_its_fix() -> None:
    reported = text_tokens([USER])  # what a server that never read the system message counts
    reason = dropped_prompt(BODY, reported)
    assert reason is not None and "dropped the system message" in reason and "--system-message as-user" in reason


def test_a_truncated_prompt_without_a_system_message_names_the_context_size() -> None:
    body = {"messages": fold_system_messages((SYSTEM, USER))}
    reason = dropped_prompt(body, 40)
    assert reason is not None and "system message" not in reason and "--n_ctx" in reason


def test_short_requests_are_not_judged() -> None:
    assert (
        dropped_prompt({"messages": [{"role": "system", "content": "Be brief."}, {"role": "user", "content": "Hi"}]}, 1)
        is None
    )


def test_folding_puts_the_system_text_before_the_first_user_message_text_or_parts() -> None:
    image = {"type": "image_url", "image_url": {"url": "data:image/jpeg;base64,AA", "detail": "low"}}
    assistant = {"role": "assistant", "content": "ok"}
    folded = fold_system_messages((SYSTEM, USER, assistant, {"role": "user", "content": "next"}))
    assert [m["role"] for m in folded] == ["user", "assistant", "user"]
    assert folded[0]["content"] == SYSTEM["content"] + "\n\n" + USER["content"]
    assert folded[2]["content"] == "next"
    parts = fold_system_messages((SYSTEM, {"role": "user", "content": [image]}))[0]["content"]
    assert parts == [{"type": "text", "text": SYSTEM["content"] + "\n\n"}, image]
    messages = (USER,)
    assert fold_system_messages(messages) is messages
