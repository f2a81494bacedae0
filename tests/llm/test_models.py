"""The model table, price overrides and cost arithmetic."""

from __future__ import annotations

import dataclasses
import json
import re

import pytest

from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.llm import ChatResponse
from mapgpt_cli.llm.cost import cost_usd, response_cost_usd
from mapgpt_cli.llm.models import BUILTIN_MODELS, ModelPrice, ModelSpec, load_prices, resolve_model


def test_builtin_aliases():
    gpt4v, gpt4o, gpt4, gpt35 = (resolve_model(a) for a in ("gpt-4v", "gpt-4o", "gpt-4", "gpt-3.5"))
    assert (gpt4v.model, gpt4v.supports_images, gpt4v.output, gpt4v.observations) == (
        "gpt-4-vision-preview",
        True,
        "text",
        "images",
    )
    assert (gpt4o.model, gpt4o.output, gpt4o.image_limit, gpt4o.observations) == (
        "gpt-4o-2024-08-06",
        "json",
        20,
        "images",
    )
    assert (gpt4.model, gpt4.supports_images, gpt4.observations, gpt4.two_stage) == ("gpt-4-0613", False, "text", True)
    assert (gpt35.model, gpt35.observations, gpt35.supports_images) == ("gpt-3.5-turbo-0125", "text", False)
    assert all(spec.price_known and spec.input_per_1m_usd > 0 for spec in BUILTIN_MODELS.values())


def test_custom_openai_models_default_to_text_with_unknown_price():
    spec = resolve_model("openai:qwen2-vl-7b")
    assert spec.model == "qwen2-vl-7b" and spec.alias == "openai:qwen2-vl-7b"
    assert (spec.supports_images, spec.observations, spec.output) == (True, "text", "text")
    assert not spec.price_known and cost_usd(spec, 1000, 1000) == 0.0
    with pytest.raises(ConfigError, match="needs a model name"):
        resolve_model("openai:")


def test_a_providers_model_name_is_pointed_at_openai_prefix_not_at_a_close_alias():
    # gpt-5-mini is close in spelling to gpt-4o-mini but another model (a non-greedy reasoning one).
    for name in ("gpt-4o-mini", "gpt-6", "llama3.1:8b", "Qwen/Qwen2.5-VL-7B-Instruct"):
        with pytest.raises(
            ConfigError, match=rf"unknown --llm '{re.escape(name)}' \(did you mean openai:{re.escape(name)}\?\)"
        ):
            resolve_model(name)
    with pytest.raises(ConfigError, match=r"\(did you mean gpt-4o\?\)"):
        resolve_model("GPT4o")


def test_unknown_alias_lists_the_known_ones():
    with pytest.raises(ConfigError, match=r"unknown --llm 'gpt-6'.*gpt-4o.*openai:<model>"):
        resolve_model("gpt-6")
    with pytest.raises(ConfigError, match=r"unknown --llm 'gtp-4o' \(did you mean gpt-4o\?\); use one of: gpt-4v"):
        resolve_model("gtp-4o")
    agents = ("oracle", "stop", "random", "heuristic")
    with pytest.raises(ConfigError, match=r"'rnadom' \(did you mean random\?\); use one of: oracle, stop, random"):
        resolve_model("rnadom", agents=agents)
    with pytest.raises(ConfigError) as far:
        resolve_model("xyzzy", agents=agents)
    assert "did you mean" not in str(far.value)  # nothing close: no guess
    with pytest.raises(ConfigError, match="uses no model"):  # the agents are the caller's (the registry's)
        resolve_model("heuristic", agents=agents)


def test_price_overrides_by_model_name_or_alias(tmp_path):
    path = tmp_path / "prices.json"
    path.write_text(
        json.dumps(
            {
                "gpt-4o": {"input_per_1m": 5, "output_per_1m": 15},
                "my-local": {"input_per_1m": 0.1, "output_per_1m": 0.2},
                "gpt-3.5": {"input_per_1m": 1, "output_per_1m": 2},
            }
        )
    )
    prices = load_prices(path)
    assert resolve_model("gpt-4o", prices).price == resolve_model("gpt-4o", json.loads(path.read_text())).price
    gpt4o = resolve_model("gpt-4o", prices)
    assert (gpt4o.input_per_1m_usd, gpt4o.output_per_1m_usd) == (5.0, 15.0)
    local = resolve_model("openai:my-local", prices)
    assert local.price_known and local.output_per_1m_usd == 0.2
    assert resolve_model("gpt-3.5", prices).input_per_1m_usd == 1.0
    assert resolve_model("gpt-4", prices) == BUILTIN_MODELS["gpt-4"]


@pytest.mark.parametrize(
    "content",
    [
        '{"gpt-4o": {"input_per_1m": -1, "output_per_1m": 1}}',
        '{"gpt-4o": {"input": 1, "output": 1}}',
        '{"gpt-4o": {"input_per_1m": "cheap", "output_per_1m": 1}}',
        "[1, 2]",
    ],
)
def test_bad_price_files_are_config_errors(tmp_path, content):
    path = tmp_path / "prices.json"
    path.write_text(content)
    with pytest.raises(ConfigError, match="price file"):
        load_prices(path)


def test_missing_or_corrupt_price_file_names_it(tmp_path):
    with pytest.raises(DataError, match="missing"):
        load_prices(tmp_path / "nope.json")
    (tmp_path / "torn.json").write_text('{"gpt-4o": {"input_per_1m": 1')
    with pytest.raises(DataError, match="not valid JSON"):
        load_prices(tmp_path / "torn.json")


def test_cost_arithmetic():
    gpt4o = resolve_model("gpt-4o")
    assert cost_usd(gpt4o, 1_000_000, 1_000_000) == pytest.approx(2.5 + 10.0)
    assert cost_usd(gpt4o, 2000, 500) == pytest.approx((2000 * 2.5 + 500 * 10.0) / 1e6)
    assert cost_usd(gpt4o, None, None) == 0.0
    with pytest.raises(ValueError):
        cost_usd(gpt4o, -1, 0)


def test_cached_prompt_tokens_are_billed_at_the_cached_rate():
    gpt4o = resolve_model("gpt-4o")
    assert gpt4o.cached_input_per_1m_usd == 1.25
    # 3000 prompt tokens of which 2048 cached: 952 at $2.50, 2048 at $1.25, 200 out at $10 (per 1M).
    assert cost_usd(gpt4o, 3000, 200, 2048) == (952 * 2.5 + 2048 * 1.25 + 200 * 10.0) / 1e6
    # Models without a cached rate bill cached tokens at the full input price.
    for alias in ("gpt-4", "gpt-4v", "gpt-3.5"):
        spec = resolve_model(alias)
        assert spec.cached_input_per_1m_usd is None
        assert cost_usd(spec, 3000, 200, 2048) == cost_usd(spec, 3000, 200)
    with pytest.raises(ValueError, match="cannot exceed"):
        cost_usd(gpt4o, 100, 0, 101)


def test_published_prices_for_openai_model_names_and_cached_overrides(tmp_path):
    mini = resolve_model("openai:gpt-4o-mini")
    assert mini.price_known and mini.price == ModelPrice(0.15, 0.6, 0.075)
    assert resolve_model("openai:gpt-4o-2024-05-13").price == ModelPrice(5.0, 15.0, None)
    path = tmp_path / "prices.json"
    path.write_text(
        json.dumps({"scripted-gpt": {"input_per_1m": 2.5, "output_per_1m": 10, "cached_input_per_1m": 1.25}})
    )
    scripted = resolve_model("openai:scripted-gpt", load_prices(path))
    assert scripted.price == ModelPrice(2.5, 10.0, 1.25)
    path.write_text(json.dumps({"gpt-4o": {"input_per_1m": 2.5, "output_per_1m": 10, "cached": 1}}))
    with pytest.raises(ConfigError, match="cached_input_per_1m"):
        load_prices(path)


def test_response_cost_counts_cache_hits_only_on_request():
    spec = resolve_model("gpt-4v")

    def response(cache_hit: bool) -> ChatResponse:
        return ChatResponse(
            text="Action: B",
            prompt_tokens=10_000,
            completion_tokens=100,
            cache_hit=cache_hit,
            latency_s=0.0,
            retries=0,
            response_format_used="text",
            raw={},
        )

    assert response_cost_usd(spec, response(False)) == pytest.approx((10_000 * 10 + 100 * 30) / 1e6)
    assert response_cost_usd(spec, response(True)) == 0.0
    assert response_cost_usd(spec, response(True), count_cache_hits=True) == response_cost_usd(spec, response(False))


def test_model_spec_rejects_inconsistent_entries():
    valid = ModelSpec(
        alias="x",
        model="x",
        supports_images=True,
        output="text",
        observations="images",
        image_limit=None,
        input_per_1m_usd=0,
        output_per_1m_usd=0,
    )
    with pytest.raises(ValueError, match="image observations"):
        dataclasses.replace(valid, supports_images=False)
    with pytest.raises(ValueError, match="output"):
        dataclasses.replace(valid, output="xml")
