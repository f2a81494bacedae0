"""Which parameter a refusal names, and the ladder each parameter steps down (llm/params.py)."""

from __future__ import annotations

from mapgpt_cli.llm import ChatRequest
from mapgpt_cli.llm.params import IMAGES, RequestShape, refused_parameter
from mapgpt_cli.testing.server_profiles import (
    LLAMA_CPP_PYTHON_JSON_SCHEMA_REFUSAL,
    LLAMA_SERVER_IMAGE_REFUSAL,
    OPENAI_MAX_TOKENS_REFUSAL,
    OPENAI_TEMPERATURE_REFUSAL,
)

SCHEMA = {"type": "object", "properties": {"action": {"type": "string"}}}


def _request(**kwargs: object) -> ChatRequest:
    return ChatRequest("m", ({"role": "user", "content": "hi"},), max_tokens=100, **kwargs)  # type: ignore[arg-type]


def test_refusals_are_read_from_param_or_from_the_message() -> None:
    shape = RequestShape()
    body = shape.body(_request(response_format="json_schema", json_schema=SCHEMA), "json_schema")
    assert refused_parameter(OPENAI_MAX_TOKENS_REFUSAL, "max_tokens", body) == "max_tokens"
    assert refused_parameter(OPENAI_TEMPERATURE_REFUSAL.format(value=0), None, body) == "temperature"
    # llama-cpp-python names no param: its validation message names the field.
    assert refused_parameter(LLAMA_CPP_PYTHON_JSON_SCHEMA_REFUSAL, None, body) == "response_format"
    # A value out of range is not a refusal of the parameter: another value would be taken.
    assert refused_parameter("Invalid value for 'temperature': must be at most 2.", "temperature", body) is None
    # Not something this request sent.
    assert refused_parameter(OPENAI_MAX_TOKENS_REFUSAL.replace("max_tokens", "top_p"), "top_p", body) is None
    assert refused_parameter("context_length_exceeded", None, body) is None


def test_image_refusals_count_only_for_requests_with_images() -> None:
    image = {"type": "image_url", "image_url": {"url": "data:image/jpeg;base64,AAAA", "detail": "low"}}
    with_image = {"messages": [{"role": "user", "content": [{"type": "text", "text": "x"}, image]}]}
    assert refused_parameter(LLAMA_SERVER_IMAGE_REFUSAL, None, with_image) == IMAGES
    assert refused_parameter("Invalid content type. image_url is only supported by certain models.", None, with_image)
    assert refused_parameter(LLAMA_SERVER_IMAGE_REFUSAL, None, {"messages": [{"role": "user", "content": "x"}]}) is None


def test_each_ladder_steps_once_and_ends() -> None:
    shape = RequestShape()
    request = _request(response_format="json_schema", json_schema=SCHEMA)
    sent = shape.body(request, "json_schema")
    first = shape.step_down("response_format", sent, "json_schema")
    assert first is not None and first.new and shape.response_format == "json_object"
    # A request sent before the step meets the same refusal: not a second step.
    again = shape.step_down("response_format", sent, "json_schema")
    assert again is not None and not again.new and shape.response_format == "json_object"
    assert shape.step_down("response_format", sent, "json_object") is not None
    assert shape.response_format == "text"
    assert shape.step_down("response_format", sent, "text") is None

    assert shape.step_down("max_tokens", sent, "text") is not None and shape.token_field == "max_completion_tokens"
    assert "max_completion_tokens" in shape.body(request, "text") and "max_tokens" not in shape.body(request, "text")
    # Both names refused: no rung left.
    assert shape.step_down("max_completion_tokens", shape.body(request, "text"), "text") is None

    assert shape.step_down("temperature", sent, "text") is not None and not shape.greedy
    assert "temperature" not in shape.body(request, "text")
    assert shape.step_down("reasoning_effort", sent, "text") is None
    assert shape.to_json() == {
        "response_format": "text",
        "token_limit_field": "max_completion_tokens",
        "temperature": "omitted",
        "adapted": [
            "response_format: json_schema -> json_object",
            "response_format: json_object -> text",
            "token limit: max_tokens -> max_completion_tokens",
            "temperature: 0 -> omitted (not greedy)",
        ],
    }


def test_a_reasoning_model_starts_on_its_rungs() -> None:
    shape = RequestShape.starting_at("json_object", reasoning_model=True)
    body = shape.body(
        _request(response_format="json_schema", json_schema=SCHEMA, reasoning_effort="low"), "json_object"
    )
    assert body["max_completion_tokens"] == 100 and "max_tokens" not in body and "temperature" not in body
    assert body["reasoning_effort"] == "low" and body["response_format"] == {"type": "json_object"}
    assert shape.adaptations == []
