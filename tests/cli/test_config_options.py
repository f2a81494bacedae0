"""The run flags come from the config fields: `run --help` and `sweep --help` show each once, with the field's default."""

from __future__ import annotations

import inspect
import re
from dataclasses import Field
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.cli.config_options import command_line_default, flag_fields, options_of, takes_options
from mapgpt_cli.config import PANELS, AgentConfig, ClientConfig, RunConfig
from mapgpt_cli.llm.client import ChatClient

PARTS = (RunConfig, AgentConfig, ClientConfig)
SWEEP_SKIPS = {"batch", "batch_poll_s"}  # per run: the Batch API


def _flag_fields() -> list[Field[Any]]:
    return [f for part in PARTS for f in flag_fields(part)]


def _help(*command: str) -> str:
    # Wide enough that no option's help wraps its default away from it in a way joining cannot undo.
    result = CliRunner().invoke(app, [*command, "--help"], env={"COLUMNS": "250", "TERMINAL_WIDTH": "250"})
    assert result.exit_code == 0, result.output
    return result.output


def _blocks(text: str) -> dict[str, list[str]]:
    """Each flag of an option line -> the help of each such line (joined with the lines it wraps onto)."""
    blocks: dict[str, list[str]] = {}
    last: str | None = None
    for line in text.splitlines():
        if line.startswith(("╭", "╰")):
            last = None
            continue
        # An option's flag stands at the panel's left edge; wrapped help lines are indented past it.
        match = re.match(r"│ {1,4}(?:\* +)?(--[a-z0-9-]+)", line)
        inner = line.strip().strip("│").strip()
        if match:
            last = match.group(1)
            blocks.setdefault(last, []).append(inner)
        elif last is not None and inner:
            blocks[last][-1] += " " + inner
    return blocks


@pytest.mark.parametrize("command", [("run",), ("sweep",)])
def test_the_help_lists_every_config_flag_once_with_its_fields_default(command: tuple[str, ...]) -> None:
    blocks = _blocks(_help(*command))
    for f in _flag_fields():
        flag = f.metadata["flag"]
        if command == ("sweep",) and f.name in SWEEP_SKIPS:
            assert flag not in blocks, flag
            continue
        assert len(blocks.get(flag, [])) == 1, f"{flag} in `mapgpt {' '.join(command)} --help`: {blocks.get(flag)}"
        text = re.sub(r"\s+", " ", blocks[flag][0])
        shown = re.findall(r"\[default: ([^\]]*)\]", text)
        default = command_line_default(f)
        # Typer shows no default for None and False (releases before 0.16 print them as they are).
        allowed = [[], [str(default)]] if default is None or default is False else [[str(default)]]
        assert shown in allowed, (flag, text)


def test_every_generated_flag_has_help_and_a_known_panel() -> None:
    for f in _flag_fields():
        assert f.metadata["help"].strip(), f"{f.name} needs help= in config.py"
        assert f.metadata["panel"] in PANELS, f"{f.name} needs a panel= from config.PANELS"


def test_the_generated_defaults_build_the_default_config() -> None:
    # The option defaults are the fields' own; through from_flags they give back RunConfig().
    defaults = {o.name: o.info.default for o in options_of(*PARTS)}
    assert RunConfig.from_flags(defaults) == RunConfig()
    assert RunConfig.from_flags({}) == RunConfig()


def test_the_chat_clients_library_defaults_are_the_client_configs() -> None:
    parameters = inspect.signature(ChatClient).parameters
    config = ClientConfig()
    for name in ("timeout_s", "connect_timeout_s", "max_attempts", "max_retry_time_s", "cache_mode", "system_message"):
        assert parameters[name].default == getattr(config, name), name


def test_options_stand_where_their_parameter_stood_and_arrive_as_one_dict() -> None:
    seen: list[dict[str, Any]] = []
    demo = typer.Typer()

    @demo.command()
    @takes_options(options_of(ClientConfig), "client")
    def show(name: str = typer.Option("x", "--name"), *, client: dict[str, Any], quiet: bool = False) -> None:
        seen.append({"name": name, **client})

    names = list(inspect.signature(show).parameters)
    assert names[0] == "name" and names[-1] == "quiet" and names[1:-1] == [f.name for f in flag_fields(ClientConfig)]
    result = CliRunner().invoke(demo, ["--rpm", "30", "--cache", "off"])
    assert result.exit_code == 0, result.output
    assert seen[0]["rpm"] == 30 and seen[0]["cache_mode"] == "off" and seen[0]["timeout_s"] == 600.0
