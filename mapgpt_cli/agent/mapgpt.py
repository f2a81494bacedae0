"""The MapGPT agent: at each step, map-guided prompt -> model -> parsed option -> where to walk.

One policy per episode keeps the online topological map, the action history and the latest
plan. The model is reached through any backend with `async complete(ChatRequest)`
(normally mapgpt_cli.llm.client.ChatClient); its LLMError propagates to the episode loop.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol

from mapgpt_cli.agent.base import PARSE_IMAGE_LIMIT, Decision, StepRecord
from mapgpt_cli.agent.grounding import GROUND_ACTION, Grounding, ground_extra, ground_record
from mapgpt_cli.agent.grounding_prompt import grounding_options, grounding_prompt
from mapgpt_cli.agent.mapgpt_options import MapGPTOptions
from mapgpt_cli.agent.model import reply_usage
from mapgpt_cli.agent.observations import ImageRef, ObservationSource, load_captions, load_image
from mapgpt_cli.agent.parse import parse_reply
from mapgpt_cli.agent.prompt_template import load_template
from mapgpt_cli.agent.prompts import CandidateView, HistoryEntry, Prompt, build_prompt
from mapgpt_cli.agent.topo_map import Sighting, TopologicalMap
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.data.objects import ObjectSighting
from mapgpt_cli.llm.models import ModelSpec
from mapgpt_cli.llm.types import ChatRequest, ChatResponse
from mapgpt_cli.sim.scan import Scan
from mapgpt_cli.sim.simulator import Candidate, Simulator, direction_phrase, panorama_candidates


class ChatBackend(Protocol):
    async def complete(self, request: ChatRequest) -> ChatResponse: ...


class MapGPTAgent:
    """The paper's agent; `start_episode` gives a fresh policy (map, history, plan) per episode."""

    name = "mapgpt"

    def __init__(
        self,
        options: MapGPTOptions,
        backend: ChatBackend,
        model_spec: ModelSpec | None = None,
        image_loader: Callable[[int, Path], ImageRef] = load_image,
        *,
        data_dir: Path,
        model: str | None = None,
    ) -> None:
        """`model` is the `model` field sent to the server (default: the model spec's)."""
        options.check_inputs()
        if model is None:
            if model_spec is None:
                raise TypeError("MapGPTAgent needs model or model_spec")
            model = model_spec.model
        self.options = options
        self.model = model
        self.data_dir = Path(data_dir)
        self.backend = backend
        self.model_spec = model_spec
        self.image_loader = image_loader  # the dry-run estimate counts images without reading them
        self.template = load_template(options.prompts_file)
        self._captions = load_captions(options.captions_file) if options.captions_file is not None else None

    def start_episode(self, episode: Episode, scan: Scan) -> MapGPTPolicy:
        options = self.options
        source = ObservationSource(
            self.data_dir,
            episode.scan,
            captions=self._captions,
            objects=options.objects,
            images_dir=options.images_dir if options.observations == "images" else None,
        )
        return MapGPTPolicy(self, episode, scan, source)


class MapGPTPolicy:
    """One episode's state: the topological map, the history of actions and the plans."""

    def __init__(self, agent: MapGPTAgent, episode: Episode, scan: Scan, source: ObservationSource) -> None:
        self.agent = agent
        self.backend = agent.backend  # an agent may answer each episode's prompts itself (the heuristic)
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
        agent = self.agent
        config = agent.options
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
        template = agent.template
        prompt = build_prompt(
            config,
            instruction=self.episode.instruction,
            step=step,
            topo_map=self.topo_map,
            candidates=views,
            history=self.history,
            previous_planning=self.plans[-1] if self.plans else None,
            surroundings=self.source.surroundings(state.viewpoint) if config.prompt_dataset == "reverie" else None,
            image_loader=agent.image_loader,
            template=template,
        )
        self.last_prompt = prompt
        request = prompt.request(
            agent.model,
            temperature=config.temperature,
            max_tokens=config.max_tokens,
            reasoning_effort=None if config.reasoning_effort is None else str(config.reasoning_effort),
        )
        response = await self.backend.complete(request)
        parsed = parse_reply(response.text, prompt.options, stop_allowed=prompt.stop_allowed)
        option = prompt.option(parsed.label)
        assert option is not None  # parse_reply only returns labels of the given options
        phrases = template.phrases
        if config.planning == "adaptive":
            plan = parsed.plan or phrases.no_plan
            self.plans.append(template.carried_plan(plan, config.output))
        spec = agent.model_spec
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
            **reply_usage(spec, response),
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
        config = self.agent.options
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
            self.agent.model,
            temperature=config.temperature,
            max_tokens=config.max_tokens,
            reasoning_effort=None if config.reasoning_effort is None else str(config.reasoning_effort),
        )
        response = await self.backend.complete(request)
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
            **reply_usage(spec, response),
            extra={**ground_extra(obj), "images": len(prompt.images), "options": len(options)},
        )
        return Grounding(obj.obj_id if obj is not None else None, record)
