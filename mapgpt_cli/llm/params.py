"""Request parameters a server may refuse, and the rung each steps down to: one ladder per parameter.

Servers differ in what they take: llama.cpp's Python server refuses `json_schema` (with a 500),
OpenAI's reasoning models refuse `max_tokens` and `temperature: 0`, a text-only server refuses
images. The client reads a refusal's error body (`param`, else the words of its message), steps
that parameter down one rung for the rest of the run and sends the request again; a refusal with
no rung left (or of the run's kind of input) is a `Refusal` that ends the run in one line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

from mapgpt_cli.llm.types import RESPONSE_FORMATS, ChatRequest

# The parameters the client may adapt, in the order a refusal's message is searched for them.
RESPONSE_FORMAT = "response_format"
MAX_TOKENS = "max_tokens"
MAX_COMPLETION_TOKENS = "max_completion_tokens"
TEMPERATURE = "temperature"
REASONING_EFFORT = "reasoning_effort"
IMAGES = "images"  # not a parameter: the run's kind of input
_NAMED = (RESPONSE_FORMAT, MAX_COMPLETION_TOKENS, MAX_TOKENS, REASONING_EFFORT, TEMPERATURE)

# How servers say they cannot read images (llama.cpp's llama-server without its mmproj, vLLM with
# a text-only model, OpenAI with a model without vision, Ollama).
_IMAGE_REFUSALS = re.compile(
    r"image input is not supported|mmproj|not a multimodal model|image_url is only supported"
    r"|does not support (image|vision|multimodal)|(images?|vision|multimodal)( input)? (is |are )?not supported"
    r"|invalid content type.*image",
    re.IGNORECASE,
)
_RESPONSE_FORMAT_WORDS = ("response_format", "json_schema", "json_object", "response format")
# A refusal of a parameter as such, not of one value that another value would mend ("must be at most 2").
_UNSUPPORTED = re.compile(
    r"unsupported|not supported|does not support|only the default|not allowed|not permitted|unrecognized"
    r"|unknown (field|parameter|argument)|extra (fields|inputs)|use '?max_completion_tokens",
    re.IGNORECASE,
)


def has_images(messages: Any) -> bool:
    """Whether any message carries an image part."""
    for message in messages:
        content = message.get("content") if isinstance(message, dict) else None
        if isinstance(content, list | tuple) and any(
            isinstance(part, dict) and part.get("type") == "image_url" for part in content
        ):
            return True
    return False


def refused_parameter(message: str | None, param: str | None, body: dict[str, Any]) -> str | None:
    """Which of the request's parameters (or IMAGES) an error body refuses; None when it names none we sent."""
    text = message or ""
    if has_images(body.get("messages", ())) and _IMAGE_REFUSALS.search(text):
        return IMAGES
    sent = [name for name in _NAMED if name in body]
    lowered = text.lower()
    named = param.split(".")[0] if param else None  # "response_format.type"
    if named not in sent:
        named = None
    if named is None and RESPONSE_FORMAT in sent and any(word in lowered for word in _RESPONSE_FORMAT_WORDS):
        named = RESPONSE_FORMAT
    # Quoted or bare, as a whole word: "Unsupported parameter: 'max_tokens' ..."
    for name in sent if named is None else ():
        if name != RESPONSE_FORMAT and re.search(rf"(?<![a-z_]){name}(?![a-z_])", lowered):
            named = name
            break
    if named is None or (named != RESPONSE_FORMAT and not _UNSUPPORTED.search(text)):
        return None
    return named


@dataclass(frozen=True)
class Adaptation:
    """One step down a ladder: which parameter, from what, to what; `new` False when another request took it first."""

    parameter: str
    before: str
    after: str
    new: bool = True

    def describe(self) -> str:
        return f"{self.parameter}: {self.before} -> {self.after}"


@dataclass
class RequestShape:
    """How this run's requests are sent: the rung each adaptable parameter stands on.

    Start values come from the model table (a model known to predate structured outputs starts at
    json_object, a reasoning model at max_completion_tokens without temperature); refusals move
    them down, never back, and each step is taken once however many requests meet the refusal.
    """

    format_floor: int = 0  # index into RESPONSE_FORMATS of the most structured level that works
    token_field: str = MAX_TOKENS  # or MAX_COMPLETION_TOKENS
    send_temperature: bool = True
    adaptations: list[Adaptation] = field(default_factory=list)
    _refused_token_fields: set[str] = field(default_factory=set)

    @classmethod
    def starting_at(cls, response_format: str = "json_schema", *, reasoning_model: bool = False) -> RequestShape:
        """The shape a model starts with: its first response format, and a reasoning model's parameters."""
        return cls(
            format_floor=RESPONSE_FORMATS.index(response_format),
            token_field=MAX_COMPLETION_TOKENS if reasoning_model else MAX_TOKENS,
            send_temperature=not reasoning_model,
        )

    @property
    def response_format(self) -> str:
        return RESPONSE_FORMATS[self.format_floor]

    @property
    def greedy(self) -> bool:
        """False once temperature is left out: the server samples at its default."""
        return self.send_temperature

    def level_for(self, request: ChatRequest) -> str:
        """The response format this request is sent with now."""
        return RESPONSE_FORMATS[max(RESPONSE_FORMATS.index(request.response_format), self.format_floor)]

    def step_down(self, parameter: str, sent: dict[str, Any], level_sent: str) -> Adaptation | None:
        """Answer a refusal of `parameter` in the body `sent`; None when no rung is left (the refusal is final).

        A request sent before another one stepped down finds the rung already moved: the answer is
        then that step again, marked not new, and the request is simply sent once more.
        """
        if parameter == RESPONSE_FORMAT:
            index = RESPONSE_FORMATS.index(level_sent)
            if index + 1 >= len(RESPONSE_FORMATS):
                return None
            new = self.format_floor <= index
            self.format_floor = max(self.format_floor, index + 1)
            return self._step(Adaptation(parameter, level_sent, self.response_format, new))
        if parameter in (MAX_TOKENS, MAX_COMPLETION_TOKENS):
            self._refused_token_fields.add(parameter)
            other = MAX_COMPLETION_TOKENS if parameter == MAX_TOKENS else MAX_TOKENS
            if other in self._refused_token_fields:
                return None
            new = self.token_field == parameter
            self.token_field = other
            return self._step(Adaptation("token limit", parameter, other, new))
        if parameter == TEMPERATURE and TEMPERATURE in sent:
            new = self.send_temperature
            self.send_temperature = False
            return self._step(Adaptation(TEMPERATURE, f"{sent[TEMPERATURE]:g}", "omitted (not greedy)", new))
        return None

    def _step(self, adaptation: Adaptation) -> Adaptation:
        if adaptation.new:
            self.adaptations.append(adaptation)
        return adaptation

    def body(self, request: ChatRequest, level: str) -> dict[str, Any]:
        """The Chat Completions JSON body of `request` at response format `level`, on this shape's rungs."""
        body: dict[str, Any] = {"model": request.model, "messages": list(request.messages)}
        if self.send_temperature:
            # 0, not 0.0: the bytes the OpenAI SDK (and so the official MapGPT code) sends.
            temperature = request.temperature
            body[TEMPERATURE] = int(temperature) if float(temperature).is_integer() else temperature
        if request.max_tokens is not None:
            body[self.token_field] = request.max_tokens
        if request.reasoning_effort is not None:
            body[REASONING_EFFORT] = request.reasoning_effort
        response_format = response_format_body(request, level)
        if response_format is not None:
            body[RESPONSE_FORMAT] = response_format
        return body

    def to_json(self) -> dict[str, Any]:
        """Where each ladder ended, for the manifest and summary: only what differs from the usual request."""
        out: dict[str, Any] = {}
        if self.format_floor:
            out[RESPONSE_FORMAT] = self.response_format
        if self.token_field != MAX_TOKENS:
            out["token_limit_field"] = self.token_field
        if not self.send_temperature:
            out[TEMPERATURE] = "omitted"
        if self.adaptations:
            out["adapted"] = [a.describe() for a in self.adaptations]
        return out


def response_format_body(request: ChatRequest, level: str) -> dict[str, Any] | None:
    """The `response_format` object of a request at `level` (None at text: the field is left out)."""
    if level == "text":
        return None
    if level == "json_object":
        return {"type": "json_object"}
    schema = request.json_schema or {}
    wrapped = schema if "schema" in schema and "name" in schema else {"name": "reply", "schema": schema}
    return {"type": "json_schema", "json_schema": wrapped}


def refusal_hint(parameter: str, *, model: str) -> str:
    """What the user can do about a refusal that no rung answers."""
    if parameter == IMAGES:
        return (
            f"the model server does not take image input for {model}: run with `--observations text` "
            "(and --captions), or serve a vision model (llama.cpp needs its --mmproj file)"
        )
    if parameter == REASONING_EFFORT:
        return f"{model} does not take reasoning_effort: drop --reasoning-effort (it is for reasoning models)"
    if parameter == MAX_COMPLETION_TOKENS:
        return f"the server refuses both max_tokens and max_completion_tokens for {model}"
    return f"the server refuses {parameter} for {model} and mapgpt has no other way to send it"
