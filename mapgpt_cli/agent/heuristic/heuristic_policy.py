"""The decision rule: the state carried in New Planning, option scores, stopping and walking back."""

from __future__ import annotations

import re
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

from mapgpt_cli.agent.heuristic.instructions import (
    AROUND,
    DOWN,
    FORWARD,
    LEFT,
    RIGHT,
    UP,
    Clause,
    analyse_instruction,
    expand_rooms,
)
from mapgpt_cli.agent.heuristic.lexicon import ObjectName, object_names, scene_stems
from mapgpt_cli.agent.heuristic.prompt_reader import PromptOption, PromptView
from mapgpt_cli.agent.heuristic.tuning import (
    AVERAGE_MOVE_M,
    MAX_LANDMARK_HITS,
    MAX_REVERIE_MOVES,
    R2R_LANDMARK_EARLY,
    R2R_MAX_STAY,
    R2R_MIN_MOVES,
    REVERIE_PATIENCE,
    W_AROUND,
    W_CUE,
    W_FORWARD,
    W_GO_BACK,
    W_LANDMARK,
    W_LATER_LANDMARK,
    W_LEVEL,
    W_TARGET,
    W_UNEXPLORED,
)

# -- the state kept in New Planning ---------------------------------------------------

_STATE = re.compile(r"\[state: ([^\]]*)\]")


@dataclass(frozen=True)
class HeuristicState:
    """Progress carried from step to step through the plan text."""

    clause: int = 0  # index of the R2R clause being carried out
    goal: int | None = None  # place being walked back to
    target_at: int | None = None  # REVERIE: a visited place whose surroundings held the target and the room's landmarks
    maybe_at: int | None = None  # REVERIE: a visited place whose surroundings held the target only
    stay: int = 0  # R2R: moves made on the current clause without carrying out its direction

    _FIELDS = ("clause", "goal", "target_at", "maybe_at", "stay")

    def tag(self) -> str:
        def show(value: int | None) -> str:
            return "none" if value is None else str(value)

        return "[state: " + "; ".join(f"{name}={show(getattr(self, name))}" for name in self._FIELDS) + "]"

    @classmethod
    def read(cls, planning: str | None) -> HeuristicState | None:
        """The state tag of a previous plan, or None when there is none (first step, other planner)."""
        match = _STATE.search(planning or "")
        if match is None:
            return None
        values: dict[str, int | None] = {}
        for part in match.group(1).split(";"):
            key, _, value = part.strip().partition("=")
            if key in cls._FIELDS:
                values[key] = int(value) if value.isdigit() else None
        return cls(clause=values.pop("clause", None) or 0, stay=values.pop("stay", None) or 0, **values)


# -- deciding -------------------------------------------------------------------------


@dataclass(frozen=True)
class PickedOption:
    """The option picked and why, for the reply's Thought."""

    option: PromptOption
    reason: str
    state: HeuristicState
    distance_m: float | None = None


def _concept(direction: str | None) -> str | None:
    """'turn left' -> left, 'go forward' -> forward, 'go up' -> up, 'go' (a jump) -> None."""
    if direction is None:
        return None
    for cue in (LEFT, RIGHT, FORWARD, AROUND, UP, DOWN):
        if direction.endswith(cue):
            return cue
    return None


def _matches(names: Sequence[ObjectName], stems: frozenset[str] | set[str], *, head_only: bool = False) -> set[str]:
    """The stems of `stems` that the names show (by head noun, or any word of the name)."""
    hits: set[str] = set()
    for name in names:
        if head_only:
            if name.head is not None and name.head in stems:
                hits.add(name.head)
        else:
            hits |= name.stems & stems
    return hits


def _shortest_hops(graph: Mapping[int, set[int]], source: int) -> tuple[dict[int, int], dict[int, int]]:
    """Breadth-first hop counts from `source` and each place's predecessor (ties to the lower id)."""
    hops, previous = {source: 0}, {}
    queue = deque([source])
    while queue:
        here = queue.popleft()
        for nxt in sorted(graph.get(here, ())):
            if nxt not in hops:
                hops[nxt] = hops[here] + 1
                previous[nxt] = here
                queue.append(nxt)
    return hops, previous


def _first_step_towards(view: PromptView, goal: int) -> PromptOption | None:
    """The option that starts the shortest known route from here to `goal` (a jump option straight to it first)."""
    for option in view.options:
        if option.place_id == goal:
            return option
    hops, previous = _shortest_hops(view.known_graph(), view.here)
    if goal not in hops:
        return None
    node = goal
    while previous.get(node) is not None and previous[node] != view.here:
        node = previous[node]
    return next((o for o in view.options if o.place_id == node and not o.via), None)


class HeuristicPolicy:
    """The decision rule for one prompt; pure: the same prompt always gives the same choice."""

    def __init__(self, view: PromptView) -> None:
        self.view = view
        self.plan = analyse_instruction(view.instruction, view.dataset)
        self.reverie = view.dataset == "reverie"
        previous = HeuristicState.read(view.previous_planning)
        if previous is None:
            # No plan to read (first step, or planning switched off): progress from the moves so far.
            previous = HeuristicState(clause=min(view.moves, max(len(self.plan.clauses) - 1, 0)))
        self.state = previous
        self.here_names = self._current_names()

    # -- evidence -------------------------------------------------------------------
    def _current_names(self) -> list[ObjectName]:
        """Objects seen around the current place: its surroundings (REVERIE) or its options' views."""
        names: list[ObjectName] = []
        if self.view.surroundings:
            names += [ObjectName.parse(n) for n in self.view.surroundings.split(",") if n.strip()]
        for option in self.view.options:
            if not option.via:
                names += object_names(option.description)
        return names

    def _target_in_view(self) -> bool:
        if not self.plan.target or not self.view.surroundings:
            return False
        names = [ObjectName.parse(n) for n in self.view.surroundings.split(",") if n.strip()]
        return bool(_matches(names, self.plan.target, head_only=True))

    def current_clause(self) -> Clause | None:
        """The R2R clause being carried out (None for an instruction without words)."""
        clauses = self.plan.clauses
        if not clauses:
            return None
        return clauses[min(self.state.clause, len(clauses) - 1)]

    def option_score(self, option: PromptOption) -> tuple[float, list[str]]:
        """How promising moving to this option is, with the reasons that count."""
        view, plan = self.view, self.plan
        score, why = 0.0, []
        names = object_names(option.description)
        words = expand_rooms(scene_stems(option.description))
        if option.place_id not in view.visited:
            score += W_UNEXPLORED
        else:
            why.append("already visited")
            if len(view.trajectory) > 1 and option.place_id == view.trajectory[-2]:
                score -= W_GO_BACK
        if self.reverie and plan.target:
            hit = _matches(names, plan.target, head_only=True) | (words & plan.target)
            if hit:
                score += W_TARGET
                why.append(f"shows {', '.join(sorted(hit))}")
        landmarks = plan.landmarks
        clause = None if self.reverie else self.current_clause()
        if clause is not None:
            near = _matches(names, clause.landmarks) | (words & clause.landmarks)
            if near:
                score += W_LANDMARK * len(near)
                why.append(f"shows {', '.join(sorted(near))} from the current step")
            later = (_matches(names, landmarks) | (words & landmarks)) - near
            if later:
                score += W_LATER_LANDMARK * len(later)
        elif landmarks:
            near = _matches(names, landmarks) | (words & landmarks)
            if near:
                score += W_LANDMARK * min(len(near), MAX_LANDMARK_HITS)
                why.append(f"shows {', '.join(sorted(near))}")
        concept = _concept(option.direction)
        cue = clause.cue if clause is not None else None
        if cue is not None and concept == cue:
            score += W_CUE
            why.append(f"goes {cue} as the instruction says")
        elif cue in (UP, DOWN) and concept in (FORWARD, LEFT, RIGHT):
            score -= 0.5 * W_CUE
        if concept == FORWARD and cue in (None, FORWARD):
            score += W_FORWARD
        if concept == AROUND and cue != AROUND:
            score -= W_AROUND
        if concept in (UP, DOWN) and cue not in (UP, DOWN):
            # Floors change only when asked to (REVERIE: when the instruction names another level).
            if plan.level_cue is None or plan.level_cue != concept:
                score -= W_LEVEL
            else:
                score += 0.5 * W_LEVEL
        return score, why

    # -- the rule ---------------------------------------------------------------------
    def decide(self) -> PickedOption:
        view, state = self.view, self.state
        stop = view.stop_option
        moves = [o for o in view.options if not o.is_stop and o.place_id is not None]
        if not moves:
            # Only stop is offered, or no move could be read: the first option is the honest answer.
            fallback = stop if stop is not None else view.options[0]
            return PickedOption(fallback, "there is nowhere else to go", state)
        if self.reverie:
            return self._decide_reverie(stop, moves)
        return self._decide_r2r(stop, moves)

    def _best(self, moves: Sequence[PromptOption]) -> tuple[PromptOption, float, list[str]]:
        scored = [(self.option_score(o), k, o) for k, o in enumerate(moves)]
        (score, why), _, option = max(scored, key=lambda item: (item[0][0], -item[1]))
        return option, score, why

    def _backtrack(self, stems: frozenset[str], head_only: bool) -> PickedOption | None:
        """Head back towards the best supplementary place: matching objects first, then the nearest."""
        view, state = self.view, self.state
        if state.goal is not None and state.goal in view.supplementary:
            option = _first_step_towards(view, state.goal)
            if option is not None:
                return PickedOption(option, f"keep walking back to Place {state.goal}", state)
        hops, _ = _shortest_hops(view.known_graph(), view.here)
        ranked = []
        for place, description in view.supplementary.items():
            if place not in hops:
                continue
            names = object_names(description)
            hits = _matches(names, stems, head_only=head_only) if stems else set()
            ranked.append((-len(hits), hops[place], -place, place))
        for *_, place in sorted(ranked):
            option = _first_step_towards(view, place)
            if option is not None:
                new_state = replace(state, goal=place)
                return PickedOption(
                    option, f"every place nearby is explored, so walk back towards Place {place}", new_state
                )
        return None

    def _decide_reverie(self, stop: PromptOption | None, moves: Sequence[PromptOption]) -> PickedOption:
        view, state, plan = self.view, self.state, self.plan
        if self._target_in_view():
            # A target without the room's landmarks is often another object of the same name.
            in_room = not plan.landmarks or bool(_matches(self.here_names, plan.landmarks))
            if in_room:
                state = replace(state, target_at=view.here)
            elif state.maybe_at is None:
                state = replace(state, maybe_at=view.here)
            if stop is not None and (in_room or view.moves >= REVERIE_PATIENCE):
                reason = "the target is among the surroundings" + (
                    "" if in_room else ", and I have searched long enough"
                )
                return PickedOption(stop, reason, replace(state, goal=None))
        known = state.target_at
        if known is None and view.moves >= REVERIE_PATIENCE:
            known = state.maybe_at
        if stop is not None and known is not None and known != view.here:
            option = _first_step_towards(view, known)
            if option is not None:
                return PickedOption(option, f"the target was seen at Place {known}; go back there", state)
        if stop is not None and view.moves >= MAX_REVERIE_MOVES:
            return PickedOption(stop, "searched long enough", state)
        best, score, why = self._best(moves)
        if best.place_id in view.visited:
            back = self._backtrack(plan.target, head_only=True)
            if back is not None:
                return back
        goal = state.goal if state.goal in view.supplementary and best.place_id != state.goal else None
        return PickedOption(best, "; ".join(why) or "it leads to a place not explored yet", replace(state, goal=goal))

    def _decide_r2r(self, stop: PromptOption | None, moves: Sequence[PromptOption]) -> PickedOption:
        view, state, plan = self.view, self.state, self.plan
        budget = plan.estimated_moves if plan.estimated_moves is not None else R2R_MIN_MOVES
        remaining_m = AVERAGE_MOVE_M * max(budget - view.moves, 0)
        if stop is not None:
            if view.moves >= budget:
                return PickedOption(stop, f"{view.moves} moves made, about as long as the route", state, 0.0)
            goal_seen = _matches(self.here_names, plan.goal_landmarks)
            near_end = view.moves >= budget - R2R_LANDMARK_EARLY and state.clause >= len(plan.clauses) - 2
            if goal_seen and near_end:
                return PickedOption(stop, f"the final landmark ({', '.join(sorted(goal_seen))}) is here", state, 0.0)
        best, _, why = self._best(moves)
        if best.place_id in view.visited:
            back = self._backtrack(plan.landmarks, head_only=False)
            if back is not None:
                return replace(back, distance_m=remaining_m)
        # A clause with a direction is done once a move went that way (or after R2R_MAX_STAY tries).
        clause = self.current_clause()
        done = clause is None or clause.cue is None or _concept(best.direction) == clause.cue
        last = max(len(plan.clauses) - 1, 0)
        nxt = min(last, state.clause + 1) if done or state.stay >= R2R_MAX_STAY else state.clause
        new_state = replace(state, clause=nxt, goal=None, stay=state.stay + 1 if nxt == state.clause else 0)
        reason = "; ".join(why) or "nothing stands out, so keep going"
        return PickedOption(best, reason, new_state, max(remaining_m - AVERAGE_MOVE_M, 0.0))
