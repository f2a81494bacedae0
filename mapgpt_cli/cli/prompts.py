"""`mapgpt prompts`: import the official prompts as a template, show what a run sends, compare templates."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import typer

from mapgpt_cli.cli.options import DataDirOption, DatasetOption, SplitOption
from mapgpt_cli.config import RunConfig

prompts_app = typer.Typer(
    help="Prompt templates: import the official MapGPT or NavGPT wording, show a run's first prompt, compare two templates.",
    no_args_is_help=True,
)


def _import_mapgpt(checkout: Path, out: Path) -> tuple[dict[str, Any], Path, str, str]:
    from mapgpt_cli.agent.mapgpt_import import import_official, manager_path
    from mapgpt_cli.agent.prompt_template import template_from_data

    data = import_official(checkout)
    template_from_data(data, str(out))  # what is written must read back
    what = "the official wording for R2R, images, topological map, adaptive planning"
    return data, manager_path(checkout), "docs/prompts.md describes the schema", what


def _import_navgpt(checkout: Path, out: Path) -> tuple[dict[str, Any], Path, str, str]:
    from mapgpt_cli.agent.navgpt.prompt_import import import_official, prompt_path
    from mapgpt_cli.agent.navgpt.template import template_from_data

    data, kept = import_official(checkout)
    template_from_data(data, str(out))  # what is written must read back
    what = "the official NavGPT wording; mapgpt's own for " + ", ".join(kept)
    return data, prompt_path(checkout), "docs/agents.md (NavGPT) describes the fields", what


# Whose official code `import-official --agent` reads: MapGPT's prompt manager or NavGPT's nav_src.
IMPORTERS = {"mapgpt": _import_mapgpt, "navgpt": _import_navgpt}


@prompts_app.command("import-official")
def import_official_command(
    checkout: Path = typer.Argument(
        ...,
        metavar="PATH",
        help="Your checkout of the official code: chen-judge/MapGPT (holds GPT/) or GengzeZhou/NavGPT.",
    ),
    out: Path = typer.Option(..., "--out", help="Template file to write (TOML)."),
    agent: str = typer.Option("mapgpt", "--agent", help="Whose prompts: mapgpt or navgpt (holds nav_src/)."),
) -> None:
    """Write a prompt template that reproduces the official code's prompts (read with ast, never run)."""
    from mapgpt_cli.agent.prompt_toml import dumps
    from mapgpt_cli.errors import ConfigError

    importer = IMPORTERS.get(agent)
    if importer is None:
        raise ConfigError(f"--agent must be one of {', '.join(IMPORTERS)}, not {agent!r}")
    data, source, schema, what = importer(checkout, out)
    digest = hashlib.sha256(source.read_bytes()).hexdigest()
    comment = (
        f"Prompt template imported by `mapgpt prompts import-official` from\n{source.resolve()} (sha256 {digest}).\n"
        f"Use it with `mapgpt run --prompts FILE`; {schema}."
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(dumps(data, comment), encoding="utf-8")
    typer.echo(f"wrote {out} ({what})")


@prompts_app.command("show")
def show_command(
    prompts_file: Path | None = typer.Option(None, "--prompts", help="Prompt template (default: the built-in one)."),
    llm: str = typer.Option("gpt-4o", "--llm", help="Model whose defaults apply (gpt-4v, gpt-4o, openai:<model>...)."),
    agent: str | None = typer.Option(None, "--agent", metavar="NAME", help="The agent (default mapgpt)."),
    agent_options: list[str] | None = typer.Option(
        None, "--agent-option", metavar="KEY=VALUE", help="One of the agent's options (repeatable)."
    ),
    dataset: str = DatasetOption,
    split: str = SplitOption,
    episode_ids: str | None = typer.Option(None, "--episodes", help="Instruction id to show (default: the first)."),
    data_dir: Path | None = DataDirOption,
    observations: str | None = typer.Option(None, "--observations", help="images or text; default from --llm."),
    output: str | None = typer.Option(None, "--output", help="Reply format: text or json; default from --llm."),
    map_mode: str = typer.Option("topological", "--map", help="none, coordinate or topological."),
    planning: str = typer.Option("adaptive", "--planning", help="none, action or adaptive."),
    stop_after: int = typer.Option(3, "--stop-after", help="Offer the stop option only from this step on."),
    max_tokens: int = typer.Option(1000, "--max-tokens", help="Completion token limit per call."),
    images_dir: Path | None = typer.Option(None, "--images", help="Images folder (default: name the files only)."),
    captions_file: Path | None = typer.Option(None, "--captions", help="Scene captions JSON for text observations."),
    image_limit: int | None = typer.Option(None, "--image-limit", help="Most images per request."),
    image_overflow: str = typer.Option("describe", "--image-overflow", help="describe or stop."),
    objects: str | None = typer.Option(None, "--objects", help="captions, annotations or none."),
) -> None:
    """Print the system message and the step-0 user message a run with these flags would send."""
    from mapgpt_cli.runs.prompt_preview import preview_prompt

    flags: dict[str, Any] = {k: v for k, v in locals().items() if k != "preview_prompt"}  # named after fields
    config = RunConfig.from_flags(flags)
    preview = preview_prompt(config)
    request = preview.request
    typer.echo(f"# {preview.episode.instr_id} ({preview.episode.scan}), model {request.model}, step 0")
    if preview.requests_before:
        typer.echo(f"# after {preview.requests_before} earlier request(s) of the same step (summaries, plan)")
    for message in request.messages:  # MapGPT: system, then user; NavGPT: one user message
        typer.echo(f"## {message['role']}")
        content = message["content"]
        parts: list[dict[str, Any]] = [{"type": "text", "text": content}] if isinstance(content, str) else list(content)
        for part in parts:
            if part["type"] == "text":
                typer.echo(part["text"])
            else:
                url = part["image_url"]["url"]
                named = Path(url.removeprefix("dry-run:"))
                shown = url[:40] + "..." if preview.images_read else f"--images/{named.relative_to(preview.image_root)}"
                typer.echo(f"[image, detail {part['image_url']['detail']}: {shown}]")
    # What the run's first request sends: a snapshot older than structured outputs starts at json_object.
    sent = ", ".join(
        f"{name} {value:g}" if isinstance(value, float) else f"{name} {value}"
        for name, value in preview.parameters_sent.items()
    )
    typer.echo(f"## {sent + ', ' if sent else ''}response_format {preview.response_format_sent}")


@prompts_app.command("diff")
def diff_command(
    a: Path = typer.Argument(..., metavar="A", help="A prompt template ('builtin': mapgpt's own)."),
    b: Path = typer.Argument(..., metavar="B", help="Another prompt template ('builtin': mapgpt's own)."),
) -> None:
    """Show every part two templates word differently (each laid over the built-in template first)."""
    from mapgpt_cli.agent.prompt_template import load_template
    from mapgpt_cli.agent.prompt_toml import template_diff

    def data(path: Path) -> Any:
        return load_template(None if str(path) == "builtin" else path).data

    changes = template_diff(data(a), data(b))
    if not changes:
        typer.echo(f"{a} and {b} word every prompt the same")
        return
    for path, left, right in changes:
        typer.echo(f"{path}:")
        typer.echo(f"  - {_shown(left)}")
        typer.echo(f"  + {_shown(right)}")
    typer.echo(f"{len(changes)} parts differ")


def _shown(value: Any) -> str:
    return "(none)" if value is None else repr(value)


def register(app: typer.Typer) -> None:
    app.add_typer(prompts_app, name="prompts")
