"""The MapGPT agent: at each step, map-guided prompt -> model -> parsed option -> where to walk.

One policy per episode keeps the online topological map, the action history and the latest
plan. The model is reached through any backend with `async complete(ChatRequest)`
(normally mapgpt_cli.llm.client.ChatClient); its LLMError propagates to the episode loop.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Protocol

from mapgpt_cli.agent.base import PARSE_IMAGE_LIMIT, Decision, StepRecord
from mapgpt_cli.agent.grounding import GROUND_ACTION, Grounding, ground_extra, ground_record
from mapgpt_cli.agent.grounding_prompt import grounding_options, grounding_prompt
from mapgpt_cli.agent.observations import (
    OBJECT_SOURCES,
    ImageRef,
    ObservationSource,
    load_captions,
    load_image,
    missing_captions_message,
)
from mapgpt_cli.agent.parse import parse_reply
from mapgpt_cli.agent.prompt_template import load_template
from mapgpt_cli.agent.prompts import CandidateView, HistoryEntry, Prompt, build_prompt
from mapgpt_cli.agent.task_description import PromptConfig
from mapgpt_cli.agent.topo_map import Sighting, TopologicalMap
from mapgpt_cli.config import AgentConfig
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.data.objects import ObjectSighting
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.cost import response_cost_usd
from mapgpt_cli.llm.models import ModelSpec
from mapgpt_cli.llm.types import ChatRequest, ChatResponse
from mapgpt_cli.sim.scan import Scan
from mapgpt_cli.sim.simulator import Candidate, Simulator, direction_phrase, panorama_candidates


class ChatBackend(Protocol):
    async def complete(self, request: ChatRequest) -> ChatResponse: ...


@dataclass(frozen=True)
class MapGPTConfig:
    """How the agent prompts its model; the ablation switches are map_mode and planning."""

    model: str  # the `model` field sent to the server
    data_dir: Path
    dataset: str = "r2r"  # r2r, reverie or reverie-v2 (both REVERIE releases use the REVERIE prompt)
    observations: str = "images"  # images (needs images_dir) or text
    output: str = "text"  # text ("Thought: ... Action: B") or json
    map_mode: str = "topological"  # none, coordinate or topological
    planning: str = "adaptive"  # none, action (jumps to supplementary places) or adaptive (text plans)
    stop_after: int = 3
    max_tokens: int | None = 1000
    temperature: float = 0.0
    reasoning_effort: str | None = None  # sent as `reasoning_effort` to a reasoning model
    images_dir: Path | None = None
    captions: Path | None = None
    # Where the text's objects come from: captions, annotations (REVERIE ground truth) or none.
    # The run configuration always sets it (config.default_objects); this default keeps direct callers as before.
    objects: str = "annotations"
    image_limit: int | None = None
    image_overflow: str = "describe"  # describe (places past the limit in text) or stop (the official GPT-4o rule)
    # The current official code measures step-0 directions from the episode's start heading, as
    # False (default) does; MapGPT's first release measured them from heading 0, which True reproduces.
    start_heading_zero: bool = False
    prompts_file: Path | None = None  # a prompt template (TOML); None: the built-in wording

    def __post_init__(self) -> None:
        if self.observations == "images" and self.images_dir is None:
            raise ConfigError(
                "image observations need --images DIR holding <scan>/<viewpoint>/<view_index>.jpg; "
                "or use --observations text"
            )
        if self.images_dir is not None and self.observations == "images" and not Path(self.images_dir).is_dir():
            raise ConfigError(f"images folder {self.images_dir} does not exist")
        if self.image_overflow not in ("describe", "stop"):
            raise ConfigError(f"--image-overflow must be describe or stop, got {self.image_overflow!r}")
        if self.objects not in OBJECT_SOURCES:
            raise ConfigError(f"--objects must be one of {', '.join(OBJECT_SOURCES)}, got {self.objects!r}")
        if self.observations == "text" and self.objects == "captions" and self.captions is None:
            raise ConfigError(missing_captions_message(self.dataset))
        if self.max_tokens is not None and self.max_tokens <= 0:
            raise ConfigError(f"max tokens must be positive, not {self.max_tokens}")
        self.prompt_config()  # validates the remaining modes

    @classmethod
    def for_model(cls, spec: ModelSpec, data_dir: Path, **overrides: Any) -> MapGPTConfig:
        """Defaults taken from the model table (observations, output, image limit), then the overrides."""
        known = {f.name for f in fields(cls)}
        unknown = set(overrides) - known
        if unknown:
            raise TypeError(f"unknown MapGPTConfig fields: {', '.join(sorted(unknown))}")
        values: dict[str, Any] = {
            "model": spec.model,
            "data_dir": data_dir,
            "observations": spec.observations,
            "output": spec.output,
            "image_limit": spec.image_limit,
        }
        values.update({k: v for k, v in overrides.items() if v is not None})
        if values.get("observations") == "images" and not spec.supports_images:
            raise ConfigError(f"model {spec.alias} cannot read images; use --observations text")
        return cls(**values)

    @classmethod
    def overrides_from(cls, agent: AgentConfig) -> dict[str, Any]:
        """The prompt and request settings `agent` makes (None = the model's default), under this class's names."""
        own = {f.name for f in fields(cls)}
        named = {_RENAMED.get(f.name, f.name): getattr(agent, f.name) for f in fields(agent)}
        return {name: value for name, value in named.items() if name in own and value is not None}

    def prompt_config(self) -> PromptConfig:
        # Both REVERIE releases use the REVERIE prompt; every other prompt field is this config's own.
        same = {f.name: getattr(self, f.name) for f in fields(PromptConfig) if f.name not in ("dataset", "template")}
        if self.image_overflow == "stop":
            same["image_limit"] = None  # every place's image is sent; the episode ends before the limit is passed
        same["template"] = load_template(self.prompts_file)
        return PromptConfig(dataset="reverie" if self.dataset in ("reverie", "reverie-v2") else self.dataset, **same)

    def images_overflow(self, places_on_map: int) -> bool:
        """Whether --image-overflow stop ends the episode now, counting images as the official GPT-4o code does.

        chen-judge/MapGPT vln/gpt_agent.py stops (action 0) when `len(node_imgs) > 20`, and
        GPT/one_stage_prompt_manager.py keeps one entry of `node_imgs` per place on the map in place
        order, place 0 (the start) holding an empty slot that still counts: so the count is the
        number of places on the map, whether or not each has an image.
        """
        return (
            self.image_overflow == "stop"
            and self.observations == "images"
            and self.image_limit is not None
            and places_on_map > self.image_limit
        )


# AgentConfig fields whose MapGPTConfig counterpart has another name.
_RENAMED = {"captions_file": "captions"}


class MapGPTAgent:
    """The paper's agent; `start_episode` gives a fresh policy (map, history, plan) per episode."""

    name = "mapgpt"

    def __init__(
        self,
        config: MapGPTConfig,
        backend: ChatBackend,
        model_spec: ModelSpec | None = None,
        image_loader: Callable[[int, Path], ImageRef] = load_image,
    ) -> None:
        self.config = config
        self.backend = backend
        self.model_spec = model_spec
        self.image_loader = image_loader  # the dry-run estimate counts images without reading them
        self.prompt_config = config.prompt_config()
        self._captions = load_captions(config.captions) if config.captions is not None else None

    def start_episode(self, episode: Episode, scan: Scan) -> MapGPTPolicy:
        source = ObservationSource(
            self.config.data_dir,
            episode.scan,
            captions=self._captions,
            objects=self.config.objects,
            images_dir=self.config.images_dir if self.config.observations == "images" else None,
        )
        return MapGPTPolicy(self, episode, scan, source)


class MapGPTPolicy:
    """One episode's state: the topological map, the history of actions and the plans."""

    def __init__(self, agent: MapGPTAgent, episode: Episode, scan: Scan, source: ObservationSource) -> None:
        self.agent = agent
        self.episode = episode
        self.scan = scan
        self.source = source
        self.topo_map: TopologicalMap | None = None
        self.history: list[HistoryEntry] = []
        self.plans: list[str] = []
        self.last_prompt: Prompt | None = None
        self._synced = 0  # simulator trajectory entries already on the map

    @property
    def walked(self) -> list[str]:
        """The viewpoints stood on so far, in order (the dry run's walks read it)."""
        return self.topo_map.trajectory if self.topo_map is not None else []

    def _sightings(self, viewpoint: str) -> tuple[list[Candidate], list[Sighting]]:
        cands = panorama_candidates(self.scan, viewpoint)
        return cands, [
            Sighting(c.viewpoint, c.position, self.source.observe(viewpoint, c.view_index, c.viewpoint)) for c in cands
        ]

    def _update_map(self, sim: Simulator) -> list[Candidate]:
        """Put every viewpoint walked since the last step on the map; returns the current candidates."""
        walked = [entry[0] for entry in sim.trajectory]
        if self.topo_map is None:
            start = walked[0]
            x, y, z = (float(v) for v in self.scan.positions_f32[self.scan.idx(start)])
            self.topo_map = TopologicalMap(start, (x, y, z), self.episode.start_heading_rad)
        # A planning jump walks through places between two decisions: they are stood on too.
        for viewpoint in walked[self._synced : len(walked) - 1]:
            self.topo_map.observe_step(viewpoint, self._sightings(viewpoint)[1])
        self._synced = len(walked)
        cands, sightings = self._sightings(walked[-1])
        self.topo_map.observe_step(walked[-1], sightings)
        return cands

    async def decide(self, sim: Simulator, step: int) -> Decision:
        """Build the prompt, ask the model, parse the reply and say where to walk."""
        config = self.agent.config
        state = sim.state
        cands = self._update_map(sim)
        assert self.topo_map is not None
        if config.images_overflow(len(self.topo_map)):
            # Stops where it stands without asking the model, as the official code does.
            record = StepRecord(step=step, viewpoint=state.viewpoint, action="stop", parse_status=PARSE_IMAGE_LIMIT)
            return Decision(stop=True, record=record, extra={"images": len(self.topo_map)})
        reference_heading = 0.0 if (step == 0 and config.start_heading_zero) else state.heading_rad
        views = [
            CandidateView(
                self.topo_map.place_id(c.viewpoint),
                c.viewpoint,
                direction_phrase(c.heading_rad, reference_heading, c.elevation_rad),
            )
            for c in cands
        ]
        prompt_config = self.agent.prompt_config
        prompt = build_prompt(
            prompt_config,
            instruction=self.episode.instruction,
            step=step,
            topo_map=self.topo_map,
            candidates=views,
            history=self.history,
            previous_planning=self.plans[-1] if self.plans else None,
            surroundings=self.source.surroundings(state.viewpoint) if prompt_config.dataset == "reverie" else None,
            image_loader=self.agent.image_loader,
        )
        self.last_prompt = prompt
        request = prompt.request(
            config.model,
            temperature=config.temperature,
            max_tokens=config.max_tokens,
            reasoning_effort=None if config.reasoning_effort is None else str(config.reasoning_effort),
        )
        response = await self.agent.backend.complete(request)
        parsed = parse_reply(response.text, prompt.options, stop_allowed=prompt.stop_allowed)
        option = prompt.option(parsed.label)
        assert option is not None  # parse_reply only returns labels of the given options
        phrases = prompt_config.template.phrases
        if prompt_config.planning == "adaptive":
            plan = parsed.plan or phrases.no_plan
            self.plans.append(prompt_config.template.carried_plan(plan, prompt_config.output))
        spec = self.agent.model_spec
        record = StepRecord(
            step=step,
            viewpoint=state.viewpoint,
            action=option.action,
            action_label=option.label,
            moved_to=option.path,
            parse_status=parsed.status,
            prompt=dict(prompt.sections),
            raw_reply=response.text,
            thought=parsed.thought,
            plan=parsed.plan,
            prompt_tokens=response.prompt_tokens,
            completion_tokens=response.completion_tokens,
            cached_prompt_tokens=response.cached_prompt_tokens,
            reasoning_tokens=response.reasoning_tokens,
            cost_usd=response_cost_usd(spec, response) if spec is not None else 0.0,
            latency_s=response.latency_s,
            cache_hit=response.cache_hit,
            retries=response.retries,
        )
        extra: dict[str, Any] = {"images": len(prompt.images), "options": len(prompt.options)}
        if parsed.distance is not None:
            extra["distance_estimate"] = parsed.distance
        if response.response_format_used != prompt.response_format:
            extra["response_format_used"] = response.response_format_used
        if option.is_stop:
            return Decision(stop=True, record=record, extra=extra)
        assert option.place_id is not None
        via = tuple(self.topo_map.place_id(vp) for vp in option.path[:-1])
        seen = self.topo_map.observation(option.place_id)
        self.history.append(
            HistoryEntry(
                step, option.direction or phrases.jump, option.place_id, via, seen.text if seen is not None else None
            )
        )
        return Decision(stop=False, path=option.path, record=record, extra=extra)

    async def ground(self, sim: Simulator, step: int, objects: Sequence[ObjectSighting]) -> Grounding:
        """--grounding: ask the model which of the visible objects the instruction means (agent/grounding_prompt.py)."""
        config = self.agent.config
        state = sim.state
        if not objects:  # nothing to choose from: no request
            return Grounding(None, ground_record(step, state.viewpoint, None))
        options = grounding_options(objects, state.heading_rad)
        folder = self.source.images_dir  # set when the run shows views as images
        images = (folder, self.episode.scan, state.viewpoint) if folder is not None else None
        prompt = grounding_prompt(
            self.episode.instruction,
            options,
            output=config.output,
            images=images,
            image_loader=self.agent.image_loader,
        )
        self.last_prompt = prompt
        request = prompt.request(
            config.model,
            temperature=config.temperature,
            max_tokens=config.max_tokens,
            reasoning_effort=None if config.reasoning_effort is None else str(config.reasoning_effort),
        )
        response = await self.agent.backend.complete(request)
        parsed = parse_reply(response.text, prompt.options, stop_allowed=False)
        # A reply that names no option grounds nothing: the navigation fallback's guess is not an answer.
        chosen = next((o for o in options if o.option.label == parsed.label), None) if parsed.ok else None
        obj = chosen.obj if chosen is not None else None
        spec = self.agent.model_spec
        record = StepRecord(
            step=step,
            viewpoint=state.viewpoint,
            action=GROUND_ACTION,
            action_label=chosen.option.label if chosen is not None else None,
            parse_status=parsed.status,
            prompt=dict(prompt.sections),
            raw_reply=response.text,
            thought=parsed.thought,
            prompt_tokens=response.prompt_tokens,
            completion_tokens=response.completion_tokens,
            cached_prompt_tokens=response.cached_prompt_tokens,
            reasoning_tokens=response.reasoning_tokens,
            cost_usd=response_cost_usd(spec, response) if spec is not None else 0.0,
            latency_s=response.latency_s,
            cache_hit=response.cache_hit,
            retries=response.retries,
            extra={**ground_extra(obj), "images": len(prompt.images), "options": len(options)},
        )
        return Grounding(obj.obj_id if obj is not None else None, record)
