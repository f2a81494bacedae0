"""The NavGPT agent: one ReAct executor per episode, one model call per `decide`.

Each step builds the whole completion prompt (template, instruction or action plan, initial
observation, scratchpad), asks the model, cuts the reply at the executor's stop sequences, reads
it with the official parser's rules and runs the tool it names. A refused reply or an unknown ID
costs a step and moves nothing; 'Final Answer' stops; after `max_iterations` model calls the
episode stops where it stands (the executor's limit). The planner and the history chain add a
call of their own (at the first step, after each move). With `summarize` on, a viewpoint's
captions are summarised (agent/navgpt/summary.py) before its observation is first written.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from mapgpt_cli.agent.base import PARSE_OK, Decision, StepRecord
from mapgpt_cli.agent.navgpt.obs_summary import ObsSummarizer, SummaryModel
from mapgpt_cli.agent.navgpt.options import NavGPTOptions, NavGPTSettings
from mapgpt_cli.agent.navgpt.perception import CaptionPerception, Perception
from mapgpt_cli.agent.navgpt.react import Step, cut_at_stop, parse_chain_answer, parse_reply, scratchpad, thought_of
from mapgpt_cli.agent.navgpt.template import NavGPTTemplate, load_template
from mapgpt_cli.agent.navgpt.tools import NavState, ToolResult
from mapgpt_cli.agent.observations import load_captions
from mapgpt_cli.data.captions import SceneCaption
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.llm.cost import response_cost_usd
from mapgpt_cli.llm.models import ModelSpec
from mapgpt_cli.llm.types import ChatRequest, ChatResponse
from mapgpt_cli.sim.scan import Scan
from mapgpt_cli.sim.simulator import Simulator

PARSE_MAX_ITERATIONS = "max_iterations"  # the executor's limit ended the episode (no model call)
PARSE_INVALID_ID = "invalid_id"  # the reply's ID is no viewpoint the agent can reach: NavGPT's message answered it
PARSE_INVALID_TOOL = "invalid_tool"  # the reply named no tool of the prompt: the executor's message answered it


class ChatBackend(Protocol):
    async def complete(self, request: ChatRequest) -> ChatResponse: ...


@dataclass
class _Usage:
    """The model calls of one decision, summed (the planner or history chain adds to the step's own)."""

    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    cached_prompt_tokens: int | None = None
    cost_usd: float = 0.0
    latency_s: float = 0.0
    retries: int = 0
    cache_hit: bool | None = None
    calls: list[str] = field(default_factory=list)

    def add(self, kind: str, response: ChatResponse, spec: ModelSpec | None) -> None:
        def plus(a: int | None, b: int | None) -> int | None:
            return b if a is None else a + (b or 0)

        self.prompt_tokens = plus(self.prompt_tokens, response.prompt_tokens)
        self.completion_tokens = plus(self.completion_tokens, response.completion_tokens)
        self.cached_prompt_tokens = plus(self.cached_prompt_tokens, response.cached_prompt_tokens)
        self.cost_usd += response_cost_usd(spec, response) if spec is not None else 0.0
        self.latency_s += response.latency_s
        self.retries += response.retries
        self.cache_hit = response.cache_hit if self.cache_hit is None else (self.cache_hit and response.cache_hit)
        self.calls.append(kind)


class NavGPTAgent:
    """NavGPT on a chat backend; `start_episode` gives a fresh executor per episode."""

    name = "navgpt"

    def __init__(
        self,
        options: NavGPTOptions,
        settings: NavGPTSettings,
        backend: ChatBackend,
        model_spec: ModelSpec | None = None,
        template: NavGPTTemplate | None = None,
        captions: Mapping[str, SceneCaption] | None = None,
        summary_spec: ModelSpec | None = None,
    ) -> None:
        self.options, self.settings, self.backend, self.model_spec = options, settings, backend, model_spec
        self.template = template or load_template(settings.prompts_file)
        if captions is None and settings.captions is not None:
            captions = load_captions(settings.captions)
        self.captions: Mapping[str, SceneCaption] = captions or {}
        self.summary_model: SummaryModel | None = None
        if options.summarize:
            name = summary_spec.model if summary_spec is not None else settings.model
            spec = summary_spec if summary_spec is not None else model_spec

            async def ask_summary(prompt: str) -> ChatResponse:
                return await self.ask(prompt, model=name)

            self.summary_model = SummaryModel(name, spec, ask_summary)

    def new_summarizer(self) -> ObsSummarizer | None:
        """An episode's own summarizer (None with summarize=false).

        Episodes never share summaries in memory: which step's log holds a summary request must not
        depend on which episode asked first, or a fork could not replay a step's logged calls. The
        response cache shares them across episodes (and runs) instead."""
        return ObsSummarizer(self.summary_model, self.template) if self.summary_model is not None else None

    def perception(self, scan: str) -> Perception:
        """Captions (NavGPT's views or the horizon's) and the object source; summaries are laid over by `prepare`."""
        return CaptionPerception(self.settings.data_dir, scan, self.captions, self.settings.objects)

    async def prepare(
        self, summarizer: ObsSummarizer | None, perception: Perception, viewpoint: str, usage: _Usage
    ) -> None:
        """Summarise a viewpoint before its observation is written (summarize=true, a captions perception)."""
        if summarizer is None or not isinstance(perception, CaptionPerception):
            return
        await summarizer.prepare(perception, viewpoint, lambda r, spec: usage.add("summary", r, spec))

    def start_episode(self, episode: Episode, scan: Scan) -> NavGPTPolicy:
        """A fresh executor for one episode."""
        return NavGPTPolicy(self, episode, scan)

    async def ask(self, prompt: str, model: str | None = None) -> ChatResponse:
        """One completion-style call: the whole prompt as one user message (to `model`, default the run's)."""
        request = ChatRequest(
            model=model or self.settings.model,
            messages=({"role": "user", "content": prompt},),
            temperature=self.options.temperature,
            max_tokens=self.settings.max_tokens,
        )
        return await self.backend.complete(request)


class NavGPTPolicy:
    """One episode's executor: the state the tools share, the steps taken, the action plan."""

    def __init__(self, agent: NavGPTAgent, episode: Episode, scan: Scan) -> None:
        self.agent, self.episode, self.scan = agent, episode, scan
        template, options = agent.template, agent.options
        self.perception = agent.perception(scan.scan_id)
        self.summarizer = agent.new_summarizer()
        self._state: NavState | None = None  # made at the first decide, once the start is summarised
        self.steps: list[Step] = []
        self.action_plan: str | None = None
        self.iterations = 0
        self._finished = False  # the executor finished in a decide that also walked (the tool-chain opening)
        self.last_prompt: str | None = None
        self._initial = ""
        self._walked = [episode.start_viewpoint]
        tools = [template.tools["action_maker"]]
        descriptions = [f"{template.tools['action_maker']}: {template.tools['action_maker_description']}"]
        if options.back_tracer or options.tool_chain:
            tools.append(template.tools["back_tracer"])
            descriptions.append(f"{template.tools['back_tracer']}: {template.tools['back_tracer_description']}")
        self.tool_names, self.tool_descriptions = ", ".join(tools), "\n".join(descriptions)
        self.prompt_key = "orchestrator" if options.back_tracer or options.tool_chain else options.template

    @property
    def started(self) -> bool:
        """True once the first decide made the state."""
        return self._state is not None

    @property
    def state(self) -> NavState:
        """The tools' shared state (made at the first decide)."""
        assert self._state is not None, "the state is made at the first decide"
        return self._state

    async def _begin(self, usage: _Usage) -> None:
        episode, agent = self.episode, self.agent
        await agent.prepare(self.summarizer, self.perception, episode.start_viewpoint, usage)
        self._state = NavState(
            self.scan,
            episode.start_viewpoint,
            episode.start_heading_rad,
            self.perception,
            agent.template,
            agent.options,
        )
        # The tool-chain mode opens with the start's summary, the other modes with its full observation.
        start = self.perception.percept(episode.start_viewpoint).summary
        self._initial = start if agent.options.tool_chain else self._state.initial_observation()

    async def _prepare_target(self, tool_input: str, usage: _Usage) -> None:
        """Summarise the viewpoint a tool is about to walk to (the tools read its percept at once)."""
        target = tool_input.strip(" ").strip('"').strip("'")
        if target in self.scan:
            await self.agent.prepare(self.summarizer, self.perception, target, usage)

    @property
    def walked(self) -> list[str]:
        """Every viewpoint stood on so far, the start first (a jump counts each hop)."""
        return list(self._walked)

    def prompt(self) -> str:
        """The prompt of the next model call."""
        state = self.state
        assert self.action_plan is not None
        return self.agent.template.prompt(
            self.prompt_key,
            tool_names=self.tool_names,
            tool_descriptions=self.tool_descriptions,
            action_plan=self.action_plan,
            # After the first step the official executor swaps in the first history line.
            init_observation=self._initial if not self.steps else state.history[0],
            agent_scratchpad=scratchpad(self.steps, state.history, self.agent.template.tools["action_maker"]),
        )

    async def decide(self, sim: Simulator, step: int) -> Decision:
        """Ask the model once, run the tool it names, and say where to walk (or stop)."""
        agent, template = self.agent, self.agent.template
        viewpoint = sim.state.viewpoint
        if self._finished:
            record = StepRecord(step=step, viewpoint=viewpoint, action="stop", parse_status=PARSE_OK)
            return Decision(stop=True, record=record, extra={"iterations": self.iterations})
        if self.iterations >= agent.options.max_iterations:
            record = StepRecord(step=step, viewpoint=viewpoint, action="stop", parse_status=PARSE_MAX_ITERATIONS)
            return Decision(stop=True, record=record, extra={"iterations": self.iterations})
        usage = _Usage()
        plan = None
        opening: tuple[str, ...] = ()
        if self._state is None:
            await self._begin(usage)
        if self.action_plan is None:
            self.action_plan = self.episode.instruction
            if agent.options.planner:
                planned = await agent.ask(template.prompt("planner", instruction=self.episode.instruction))
                usage.add("planner", planned, agent.model_spec)
                self.action_plan = plan = planned.text
            if agent.options.tool_chain:
                # The official rollout takes a first action_maker step before the executor starts.
                opening = (await self._chain_action(usage)).path
                self._walked.extend(opening)
        prompt = self.prompt()
        self.last_prompt = prompt
        response = await agent.ask(prompt)
        usage.add("step", response, agent.model_spec)
        self.iterations += 1
        reply = cut_at_stop(response.text)
        parsed = parse_reply(reply, template)
        extra: dict[str, Any] = {"iteration": self.iterations, "calls": usage.calls}
        result: ToolResult | None = None
        if parsed.kind == "finish":
            action, status = "stop", PARSE_OK
        elif parsed.kind == "error":
            action, status = "invalid reply", f"fallback:{parsed.reason}"
            self.steps.append(Step(parsed.log, parsed.tool, parsed.observation))
        else:
            result = await self._run_tool(parsed.tool, parsed.tool_input, usage)
            # A read reply naming an unknown ID or tool is answered by the tool, as the official
            # executor does: the episode goes on, and it is no parse failure (no fallback was taken).
            status = PARSE_INVALID_ID if result.refused else PARSE_OK
            if parsed.tool not in self._tools():
                status = PARSE_INVALID_TOOL
            action = f"{parsed.tool} {parsed.tool_input}"
            self._walked.extend(result.path)
            self.steps.append(Step(parsed.log, parsed.tool, result.observation))
            extra["observation"] = result.observation
        moved = opening + (result.path if result is not None else ())
        record = StepRecord(
            step=step,
            viewpoint=viewpoint,
            action=action,
            moved_to=moved,
            parse_status=status,
            prompt={"prompt": prompt},
            raw_reply=response.text,
            thought=thought_of(reply),
            plan=plan,
            prompt_tokens=usage.prompt_tokens,
            completion_tokens=usage.completion_tokens,
            cached_prompt_tokens=usage.cached_prompt_tokens,
            cost_usd=usage.cost_usd,
            latency_s=usage.latency_s,
            cache_hit=usage.cache_hit,
            retries=usage.retries,
        )
        if parsed.kind == "finish" and not opening:
            return Decision(stop=True, record=record, extra=extra)
        if parsed.kind == "finish":
            self._finished = True  # walk the opening move first; the next decide stops
        return Decision(stop=False, path=moved, record=record, extra=extra)

    def _tools(self) -> tuple[str, ...]:
        tools, options = self.agent.template.tools, self.agent.options
        both = options.back_tracer or options.tool_chain
        return (tools["action_maker"], tools["back_tracer"]) if both else (tools["action_maker"],)

    async def _chain_answer(self, prompt: str, kind: str, usage: _Usage) -> tuple[str, str]:
        """A tool's own model call (tool-chain mode): (thought, viewpoint ID).

        A reply without 'Final Answer:' stops the official rollout with an error; here it names no
        viewpoint, which the tool refuses as an unknown ID.
        """
        reply = await self.agent.ask(prompt)
        usage.add(kind, reply, self.agent.model_spec)
        answer = parse_chain_answer(reply.text)
        return answer if answer is not None else (reply.text.strip(), "")

    async def _chain_action(self, usage: _Usage) -> ToolResult:
        state, template = self.state, self.agent.template
        assert self.action_plan is not None
        feature = state.features()[0]
        thought, target = await self._chain_answer(
            template.prompt(
                "action",
                action_plan=self.action_plan,
                observation=feature,
                history=state.history[-1],
                navigable_viewpoints=state.navigable_for_chain(),
            ),
            "action_chain",
            usage,
        )
        await self._prepare_target(target, usage)
        return await self._after_move(state.action_maker(target, chain_thought=thought), usage)

    async def _after_move(self, result: ToolResult, usage: _Usage) -> ToolResult:
        """The history chain's rewrite of an action_maker move's history line."""
        agent, state = self.agent, self.state
        if agent.options.history_chain and not result.refused:
            # The official history chain rewrites the new history line from the last one.
            summary = state.perception.percept(state.viewpoint).summary
            reply = await agent.ask(
                agent.template.prompt(
                    "history", history=state.history[-2], previous_action=result.turn, observation=summary
                )
            )
            usage.add("history", reply, agent.model_spec)
            state.history[-1] = reply.text
        return result

    async def _run_tool(self, tool: str, tool_input: str, usage: _Usage) -> ToolResult:
        agent, template, state = self.agent, self.agent.template, self.state
        chain = agent.options.tool_chain
        if tool == template.tools["action_maker"]:
            if chain:  # the reply's ID is not used: the tool asks the model itself
                return await self._chain_action(usage)
            await self._prepare_target(tool_input, usage)
            return await self._after_move(state.action_maker(tool_input), usage)
        if tool == template.tools["back_tracer"] and (agent.options.back_tracer or chain):
            if chain:
                assert self.action_plan is not None
                thought, target = await self._chain_answer(
                    template.prompt(
                        "back_trace",
                        action_plan=self.action_plan,
                        observation=state.visited_text(),
                        history=state.history[-1],
                    ),
                    "back_trace_chain",
                    usage,
                )
                await self._prepare_target(target, usage)
                return state.back_tracer(target, chain_thought=thought)
            await self._prepare_target(tool_input, usage)
            return state.back_tracer(tool_input)
        return ToolResult(template.message("invalid_tool", tool=tool))


def build(
    options: NavGPTOptions,
    *,
    model: str,
    data_dir: Path,
    backend: ChatBackend,
    model_spec: ModelSpec | None = None,
    captions: Path | None = None,
    objects: str = "annotations",
    prompts_file: Path | None = None,
    max_tokens: int | None = None,
    summary_spec: ModelSpec | None = None,
) -> NavGPTAgent:
    """NavGPT on `backend`, reading captions and objects from the given sources (`summary_spec`: summary_llm's model)."""
    settings = NavGPTSettings(
        model=model,
        data_dir=data_dir,
        captions=captions,
        objects=objects,
        prompts_file=prompts_file,
        max_tokens=max_tokens,
    )
    return NavGPTAgent(options, settings, backend, model_spec, summary_spec=summary_spec)
