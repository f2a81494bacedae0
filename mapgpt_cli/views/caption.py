"""Caption views with a vision model: one request per view image -> {"scene", "objects"}.

Each request carries one image (a base64 data URI at detail low, as the agent sends images)
and asks for a JSON object; the client steps down json_schema -> json_object -> text when a
server refuses a format, and the reply is read tolerantly (fences, other key names, "Scene: /
Objects:" lines, a bare sentence). K requests are in flight; new captions are merged into the
output file, which is rewritten atomically at most every `save_interval_s` and once more when
the run ends, fails or is interrupted, so at most the requests in flight are lost.
"""

from __future__ import annotations

import asyncio
import re
import time
from collections.abc import Callable, Iterable, MutableMapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from mapgpt_cli.data.captions import SceneCaption, view_key, write_captions
from mapgpt_cli.errors import DataError, FatalLLMError, LLMError
from mapgpt_cli.llm.cost import response_cost_usd
from mapgpt_cli.llm.messages import image_data_uri, image_part, plain_key, reply_json_object
from mapgpt_cli.llm.models import ModelSpec
from mapgpt_cli.llm.types import ChatRequest, ChatResponse

MAX_OBJECTS = 8  # asked for, and kept, per view (the agent shows at most 8 per view)
MAX_SCENE_CHARS = 200
DEFAULT_SAVE_INTERVAL_S = 1.0
SYSTEM_PROMPT = "You describe single photographs taken inside buildings for a robot that navigates them."
USER_PROMPT = (
    "This is one view from a viewpoint inside a building. Describe the scene in a few words: which room "
    "or place it is and what stands out (e.g. 'a kitchen with a wooden table'). Then list up to "
    f"{MAX_OBJECTS} objects in view, most prominent first, each in one or two words. "
    'Reply with a JSON object only: {"scene": "...", "objects": ["...", ...]}'
)
CAPTION_SCHEMA: dict[str, Any] = {
    "name": "view_caption",
    "strict": True,
    "schema": {
        "type": "object",
        "properties": {"scene": {"type": "string"}, "objects": {"type": "array", "items": {"type": "string"}}},
        "required": ["scene", "objects"],
        "additionalProperties": False,
    },
}


class ChatBackend(Protocol):
    async def complete(self, request: ChatRequest) -> ChatResponse: ...


@dataclass(frozen=True)
class CaptionJob:
    """One view to caption: view `view_index` of the panorama at `viewpoint`, read from `image_path`."""

    scan: str
    viewpoint: str
    view_index: int
    image_path: Path

    @property
    def key(self) -> str:
        return view_key(self.scan, self.viewpoint, self.view_index)


@dataclass
class CaptionProgress:
    """Counters of one captioning run, shown while it runs and in its closing line."""

    total: int  # views selected
    already: int = 0  # present in the output file before this run
    captioned: int = 0  # captions added by this run
    cached: int = 0  # of those, answered from the response cache
    failed: int = 0  # a request that kept failing or a reply with no caption in it
    prompt_tokens: int = 0  # sent to the server (cache hits cost nothing and are not counted)
    completion_tokens: int = 0
    cost_usd: float = 0.0
    stopped_by_cost_limit: bool = False
    first_failure: str | None = None

    @property
    def done(self) -> int:
        return self.already + self.captioned + self.failed

    @property
    def left(self) -> int:
        """Views neither in the file nor attempted (the cost limit stopped them)."""
        return self.total - self.done


def caption_request(model: str, image: bytes, *, max_tokens: int | None = 300) -> ChatRequest:
    """The captioning request for one image: system prompt, then the instruction and the image."""
    content = [{"type": "text", "text": USER_PROMPT}, image_part(image_data_uri(image), "low")]
    return ChatRequest(
        model=model,
        messages=({"role": "system", "content": SYSTEM_PROMPT}, {"role": "user", "content": content}),
        temperature=0.0,
        max_tokens=max_tokens,
        response_format="json_schema",
        json_schema=CAPTION_SCHEMA,
    )


# -- reading replies ----------------------------------------------------------------------

_FENCE = re.compile(r"^\s*```[\w-]*\s*$", re.M)
_SCENE_KEYS = ("scene", "description", "caption", "scenedescription", "room")
_OBJECT_KEYS = ("objects", "objectsinview", "items", "object")
_LINE = re.compile(r"^[\s>#*_\-\"']*(scene|description|caption|objects?)[\s*_\"']*[:：][\s*_]*(.*)$", re.I | re.M)
_NOTHING = {"", "none", "n/a", "nothing", "no objects"}
_REFUSAL = re.compile(r"^\W*(i['’]?m sorry|sorry|i (cannot|can['’]?t|am unable|am not able)|unable to)\b", re.I)


def _clean_scene(text: str) -> str:
    scene = " ".join(text.replace("*", " ").split()).strip(" \"'`").rstrip(".")
    return scene[:MAX_SCENE_CHARS].rstrip()


def _clean_objects(raw: object) -> tuple[str, ...]:
    items: Iterable[object]
    if isinstance(raw, str):
        items = re.split(r"[,;\n]", raw)
    elif isinstance(raw, list):
        items = raw
    else:
        return ()
    seen: dict[str, None] = {}
    for item in items:
        if not isinstance(item, str):
            continue
        name = " ".join(item.split()).strip(" -*•\"'`.").lower()
        if name not in _NOTHING:
            seen.setdefault(name, None)
    return tuple(seen)[:MAX_OBJECTS]


def _from_fields(data: dict[str, Any]) -> SceneCaption:
    fields = {plain_key(k): v for k, v in data.items()}
    scene = next((fields[k] for k in _SCENE_KEYS if isinstance(fields.get(k), str)), "")
    objects: object = next((fields[k] for k in _OBJECT_KEYS if k in fields), [])
    return SceneCaption(_clean_scene(str(scene)), _clean_objects(objects))


def parse_caption_reply(text: str | None) -> SceneCaption | None:
    """The caption in a reply (JSON object, 'Scene: / Objects:' lines or one sentence); None if there is none."""
    if text is None or not text.strip():
        return None
    body = _FENCE.sub("", text).strip()
    data = reply_json_object(body)
    sections: dict[str, str] = {}
    for match in _LINE.finditer(body):
        name = "objects" if match.group(1).lower().startswith("object") else "scene"
        sections.setdefault(name, match.group(2))
    if data is not None:
        caption = _from_fields(data)
    elif sections:
        caption = SceneCaption(_clean_scene(sections.get("scene", "")), _clean_objects(sections.get("objects", "")))
    elif _REFUSAL.match(body):
        return None  # "I'm sorry, I can't ..." is no description of a room
    else:
        caption = SceneCaption(_clean_scene(body.splitlines()[0]))  # prose without structure: its first line
    return caption if caption.scene or caption.objects else None


# -- running --------------------------------------------------------------------------------


def missing_images(jobs: Iterable[CaptionJob]) -> list[Path]:
    """The image files of these jobs that do not exist, in job order."""
    return [job.image_path for job in jobs if not job.image_path.is_file()]


async def caption_views(
    jobs: list[CaptionJob],
    backend: ChatBackend,
    spec: ModelSpec,
    captions: MutableMapping[str, SceneCaption],
    out_path: Path,
    *,
    total: int | None = None,
    max_concurrency: int = 8,
    max_tokens: int | None = 300,
    cost_limit_usd: float | None = None,
    save_interval_s: float = DEFAULT_SAVE_INTERVAL_S,
    on_view: Callable[[CaptionProgress], None] | None = None,
) -> CaptionProgress:
    """Caption every job whose key is not in `captions`, adding the results and saving them to out_path."""
    todo: asyncio.Queue[CaptionJob] = asyncio.Queue()
    for job in jobs:
        if job.key not in captions:
            todo.put_nowait(job)
    progress = CaptionProgress(total=len(jobs) if total is None else total)
    progress.already = progress.total - todo.qsize()
    unsaved = 0
    last_save = time.monotonic()

    def save() -> None:
        nonlocal unsaved, last_save
        write_captions(out_path, captions)
        unsaved, last_save = 0, time.monotonic()

    def fail(job: CaptionJob, reason: str) -> None:
        progress.failed += 1
        if progress.first_failure is None:
            progress.first_failure = f"{job.key}: {reason}"

    async def caption_one(job: CaptionJob) -> None:
        nonlocal unsaved
        try:
            image = job.image_path.read_bytes()
        except OSError as exc:
            fail(job, f"image {job.image_path} cannot be read ({exc.strerror or exc})")
            return
        try:
            response = await backend.complete(caption_request(spec.model, image, max_tokens=max_tokens))
        except FatalLLMError:
            raise
        except LLMError as exc:
            fail(job, str(exc))
            return
        if not response.cache_hit:
            progress.prompt_tokens += response.prompt_tokens or 0
            progress.completion_tokens += response.completion_tokens or 0
            progress.cost_usd += response_cost_usd(spec, response)
        caption = parse_caption_reply(response.text)
        if caption is None:
            fail(job, f"the reply holds no caption: {response.text[:80]!r}")
            return
        captions[job.key] = caption
        progress.captioned += 1
        progress.cached += response.cache_hit
        unsaved += 1

    async def worker() -> None:
        while not todo.empty():
            if cost_limit_usd is not None and progress.cost_usd >= cost_limit_usd:
                progress.stopped_by_cost_limit = True
                return
            await caption_one(todo.get_nowait())
            if unsaved and time.monotonic() - last_save >= save_interval_s:
                save()
            if on_view is not None:
                on_view(progress)

    workers = [asyncio.create_task(worker()) for _ in range(max(1, max_concurrency))]
    stopped: FatalLLMError | None = None
    try:
        await asyncio.gather(*workers)
    except FatalLLMError as exc:
        stopped = exc
    finally:
        for task in workers:
            task.cancel()
        await asyncio.gather(*workers, return_exceptions=True)
        if unsaved:
            save()  # also on Ctrl-C and on a fatal model error: what was captioned is kept
    if stopped is not None:
        kept = (
            f"{progress.captioned} new captions are saved in {out_path}" if progress.captioned else "nothing was saved"
        )
        raise FatalLLMError(f"{stopped} (captioning stopped; {kept}; the same command resumes)") from None
    return progress


def check_images(jobs: list[CaptionJob], images_dir: Path) -> None:
    """Raise DataError naming the first missing image file (and how many more) before any request."""
    missing = missing_images(jobs)
    if missing:
        more = f" (and {len(missing) - 1} more of the {len(jobs)} views to caption)" if len(missing) > 1 else ""
        raise DataError(
            f"image {missing[0]} is missing{more}; --images {images_dir} must hold <scan>/<viewpoint>/<view_index>.jpg "
            "for every view (`mapgpt views render` writes them)"
        )
