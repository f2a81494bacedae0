"""NavGPT's two tools on mapgpt's simulator: action_maker (walk to a viewpoint) and back_tracer.

`NavState` is one episode's view of the world as the official agent keeps it: its own heading
and elevation (the official simulator takes a candidate's heading on an adjacent move and keeps
the old one otherwise), the graph of viewpoints it has seen so far, the history lines and the
observation texts each tool returns. A move is valid when the ID names any viewpoint of the scan;
it walks the shortest hop path over the explored graph, as the official `bfs_shortest_path`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from mapgpt_cli.agent.navgpt.observation import (
    NavCandidate,
    candidate_ids,
    degrees,
    left_right,
    normalize_angle,
    observation_block,
    orientation_text,
    view_block,
)
from mapgpt_cli.agent.navgpt.options import NavGPTOptions
from mapgpt_cli.agent.navgpt.perception import Perception
from mapgpt_cli.agent.navgpt.template import NavGPTTemplate
from mapgpt_cli.sim.scan import Scan
from mapgpt_cli.sim.simulator import panorama_candidates


@dataclass(frozen=True)
class ToolResult:
    """What a tool call did: its observation text, the viewpoints walked, and whether the ID was refused."""

    observation: str
    path: tuple[str, ...] = ()
    refused: bool = False
    turn: str | None = None  # the move's turn description (the history chain's previous action)


def navigable_from(scan: Scan, viewpoint: str) -> dict[str, NavCandidate]:
    """A viewpoint's candidates in the official navigable-file shape: absolute heading/elevation in degrees."""
    return {
        c.viewpoint: NavCandidate(degrees(c.rel_heading_rad), degrees(c.rel_elevation_rad), c.distance_m)
        for c in panorama_candidates(scan, viewpoint)
    }


class NavState:
    """One episode's position, heading, explored graph and history, and the texts the tools return."""

    def __init__(
        self,
        scan: Scan,
        start: str,
        heading_rad: float,
        perception: Perception,
        template: NavGPTTemplate,
        options: NavGPTOptions,
    ) -> None:
        self.scan, self.perception, self.template, self.options = scan, perception, template, options
        self.viewpoint = start
        self.heading_deg = degrees(heading_rad)
        self.elevation_deg = 0.0
        self.graph: dict[str, list[str]] = {}
        self._explore(start)
        summary = perception.percept(start).summary
        self.history = [template.message("start_history", viewpoint=start, summary=summary)]
        self.moves: list[tuple[str, str]] = []  # (viewpoint, feature) of every action_maker move

    # -- the graph the agent has seen ---------------------------------------------------------
    def _explore(self, viewpoint: str) -> None:
        self.graph.setdefault(viewpoint, [])
        for neighbour in navigable_from(self.scan, viewpoint):
            self.graph.setdefault(neighbour, [])
            if neighbour not in self.graph[viewpoint]:
                self.graph[viewpoint].append(neighbour)
                self.graph[neighbour].append(viewpoint)

    def hop_path(self, start: str, end: str) -> list[str] | None:
        """Breadth-first path over the explored graph, start first (None: not reachable on it)."""
        if start not in self.graph or end not in self.graph:
            return None
        came_from: dict[str, str | None] = {start: None}
        queue = deque([start])
        while queue:
            node = queue.popleft()
            if node == end:
                path: list[str] = []
                step: str | None = node
                while step is not None:
                    path.append(step)
                    step = came_from[step]
                return path[::-1]
            for neighbour in self.graph[node]:
                if neighbour not in came_from:
                    came_from[neighbour] = node
                    queue.append(neighbour)
        return None

    # -- texts --------------------------------------------------------------------------------
    def candidates(self) -> dict[str, NavCandidate]:
        """The current viewpoint's navigable viewpoints."""
        return navigable_from(self.scan, self.viewpoint)

    def features(self) -> tuple[str, str]:
        """(feature, navigable) of the current viewpoint and heading."""
        opts = self.options
        return observation_block(
            self.heading_deg,
            self.elevation_deg,
            self.perception.percept(self.viewpoint),
            self.candidates(),
            use_relative_angle=opts.use_relative_angle,
            use_navigable=opts.use_navigable,
            wrap_headings=opts.wrap_headings,
        )

    def initial_observation(self) -> str:
        """The prompt's Initial Observation at the first step."""
        feature, navigable = self.features()
        return view_block(
            feature,
            navigable,
            self.heading_deg,
            self.elevation_deg,
            relative=self.options.use_relative_angle,
            listed=self.options.use_navigable,
        )

    def _moved_text(self, viewpoint: str, back_trace: bool) -> str:
        feature, navigable = self.features()
        relative, listed = self.options.use_relative_angle, self.options.use_navigable
        if relative and not listed:
            # The two tools word this case differently in the official code.
            return (
                f"\nCurrent Viewpoint:{viewpoint}\n{feature}"
                if back_trace
                else f'\nCurrent Viewpoint "{viewpoint}":\n{feature}'
            )
        return view_block(feature, navigable, self.heading_deg, self.elevation_deg, relative=relative, listed=listed)

    # -- moving -------------------------------------------------------------------------------
    def _walk(self, target: str) -> tuple[tuple[str, ...], str] | None:
        """Move to `target` (path walked, turn description), or None when the explored graph cannot reach it."""
        path = self.hop_path(self.viewpoint, target)
        if path is None:
            return None
        before = self.heading_deg
        cand = self.candidates().get(target)
        if cand is not None:  # an adjacent move faces the candidate; any other keeps the heading
            self.heading_deg, self.elevation_deg = cand.heading_deg, cand.elevation_deg
        self.viewpoint = target
        self._explore(target)
        turned = self.heading_deg - before
        turn = self.template.message(
            "turn",
            turned=turned,
            from_side=left_right(normalize_angle(before)),
            to_side=left_right(normalize_angle(self.heading_deg)),
        )
        return tuple(path[1:]), turn

    def action_maker(self, tool_input: str, chain_thought: str | None = None) -> ToolResult:
        """The official action_maker: walk to the viewpoint, or say the ID is not valid.

        With `chain_thought` (the tool-chain mode) the ID came from the tool's own model call and the
        reply carries that call's thought and the turn.
        """
        target = tool_input.strip(" ").strip('"').strip("'")
        walked = self._walk(target) if target in self.scan else None
        if walked is None:
            # An ID outside the scan (the official check); also one the explored graph cannot reach,
            # where the official code fails on an empty path.
            self.history.append(self.template.message("invalid_history", viewpoint=target))
            feature, navigable = self.features()
            text = self.template.message(
                "invalid_observation", viewpoint=target, choices=candidate_ids(self.candidates())
            )
            text += f"\n\tCurrent Viewpoint:\n{feature}"
            if self.options.use_navigable:
                text += f"\n\tNavigable Viewpoints:\n{navigable}"
            return ToolResult(text, refused=True)
        path, turn = walked
        percept = self.perception.percept(target)
        self.history.append(
            self.template.message("step_history", previous_action=turn, viewpoint=target, summary=percept.summary)
        )
        feature = self.features()[0]
        self.moves.append((target, feature))
        if chain_thought is not None:
            text = (
                f"\n\tAction_maker Thought:\n{chain_thought}\n\tAction_maker Action:\n{turn}"
                f"\n\tCurrent Viewpoint:\n{feature}\n\tNavigable Viewpoints:\n{self.navigable_for_chain()}"
            )
            return ToolResult(text, path, turn=turn)
        return ToolResult(self._moved_text(target, back_trace=False), path, turn=turn)

    def navigable_for_chain(self) -> str:
        """What the tool-chain texts print as navigable: the block, or the candidates' raw dict (radians)."""
        if self.options.use_navigable:
            return self.features()[1]
        raw = {
            c.viewpoint: {"heading": c.rel_heading_rad, "elevation": c.rel_elevation_rad, "distance": c.distance_m}
            for c in panorama_candidates(self.scan, self.viewpoint)
        }
        return str(raw)

    def visited_text(self) -> str:
        """The viewpoints moved to before the current one, with what each showed (official `get_his_viewpoints`)."""
        return "".join(
            f"Step {i + 1}. Viewpoint ID '{vp}':\n {feature}\n\n" for i, (vp, feature) in enumerate(self.moves[:-1])
        )

    def back_tracer(self, tool_input: str, chain_thought: str | None = None) -> ToolResult:
        """The official back_tracer: return to any viewpoint on the explored graph (`chain_thought`: as action_maker)."""
        target = tool_input.strip(" ").strip('"').strip("'")
        before_feature, before_navigable = self.features()
        walked = self._walk(target) if target in self.scan else None
        if walked is None:
            text = self.template.message("back_trace_invalid", viewpoint=target)
            text += f"\n\tCurrent Orientation:\n{orientation_text(self.heading_deg, self.elevation_deg)}"
            text += f"\n\tCurrent Viewpoint:\n{before_feature}"
            if self.options.use_navigable:
                text += f"\n\tNavigable Viewpoints:\n{before_navigable}"
            return ToolResult(text, refused=True)
        path, turn = walked
        percept = self.perception.percept(target)
        note = self.template.messages["back_trace_history"]
        self.history.append(
            self.template.message("step_history", previous_action=note, viewpoint=target, summary=percept.summary)
        )
        if chain_thought is not None:
            feature = self.features()[0]
            text = (
                f"\tBack_tracer Thought:\n{chain_thought}\n\tCurrent Viewpoint:\n{feature}"
                f"\n\tNavigable Viewpoints:\n{self.navigable_for_chain()}"
            )
            return ToolResult(text, path, turn=turn)
        return ToolResult(self._moved_text(target, back_trace=True), path, turn=turn)
