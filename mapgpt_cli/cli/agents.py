"""`mapgpt agents` (the installed agents) and `mapgpt agents show NAME` (one agent's options)."""

from __future__ import annotations

from dataclasses import fields as dataclass_fields

import typer
from rich import box
from rich.console import Console
from rich.table import Table

from mapgpt_cli.agent.registry import agent_spec, installed_agents
from mapgpt_cli.agent_options import option_fields
from mapgpt_cli.config import AgentConfig

agents_app = typer.Typer(
    help="The agents `mapgpt run --agent` takes: built-in and installed plug-ins (entry points mapgpt.agents).",
    invoke_without_command=True,
)


def _console() -> Console:
    console = Console(highlight=False)
    return console if console.is_terminal else Console(highlight=False, width=160)


@agents_app.callback()
def agents_command(ctx: typer.Context) -> None:
    """List the installed agents: name, package, version, what each needs, one line on it."""
    if ctx.invoked_subcommand is not None:
        return
    agents, warnings = installed_agents()
    for warning in warnings:  # a broken plug-in is named, the others are still listed
        typer.secho(warning, err=True, fg="yellow")
    table = Table(box=box.SIMPLE_HEAD, title_justify="left")
    for column in ("agent", "package", "version", "needs", "what it does"):
        table.add_column(column, overflow="fold", no_wrap=column in ("agent", "package"))
    for agent in agents:
        spec = agent.spec
        table.add_row(spec.name, agent.package, agent.version, spec.needs(), spec.description)
    _console().print(table)


@agents_app.command("show")
def show_command(name: str = typer.Argument(..., metavar="NAME", help="An agent `mapgpt agents` lists.")) -> None:
    """One agent's options (`--agent-option KEY=VALUE`): name, type, default, help."""
    spec = agent_spec(name)
    console = _console()
    console.print(f"{spec.name}: {spec.description}", markup=False)
    console.print(f"needs: {spec.needs()}", markup=False)
    if spec.run_flags:
        flag_of = {f.name: str(f.metadata.get("flag", f.name)) for f in dataclass_fields(AgentConfig)}
        flags = ", ".join(flag_of.get(name, name) for name in spec.run_flags)
        console.print(f"reads the run flags: {flags}", markup=False, soft_wrap=True)
    fields = option_fields(spec.options)
    if not fields:
        console.print("options: none", markup=False)
        return
    table = Table(box=box.SIMPLE_HEAD, title="options (--agent-option KEY=VALUE)", title_justify="left")
    for column in ("option", "type", "default", "help"):
        table.add_column(column, overflow="fold", no_wrap=column != "help")
    for f in fields:
        table.add_row(f.name, f.type, repr(f.default), f.help)
    console.print(table)


def register(app: typer.Typer) -> None:
    app.add_typer(agents_app, name="agents")
