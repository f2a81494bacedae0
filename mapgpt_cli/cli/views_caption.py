"""`mapgpt views caption`: a scene and the objects in view for every view image, from a vision model."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from mapgpt_cli.cli.options import CLIENT_FLAGS, DataDirOption, QuietOption, client_options
from mapgpt_cli.cli.progress import counting_bar
from mapgpt_cli.config import ClientConfig
from mapgpt_cli.views.caption import CaptionProgress
from mapgpt_cli.views.caption_run import CaptionOptions, CaptionPlan, plan_captions, run_captions


def summary_line(p: CaptionProgress, out: Path) -> str:
    """One closing line: views captioned (from the cache), already there, failed, tokens and cost."""
    parts = [f"captioned {p.captioned} views ({p.cached} from the cache)"]
    if p.already:
        parts.append(f"{p.already} already in the file")
    parts.append(f"{p.failed} failed")
    tokens = p.prompt_tokens + p.completion_tokens
    return f"{', '.join(parts)}; {tokens:,} tokens, ${p.cost_usd:.4f}; {out}"


def _notes(p: CaptionProgress, out: Path) -> list[str]:
    notes = []
    if p.first_failure:
        notes.append(f"first failure: {p.first_failure}; run the same command to retry the failed views")
    if p.stopped_by_cost_limit:
        notes.append(
            f"stopped sending requests at the cost limit (${p.cost_usd:.4f} spent), {p.left} views left; "
            "the same command with a higher --cost-limit continues"
        )
    return notes


def _run(options: CaptionOptions, plan: CaptionPlan, console: Console, quiet: bool) -> CaptionProgress:
    if quiet or not console.is_terminal:
        return run_captions(options, plan=plan)
    progress = counting_bar(console, "caption")
    task_id = progress.add_task("caption", total=len(plan.jobs), completed=len(plan.jobs) - len(plan.todo), stats="")

    def on_view(p: CaptionProgress) -> None:
        stats = f"cached {p.cached}  failed {p.failed}  ${p.cost_usd:.4f}"
        progress.update(task_id, completed=p.done, stats=stats)

    with progress:
        try:
            return run_captions(options, plan=plan, on_view=on_view)
        except BaseException:
            progress.live.transient = True  # the one-line error says what happened
            raise


@client_options
def caption_command(
    ctx: typer.Context,
    *,
    images_dir: Path = typer.Option(..., "--images", help="View images DIR/<scan>/<viewpoint>/<view index>.jpg."),
    llm: str = typer.Option(..., "--llm", help="A vision model: gpt-4o, gpt-4v or openai:<model>."),
    out: Path = typer.Option(..., "--out", help="Captions JSON to write (merged with what it already holds)."),
    dataset: str = typer.Option("r2r", "--dataset", help="r2r, reverie (original release) or reverie-v2."),
    split: str | None = typer.Option(None, "--split", help="Caption the scans of this split's episodes."),
    scans: str | None = typer.Option(None, "--scans", help="Or caption these scans (comma-separated)."),
    views: str = typer.Option(
        "needed", "--views", help="needed (the views an agent is shown), all 36, or navgpt (NavGPT's 24 views, 36..59)."
    ),
    data_dir: Path | None = DataDirOption,
    max_connections: int = typer.Option(8, "--max-connections", help="Requests in flight at once."),
    max_tokens: int = typer.Option(300, "--max-tokens", help="Completion token limit per view."),
    cost_limit_usd: float | None = typer.Option(
        None, "--cost-limit", help="Stop sending new requests once this many USD are spent."
    ),
    client: ClientConfig,  # the client's flags stand here, before --quiet
    quiet: bool = QuietOption,
) -> None:
    """Caption view images with a vision model: {"<scan>_<viewpoint>_<ix>": {"scene", "objects"}}."""
    # Each parameter is named after its CaptionOptions field, as `mapgpt run`'s are after RunConfig's.
    flags = {name: value for name, value in ctx.params.items() if name not in ("quiet", "scans", *CLIENT_FLAGS)}
    scan_ids = tuple(s.strip() for s in scans.split(",") if s.strip()) if scans else ()
    options = CaptionOptions(**flags, scans=scan_ids, client=client)
    console = Console(stderr=True)
    plan = plan_captions(options)
    try:
        result = _run(options, plan, console, quiet)
    except KeyboardInterrupt:
        typer.secho(
            f"interrupted: the captions received so far are saved in {out}; run the same command to resume",
            err=True,
            fg="yellow",
        )
        raise typer.Exit(130) from None
    for line in [summary_line(result, out), *_notes(result, out)]:
        console.print(line, soft_wrap=True, markup=False, highlight=False)
