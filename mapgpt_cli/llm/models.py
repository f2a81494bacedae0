"""The model table: what each `--llm` alias sends to the server, what it can see, and its price."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from mapgpt_cli.data.jsonio import read_json
from mapgpt_cli.errors import ConfigError, did_you_mean
from mapgpt_cli.llm.types import RESPONSE_FORMATS

OUTPUTS = ("text", "json")
OBSERVATIONS = ("images", "text")
CUSTOM_PREFIX = "openai:"
# The Batch API bills input and output tokens at half the model's list price.
BATCH_DISCOUNT = 0.5


@dataclass(frozen=True)
class ModelPrice:
    """USD per one million tokens; `cached_input_per_1m_usd` None = no cached rate (full input price)."""

    input_per_1m_usd: float
    output_per_1m_usd: float
    cached_input_per_1m_usd: float | None = None


@dataclass(frozen=True)
class ModelSpec:
    """One model alias: the name sent to the server and how the agent should talk to it."""

    alias: str
    model: str  # the `model` field of the Chat Completions request
    supports_images: bool
    output: str  # "text": free-text reply parsed by labels; "json": JSON object reply
    observations: str  # default observation mode: "images" (data URIs) or "text" (descriptions)
    image_limit: int | None  # most images one request may carry; None = no limit
    input_per_1m_usd: float
    output_per_1m_usd: float
    price_known: bool = True  # False for `openai:<model>` without a price override: costs show as 0
    # USD per 1M prompt tokens served from the provider's prompt cache; None = billed at the full rate.
    cached_input_per_1m_usd: float | None = None
    # Text-only models see each view as a description written by a separate captioning stage.
    two_stage: bool = False
    # A reasoning model (gpt-5.x, o-series): sent max_completion_tokens and no temperature from the start.
    reasoning: bool = False
    # The most structured response format to ask for first; older snapshots have no json_schema.
    first_response_format: str = "json_schema"

    def __post_init__(self) -> None:
        if self.output not in OUTPUTS:
            raise ValueError(f"output must be one of {OUTPUTS}, not {self.output!r}")
        if self.observations not in OBSERVATIONS:
            raise ValueError(f"observations must be one of {OBSERVATIONS}, not {self.observations!r}")
        if self.observations == "images" and not self.supports_images:
            raise ValueError(f"{self.alias}: image observations need a model that supports images")
        if self.image_limit is not None and self.image_limit < 1:
            raise ValueError(f"{self.alias}: image_limit must be positive or None")
        if self.first_response_format not in RESPONSE_FORMATS:
            raise ValueError(f"{self.alias}: first_response_format must be one of {RESPONSE_FORMATS}")

    @property
    def price(self) -> ModelPrice:
        return ModelPrice(self.input_per_1m_usd, self.output_per_1m_usd, self.cached_input_per_1m_usd)


# Each alias sends a pinned snapshot, so a run means the same model whenever it is made (the
# manifest records the name sent). gpt-4v keeps the paper's gpt-4-vision-preview, which OpenAI
# has shut down; gpt-4o pins 2024-08-06, the first snapshot with json_schema structured outputs
# (the paper's gpt-4o-2024-05-13 is `openai:gpt-4o-2024-05-13`). List prices in USD per 1M
# tokens as OpenAI publishes them for these snapshots; override with --prices FILE.
# One row a model, in ModelSpec's field order: alias, model sent, supports images, output,
# observations, image limit, USD/1M input, USD/1M output.
# The current models' prices are OpenAI's published standard (short-context) rates as its pricing
# page gave them on 2026-11-05 (gpt-5, gpt-5-mini, gpt-4.1, o3); gpt-5.1's are its launch list
# prices of 2025-11-13, the same as gpt-5's. Reasoning models bill their hidden reasoning tokens
# as output tokens (inside completion_tokens).
# fmt: off
_BUILTIN: tuple[ModelSpec, ...] = (
    ModelSpec("gpt-4v", "gpt-4-vision-preview", True, "text", "images", None, 10.0, 30.0),
    ModelSpec("gpt-4o", "gpt-4o-2024-08-06", True, "json", "images", 20, 2.5, 10.0, cached_input_per_1m_usd=1.25),
    ModelSpec("gpt-4", "gpt-4-0613", False, "text", "text", None, 30.0, 60.0, two_stage=True),
    ModelSpec("gpt-3.5", "gpt-3.5-turbo-0125", False, "text", "text", None, 0.5, 1.5, first_response_format="json_object"),
    ModelSpec("gpt-4.1", "gpt-4.1-2025-04-14", True, "json", "images", None, 2.0, 8.0, cached_input_per_1m_usd=0.5),
    ModelSpec("gpt-5", "gpt-5-2025-08-07", True, "json", "images", None, 1.25, 10.0, cached_input_per_1m_usd=0.125, reasoning=True),
    ModelSpec("gpt-5.1", "gpt-5.1-2025-11-13", True, "json", "images", None, 1.25, 10.0, cached_input_per_1m_usd=0.125, reasoning=True),
    ModelSpec("gpt-5-mini", "gpt-5-mini-2025-08-07", True, "json", "images", None, 0.25, 2.0, cached_input_per_1m_usd=0.025, reasoning=True),
    ModelSpec("o3", "o3-2025-04-16", True, "json", "images", None, 2.0, 8.0, cached_input_per_1m_usd=0.5, reasoning=True),
)
# fmt: on
BUILTIN_MODELS: dict[str, ModelSpec] = {spec.alias: spec for spec in _BUILTIN}

# Published list prices of OpenAI API model names reachable as `openai:<model>` (USD per 1M:
# input, output, cached input or None). Other names have no known price unless --prices gives one.
PUBLISHED_PRICES: dict[str, ModelPrice] = {
    "gpt-4o": ModelPrice(2.5, 10.0, 1.25),
    "gpt-4o-2024-11-20": ModelPrice(2.5, 10.0, 1.25),
    "gpt-4o-2024-08-06": ModelPrice(2.5, 10.0, 1.25),
    "gpt-4o-2024-05-13": ModelPrice(5.0, 15.0, None),
    "gpt-4o-mini": ModelPrice(0.15, 0.6, 0.075),
    "gpt-4o-mini-2024-07-18": ModelPrice(0.15, 0.6, 0.075),
    "gpt-4-turbo": ModelPrice(10.0, 30.0, None),
    "gpt-4-turbo-2024-04-09": ModelPrice(10.0, 30.0, None),
    "gpt-4-vision-preview": ModelPrice(10.0, 30.0, None),
    "gpt-4": ModelPrice(30.0, 60.0, None),
    "gpt-4-0613": ModelPrice(30.0, 60.0, None),
    "gpt-3.5-turbo": ModelPrice(0.5, 1.5, None),
    "gpt-3.5-turbo-0125": ModelPrice(0.5, 1.5, None),
    **{spec.model: spec.price for spec in _BUILTIN if spec.reasoning or spec.alias == "gpt-4.1"},
}
# Snapshots from before structured outputs (json_schema, 2024-08-06): asked for json_object first,
# as the official MapGPT code asks gpt-4o-2024-05-13, instead of paying for a refused request.
PREDATES_STRUCTURED_OUTPUTS = frozenset(
    {"gpt-4o-2024-05-13", "gpt-4-turbo", "gpt-4-turbo-2024-04-09", "gpt-3.5-turbo", "gpt-3.5-turbo-0125"}
)


def known_aliases() -> tuple[str, ...]:
    """The aliases `resolve_model` accepts, plus the `openai:<model>` form."""
    return tuple(BUILTIN_MODELS) + (f"{CUSTOM_PREFIX}<model>",)


_PRICE_FIELDS = ("input_per_1m", "output_per_1m")
_OPTIONAL_PRICE_FIELDS = ("cached_input_per_1m",)


def parse_prices(table: Mapping[str, Any], source: str = "price table") -> dict[str, ModelPrice]:
    """Validate `{model: {"input_per_1m": x, "output_per_1m": y[, "cached_input_per_1m": z]}}`; keys are model names or aliases."""
    if not isinstance(table, Mapping):
        raise ConfigError(f'{source} must be a JSON object {{model: {{"input_per_1m": x, "output_per_1m": y}}}}')
    prices: dict[str, ModelPrice] = {}
    for name, entry in table.items():
        if isinstance(entry, ModelPrice):
            prices[str(name)] = entry
            continue
        if (
            not isinstance(entry, Mapping)
            or not set(_PRICE_FIELDS) <= set(entry)
            or not set(entry) <= set(_PRICE_FIELDS + _OPTIONAL_PRICE_FIELDS)
        ):
            raise ConfigError(
                f'{source}: entry {name!r} must be {{"input_per_1m": x, "output_per_1m": y}}, optionally with '
                '"cached_input_per_1m": z (USD per 1M tokens)'
            )
        values: list[float | None] = []
        for field in _PRICE_FIELDS + _OPTIONAL_PRICE_FIELDS:
            value = entry.get(field)
            if value is None and field in _OPTIONAL_PRICE_FIELDS:
                values.append(None)
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
                raise ConfigError(f"{source}: {name}.{field} must be a non-negative number, not {value!r}")
            values.append(float(value))
        prices[str(name)] = ModelPrice(float(values[0] or 0.0), float(values[1] or 0.0), values[2])
    return prices


def load_prices(path: Path) -> dict[str, ModelPrice]:
    """Read a price override file (JSON); errors name the file."""
    return parse_prices(read_json(Path(path), what="price file"), source=f"price file {path}")


# Names of models that providers and local servers serve: `openai:<name>` reaches any of them.
_PROVIDER_MODEL = re.compile(
    r"(gpt|chatgpt|o\d|claude|gemini|gemma|llama|qwen|mistral|mixtral|phi|deepseek|glm|internvl|llava)[-.:\d]", re.I
)


def _llm_hint(key: str, agents: Sequence[str]) -> str:
    """' (did you mean ...?)' for an unknown --llm: `openai:<key>` for a provider's model, else the closest alias."""
    squeezed = re.sub(r"[^a-z0-9]", "", key.lower())
    alias = next((a for a in BUILTIN_MODELS if re.sub(r"[^a-z0-9]", "", a) == squeezed), None)
    if alias is not None:  # gpt4o, GPT-4o: an alias spelled otherwise
        return f" (did you mean {alias}?)"
    if key in PUBLISHED_PRICES or _PROVIDER_MODEL.match(key) or "/" in key:
        # A close alias (gpt-4o-mini ~ gpt-5-mini) would be another model: the name as typed is what was meant.
        return f" (did you mean {CUSTOM_PREFIX}{key}?)"
    return did_you_mean(key, (*agents, *BUILTIN_MODELS))


def resolve_model(
    name: str, price_overrides: Mapping[str, Any] | None = None, *, agents: Sequence[str] = ()
) -> ModelSpec:
    """Look up a `--llm` value; `price_overrides` (raw JSON or parsed) replaces list prices.

    `agents`: the other `--llm` values the caller accepts (agents without a model), listed and
    suggested beside the model aliases when the name is unknown.
    """
    prices = parse_prices(price_overrides) if price_overrides else {}
    key = name.strip()
    if key in BUILTIN_MODELS:
        spec = BUILTIN_MODELS[key]
    elif key.startswith(CUSTOM_PREFIX):
        model = key[len(CUSTOM_PREFIX) :].strip()
        if not model:
            raise ConfigError("--llm openai: needs a model name after the colon, e.g. openai:gpt-4o-mini")
        # An unknown model may or may not see images: default to text, which always works, and
        # let --observations images ask for images (a vision model behind vLLM or Ollama).
        published = PUBLISHED_PRICES.get(model)
        spec = ModelSpec(
            alias=key,
            model=model,
            supports_images=True,
            output="text",
            observations="text",
            image_limit=None,
            input_per_1m_usd=published.input_per_1m_usd if published else 0.0,
            output_per_1m_usd=published.output_per_1m_usd if published else 0.0,
            price_known=published is not None,
            cached_input_per_1m_usd=published.cached_input_per_1m_usd if published else None,
            first_response_format="json_object" if model in PREDATES_STRUCTURED_OUTPUTS else "json_schema",
        )
    elif key in agents:
        raise ConfigError(f"{key} is an agent that uses no model, not a model alias; choose it with --agent {key}")
    else:
        choices = (*agents, *known_aliases())
        raise ConfigError(f"unknown --llm {name!r}{_llm_hint(key, agents)}; use one of: {', '.join(choices)}")
    override = prices.get(spec.model) or prices.get(spec.alias)
    if override is not None:
        spec = replace(
            spec,
            input_per_1m_usd=override.input_per_1m_usd,
            output_per_1m_usd=override.output_per_1m_usd,
            cached_input_per_1m_usd=override.cached_input_per_1m_usd,
            price_known=True,
        )
    return spec


def batch_priced(spec: ModelSpec, discount: float = BATCH_DISCOUNT) -> ModelSpec:
    """The same model priced at the Batch API rate (`discount` times its input and output prices)."""
    return replace(
        spec, input_per_1m_usd=spec.input_per_1m_usd * discount, output_per_1m_usd=spec.output_per_1m_usd * discount
    )
