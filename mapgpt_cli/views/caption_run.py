"""`mapgpt views caption` as a function: pick the views, check the inputs, build the client, caption.

Everything is checked before the first request: the model can read images, the scans exist,
the output file (when present) is a captions file, and every image still to caption is there.
A rerun asks only for the views missing from the output; with the response cache a repeated
request costs nothing and sends nothing.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from mapgpt_cli.config import ClientConfig
from mapgpt_cli.data.captions import SceneCaption, read_captions
from mapgpt_cli.data.paths import resolve_data_dir
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.connect import chat_client
from mapgpt_cli.llm.models import ModelSpec, load_prices, resolve_model
from mapgpt_cli.views.caption import (
    DEFAULT_SAVE_INTERVAL_S,
    CaptionJob,
    CaptionProgress,
    caption_views,
    check_images,
)
from mapgpt_cli.views.select import VIEW_MODES, scans_of_split, select_views


@dataclass(frozen=True)
class CaptionOptions:
    """Everything `mapgpt views caption` takes."""

    images_dir: Path
    llm: str
    out: Path
    dataset: str = "r2r"
    split: str | None = None
    scans: tuple[str, ...] = ()
    views: str = VIEW_MODES[0]  # needed
    data_dir: Path | None = None
    client: ClientConfig = field(default_factory=ClientConfig)  # server, key, cache, limits, prices, retries
    max_connections: int = 8
    max_tokens: int = 300
    cost_limit_usd: float | None = None
    save_interval_s: float = DEFAULT_SAVE_INTERVAL_S


@dataclass(frozen=True)
class CaptionPlan:
    """The views selected, the captions the output already holds, and the model to ask."""

    jobs: list[CaptionJob]
    existing: dict[str, SceneCaption]
    spec: ModelSpec
    scans: tuple[str, ...]

    @property
    def todo(self) -> list[CaptionJob]:
        return [job for job in self.jobs if job.key not in self.existing]


def _validate(options: CaptionOptions) -> None:
    if options.views not in VIEW_MODES:
        raise ConfigError(f"--views must be one of {', '.join(VIEW_MODES)}, not {options.views!r}")
    if (options.split is None) == (not options.scans):
        raise ConfigError("choose the views with either --split (and --dataset) or --scans A,B, not both or neither")
    if options.max_connections < 1:
        raise ConfigError(f"--max-connections must be at least 1, got {options.max_connections}")
    if options.max_tokens < 1:
        raise ConfigError(f"--max-tokens must be at least 1, got {options.max_tokens}")
    if options.cost_limit_usd is not None and not options.cost_limit_usd > 0:
        raise ConfigError(f"--cost-limit must be a positive number of US dollars, got {options.cost_limit_usd}")
    if not Path(options.images_dir).is_dir():
        raise ConfigError(
            f"--images {options.images_dir} is not a folder; give the folder of <scan>/<viewpoint>/<ix>.jpg"
        )
    if Path(options.out).is_dir():
        raise ConfigError(f"--out {options.out} is a folder; give the path of a captions JSON file")


def caption_model(options: CaptionOptions) -> ModelSpec:
    """The model alias resolved (prices included); one that cannot read images is refused."""
    prices = load_prices(options.client.prices_file) if options.client.prices_file else None
    spec = resolve_model(options.llm, prices)
    if not spec.supports_images:
        raise ConfigError(
            f"--llm {options.llm}: model {spec.model} cannot read images; caption with a vision model "
            "(gpt-4o, gpt-4v or openai:<vision model>)"
        )
    return spec


def plan_captions(options: CaptionOptions) -> CaptionPlan:
    """Validate the options and list the views to caption; raises before any request is made."""
    _validate(options)
    spec = caption_model(options)
    data_dir = resolve_data_dir(options.data_dir, split=options.split)
    scans = (
        tuple(options.scans) if options.scans else tuple(scans_of_split(data_dir, options.dataset, options.split or ""))
    )
    images = Path(options.images_dir)
    jobs: list[CaptionJob] = []
    # An unknown scan: one line naming its connectivity file.
    for viewpoint in select_views(data_dir, scans, options.views):
        for ix in viewpoint.view_indices:
            path = images / viewpoint.scan / viewpoint.viewpoint / f"{ix}.jpg"
            jobs.append(CaptionJob(viewpoint.scan, viewpoint.viewpoint, ix, path))
    existing = read_captions(options.out) if Path(options.out).exists() else {}
    plan = CaptionPlan(jobs=jobs, existing=existing, spec=spec, scans=scans)
    check_images(plan.todo, images)
    return plan


async def _caption(
    options: CaptionOptions, plan: CaptionPlan, on_view: Callable[[CaptionProgress], None] | None
) -> CaptionProgress:
    client, cache = chat_client(options.client, max_connections=options.max_connections, spec=plan.spec)
    try:
        async with client:
            return await caption_views(
                plan.jobs,
                client,
                plan.spec,
                dict(plan.existing),
                Path(options.out),
                max_concurrency=options.max_connections,
                max_tokens=options.max_tokens,
                cost_limit_usd=options.cost_limit_usd,
                save_interval_s=options.save_interval_s,
                on_view=on_view,
            )
    finally:
        if cache is not None:
            cache.close()


def run_captions(
    options: CaptionOptions,
    *,
    plan: CaptionPlan | None = None,
    on_view: Callable[[CaptionProgress], None] | None = None,
) -> CaptionProgress:
    """Caption the selected views missing from options.out and write it; returns the run's counters."""
    plan = plan or plan_captions(options)
    Path(options.out).parent.mkdir(parents=True, exist_ok=True)
    return asyncio.run(_caption(options, plan, on_view))
