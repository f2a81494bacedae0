"""The shared client flags: `mapgpt run` and `mapgpt views caption` declare the same ones, with ClientConfig's defaults."""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import typer
from typer.main import get_command
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.cli.options import CLIENT_FLAGS, client_options
from mapgpt_cli.config import CacheMode, ClientConfig


def _options(command: Any) -> dict[str, Any]:
    return {p.name: p for p in command.params if p.name in CLIENT_FLAGS}


def test_run_and_caption_take_the_same_client_flags_with_the_configs_defaults() -> None:
    root: Any = get_command(app)
    run, caption = _options(root.commands["run"]), _options(root.commands["views"].commands["caption"])
    assert set(run) == set(caption) == set(CLIENT_FLAGS) == {f.name for f in fields(ClientConfig)} - {"refresh_cache"}
    for name in CLIENT_FLAGS:
        assert run[name].opts == caption[name].opts
        assert ClientConfig(**({name: run[name].default} if run[name].default is not None else {})) == ClientConfig()


def test_a_decorated_command_receives_one_client_config() -> None:
    seen: list[ClientConfig] = []
    demo = typer.Typer()

    @demo.command()
    @client_options
    def show(client: ClientConfig, name: str = typer.Option("x", "--name"), quiet: bool = False) -> None:
        seen.append(client)

    result = CliRunner().invoke(demo, ["--cache", "off", "--rpm", "30", "--name", "y"])
    assert result.exit_code == 0, result.output
    assert seen == [ClientConfig(cache_mode=CacheMode.OFF, rpm=30)]
    bad = CliRunner().invoke(demo, ["--timeout", "0"])
    assert bad.exit_code != 0 and "--timeout must be a positive number of seconds" in str(bad.exception)
