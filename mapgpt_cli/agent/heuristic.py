"""`--llm heuristic`: a deterministic agent that answers MapGPT's prompts without a model.

It is a chat backend: it reads only the request's messages (so it proves the prompt carries
enough to navigate), and replies in the format an LLM would ("Thought: ...\nNew Planning:
...\nAction: B", or a JSON object when the request asks for one). Per step it
1. reads the prompt back: instruction, history, trajectory, map, supplementary places,
   surroundings, previous planning and the lettered options;
2. reads the instruction: clauses with their direction cues and landmarks (R2R), or the
   target object and where it is (REVERIE), matched against the object names the prompt shows;
3. stops when the target is in view (REVERIE) or the route looks done (R2R), else scores each
   option (landmarks, direction, unexplored places first, going back penalised) and, when no
   unexplored option remains, walks the map back towards the most promising supplementary place.
Its progress (clause, backtracking goal, where the target was seen) is written into New
Planning as a `[state: ...]` tag and read back at the next step.
"""

from __future__ import annotations

import json
import re
import time
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from mapgpt_cli.agent.mapgpt import MapGPTAgent, MapGPTConfig
from mapgpt_cli.llm.client import ChatRequest, ChatResponse
from mapgpt_cli.llm.messages import message_text

MODEL_NAME = "heuristic"

# -- tuning (chosen on the val_seen splits; val_unseen is kept for measuring) -------------

# Score weights: unexplored places dominate, then what the place shows, then the direction.
W_UNEXPLORED = 10.0
W_GO_BACK = 3.0
W_TARGET = 8.0
W_LANDMARK = 1.5  # per landmark of the current clause (R2R) or of the target's whereabouts (REVERIE)
W_LATER_LANDMARK = 0.45  # R2R: per landmark of another clause
MAX_LANDMARK_HITS = 3  # REVERIE: a cluttered view counts no more than this many landmarks
W_CUE = 2.0
W_FORWARD = 1.0
W_AROUND = 1.5
W_LEVEL = 2.5
AVERAGE_MOVE_M = 2.0  # R2R: about 10 m in about 5 moves
MAX_REVERIE_MOVES = 12
REVERIE_PATIENCE = 8  # moves after which a target outside its room is accepted
R2R_MIN_MOVES, R2R_MAX_MOVES = 4, 6
R2R_BASE_MOVES = 4.8
R2R_MOVES_PER_CLAUSE = 0.1
R2R_MAX_STAY = 2  # moves a clause may take before its direction is given up
R2R_LANDMARK_EARLY = 1  # a final landmark in view may end the route this many moves early

# -- words ----------------------------------------------------------------------------

_IRREGULAR = {
    "stairs": "stair",
    "staircase": "stair",
    "stairway": "stair",
    "stairwell": "stair",
    "steps": "stair",
    "step": "stair",
    "upstairs": "stair",
    "downstairs": "stair",
    "shelves": "shelf",
    "doors": "door",
    "doorway": "door",
    "doorways": "door",
    "archway": "door",
    "entrance": "door",
    "entryway": "door",
    "fridge": "refrigerator",
    "sofa": "couch",
    "sofas": "couch",
    "couches": "couch",
    "television": "tv",
    "painting": "picture",
    "paintings": "picture",
    "photo": "picture",
    "photos": "picture",
    "artwork": "picture",
    "portrait": "picture",
    "carpet": "rug",
    "tub": "bathtub",
    "washbasin": "sink",
    "countertop": "counter",
    "trashcan": "trash",
    "windows": "window",
    "windowframe": "window",
    "lamps": "lamp",
    "bannister": "railing",
    "banister": "railing",
    "handrail": "railing",
    "cushions": "pillow",
    "cushion": "pillow",
    "armchair": "chair",
    "armchairs": "chair",
    "highchair": "chair",
    "toiletries": "toiletry",
}

# Two-word names written as one word in instructions.
_COMPOUNDS = {"trash can": "trashcan", "night stand": "nightstand", "book shelf": "bookshelf"}

# Words that never name a landmark: function words, directions, motion verbs, vague places.
_STOP = frozenset(
    """
    a an the and or but then to of on in into onto at by for from with without through thru past over under
    up down out off across along around toward towards near next beside between behind before after until till
    once when while where which that this these those there here it its is are be been being will would you
    your yourself me my we us our i one two three four five first second third last other another each every
    all some any few both just very slightly slight little bit far again also so as than too not no yes
    left right straight forward ahead back backward backwards front side end top bottom middle center centre
    corner way area room rooms space level floor floors wall walls ceiling house home place spot inside outside
    walk walking go going head heading proceed continue keep turn turning take make move moving enter entering
    exit exiting leave leaving pass passing passed reach reaching stop stopping wait waiting stand standing
    stay face facing follow get come see find look use flight hall hallway corridor way path
    big small large little long short tall wide open opened closed half full new old many
    left's righthand lefthand degrees degree feet foot meters metres immediately directly just quickly
    w unknown object objects thing things stuff behind hanging located sitting lying set
    """.split()
)

# Rooms named in instructions and object names that suggest them (stems).
_ROOM_OBJECTS: dict[str, tuple[str, ...]] = {
    "bedroom": ("bed", "pillow", "nightstand", "headboard", "dresser", "bedpost", "wardrobe"),
    "bathroom": ("toilet", "sink", "bathtub", "shower", "towel", "toiletry", "bath", "faucet"),
    "restroom": ("toilet", "sink", "towel"),
    "washroom": ("toilet", "sink", "towel"),
    "toilet": ("toilet", "sink", "towel"),
    "kitchen": ("kitchen", "stove", "oven", "refrigerator", "counter", "island", "microwave", "dishwasher"),
    "dining": ("dining", "chandelier"),
    "living": ("couch", "fireplace", "tv", "coffee", "ottoman"),
    "lounge": ("couch", "fireplace", "tv", "coffee", "ottoman"),
    "family": ("couch", "fireplace", "tv", "coffee"),
    "tv": ("tv", "couch"),
    "office": ("desk", "computer", "bookshelf", "monitor"),
    "study": ("desk", "bookshelf", "book"),
    "library": ("bookshelf", "book"),
    "laundry": ("washing", "dryer", "laundry"),
    "gym": ("treadmill", "gym", "exercise", "weight"),
    "workout": ("treadmill", "gym", "exercise", "weight"),
    "closet": ("closet", "hanger", "clothes", "coat"),
    "stair": ("stair", "railing"),
    "balcony": ("railing",),
    "garage": ("car",),
    "spa": ("massage",),
}


def stem(word: str) -> str:
    """A crude singular stem with a few synonyms folded together ('stairs' -> 'stair', 'fridge' -> 'refrigerator')."""
    word = word.lower()
    if word in _IRREGULAR:
        return _IRREGULAR[word]
    if len(word) > 4 and word.endswith("ies"):
        return word[:-3] + "y"
    if len(word) > 4 and word.endswith(("ches", "shes", "sses", "xes")):
        return word[:-2]
    if len(word) > 3 and word.endswith("s") and not word.endswith(("ss", "us", "is")):
        return _IRREGULAR.get(word[:-1], word[:-1])
    return word


def content_stems(text: str) -> list[str]:
    """Stems of the words of `text` that could name a landmark, in order."""
    return [stem(w) for w in re.findall(r"[a-z]+", text.lower()) if w not in _STOP and len(w) > 1]


@dataclass(frozen=True)
class ObjectName:
    """An object name shown in the prompt ('kitchen cabinet'): its stems and its head noun."""

    text: str
    stems: frozenset[str]
    head: str | None

    @classmethod
    def parse(cls, text: str) -> ObjectName:
        main = text.split("/")[0]  # 'shelf /w clutter': the part before the slash is the object
        main_stems = content_stems(_COMPOUNDS.get(" ".join(main.split()).lower(), main))
        return cls(text, frozenset(content_stems(text)), main_stems[-1] if main_stems else None)


def object_names(description: str | None) -> list[ObjectName]:
    """The object names of a text observation ('{scene}, which also includes {objects}')."""
    if not description:
        return []
    _, sep, names = description.partition("includes ")
    if not sep:
        return []
    return [ObjectName.parse(n) for n in names.split(",") if n.strip()]


def scene_stems(description: str | None) -> set[str]:
    """Stems of a caption's scene half (empty when the observation has no caption)."""
    if not description or description.startswith("a view which includes") or description.startswith("no description"):
        return set()
    scene = description.split(", which also includes")[0]
    return set(content_stems(scene))


# -- reading the prompt ---------------------------------------------------------------


@dataclass(frozen=True)
class PromptOption:
    """One lettered option as the prompt shows it."""

    label: str
    text: str
    is_stop: bool = False
    direction: str | None = None  # "turn left", "go forward", ..., "go" for a planning jump
    place_id: int | None = None  # None for stop, and for a move whose text could not be read
    via: tuple[int, ...] = ()
    description: str | None = None


@dataclass(frozen=True)
class PastStep:
    """One History entry: the action's direction, the place it led to and the places passed on the way."""

    step: int
    direction: str
    place_id: int
    via: tuple[int, ...]
    description: str | None


@dataclass(frozen=True)
class PromptView:
    """Everything the heuristic uses, read back from the prompt's text."""

    dataset: str  # "r2r" or "reverie"
    instruction: str
    step: int
    options: tuple[PromptOption, ...]
    history: tuple[PastStep, ...] = ()
    trajectory: tuple[int, ...] = (0,)
    connections: Mapping[int, tuple[int, ...]] = field(default_factory=dict)
    supplementary: Mapping[int, str | None] = field(default_factory=dict)
    surroundings: str | None = None
    previous_planning: str | None = None
    has_planning: bool = False

    @property
    def here(self) -> int:
        return self.trajectory[-1]

    @property
    def visited(self) -> set[int]:
        return set(self.trajectory)

    @property
    def moves(self) -> int:
        """How many places the agent has moved through (a planning jump counts each place on its way)."""
        return len(self.trajectory) - 1

    @property
    def stop_option(self) -> PromptOption | None:
        return next((o for o in self.options if o.is_stop), None)

    def known_graph(self) -> dict[int, set[int]]:
        """Undirected adjacency from the Map lines, with the options' places joined to the current place."""
        graph: dict[int, set[int]] = {}
        for a, nbrs in self.connections.items():
            for b in nbrs:
                graph.setdefault(a, set()).add(b)
                graph.setdefault(b, set()).add(a)
        for option in self.options:
            if option.place_id is not None and not option.via:
                graph.setdefault(self.here, set()).add(option.place_id)
                graph.setdefault(option.place_id, set()).add(self.here)
        return graph


_HEADERS = (
    ("instruction", "Instruction:"),
    ("history", "History:"),
    ("trajectory", "Trajectory:"),
    ("map", "Map:"),
    ("supplementary", "Supplementary Info:"),
    ("surroundings", "Surroundings:"),
    ("previous_planning", "Previous Planning:"),
    ("options", "Action options (step"),
)
_OPTION_LINE = re.compile(r"^([A-Z]{1,3})\. (.*)$")
_MOVE_TEXT = re.compile(
    r"^(?P<dir>[a-z ]+?) to Place (?P<place>\d+)(?: via Places? (?P<via>\d+(?:, \d+)*))?"
    r"(?::\s?(?P<desc>.*)|, which is corresponding to Image \d+)?$"
)
_HISTORY_STEP = re.compile(r"(?:^|, )step (\d+): ([a-z ]+?) to Place (\d+)(?: via Places? (\d+(?:, \d+)*))?")
_CONNECTION = re.compile(r"^Place (\d+) is connected with Places? (\d+(?:, \d+)*)$")
_SUPPLEMENTARY = re.compile(r"^Place (\d+)(?:: (.*)|, which is corresponding to Image \d+)?$")
_STEP_NUMBER = re.compile(r"^Action options \(step (\d+)\):", re.M)


def _sections(user_text: str) -> dict[str, str]:
    """Section name -> its text, splitting at the headers that start a line."""
    marks: list[tuple[int, int, str]] = []
    for name, header in _HEADERS:
        match = re.search(r"(?m)^" + re.escape(header), user_text)
        if match:
            marks.append((match.start(), match.end(), name))
    marks.sort()
    out: dict[str, str] = {}
    for k, (_, end, name) in enumerate(marks):
        stop = marks[k + 1][0] if k + 1 < len(marks) else len(user_text)
        out[name] = user_text[end:stop].strip()
    return out


def _parse_option(label: str, text: str) -> PromptOption:
    if text.strip().lower() == "stop":
        return PromptOption(label=label, text=text, is_stop=True)
    match = _MOVE_TEXT.match(text.strip())
    if match is None:
        return PromptOption(label=label, text=text)
    via = tuple(int(v) for v in match.group("via").split(", ")) if match.group("via") else ()
    return PromptOption(
        label=label,
        text=text,
        direction=match.group("dir").strip(),
        place_id=int(match.group("place")),
        via=via,
        description=match.group("desc"),
    )


def _parse_history(text: str) -> tuple[PastStep, ...]:
    matches = list(_HISTORY_STEP.finditer(text))
    steps = []
    for k, match in enumerate(matches):
        end = matches[k + 1].start() if k + 1 < len(matches) else len(text)
        rest = text[match.end() : end]
        description = rest[2:].strip() if rest.startswith(": ") else None
        via = tuple(int(v) for v in match.group(4).split(", ")) if match.group(4) else ()
        steps.append(PastStep(int(match.group(1)), match.group(2).strip(), int(match.group(3)), via, description))
    return tuple(steps)


def read_prompt(messages: Sequence[Mapping[str, Any]]) -> PromptView:
    """Read a MapGPT prompt (system + user message) back into its parts."""
    system = message_text(messages[0].get("content")) if messages else ""
    user = message_text(messages[-1].get("content")) if messages else ""
    sections = _sections(user)
    step_match = _STEP_NUMBER.search(user)
    options = []
    for line in sections.get("options", "").splitlines():
        match = _OPTION_LINE.match(line.strip())
        if match:
            options.append(_parse_option(match.group(1), match.group(2)))
    history = _parse_history(sections.get("history", ""))
    if "trajectory" in sections:
        trajectory = tuple(int(t) for t in re.findall(r"\d+", sections["trajectory"])) or (0,)
    else:
        # Without a map the history is the only record of where the agent has been.
        trajectory = (0, *(place for s in history for place in (*s.via, s.place_id)))
    connections: dict[int, tuple[int, ...]] = {}
    for line in sections.get("map", "").splitlines():
        match = _CONNECTION.match(line.strip())
        if match:
            connections[int(match.group(1))] = tuple(int(v) for v in match.group(2).split(", "))
    supplementary: dict[int, str | None] = {}
    for line in sections.get("supplementary", "").splitlines():
        match = _SUPPLEMENTARY.match(line.strip())
        if match:
            supplementary[int(match.group(1))] = match.group(2)
    reverie = "surroundings" in sections or "target object" in system
    return PromptView(
        dataset="reverie" if reverie else "r2r",
        instruction=sections.get("instruction", ""),
        step=int(step_match.group(1)) if step_match else len(history),
        options=tuple(options),
        history=history,
        trajectory=trajectory,
        connections=connections,
        supplementary=supplementary,
        surroundings=sections.get("surroundings"),
        previous_planning=sections.get("previous_planning"),
        has_planning="previous_planning" in sections,
    )


# -- reading the instruction ----------------------------------------------------------

LEFT, RIGHT, FORWARD, AROUND, UP, DOWN = "left", "right", "forward", "around", "up", "down"
_STAIR_WORDS = r"(?:stair\w*|steps?|flights?|staircase|landing)"
# "turn left", "make a left", "veer slightly right" and a clause ending on a side ("the room on the left")
# ask for a direction; "the door on your left by the stairs" only places a landmark.
_TURN_VERB = (
    r"\b(?:turn|go|make|take|veer|bear|head|hang|walk|step|keep|move|stay|swing|curve|pivot|exit)\w*\s+"
    r"(?:a\s+|to\s+(?:the|your)\s+|slightly\s+|slight\s+|sharp\s+|hard\s+)?"
)
_CUES: tuple[tuple[str, re.Pattern[str]], ...] = (
    (
        AROUND,
        re.compile(
            r"\b(?:turn(?:ing)? (?:all the way )?around|turn back|about[- ]face|180|u[- ]turn|opposite direction)\b"
        ),
    ),
    (
        UP,
        re.compile(
            r"\b(?:upstairs|up (?:the |a |one |two |few |some |\w+ )?" + _STAIR_WORDS + r"|climb\w*|ascend\w*)\b"
        ),
    ),
    (
        DOWN,
        re.compile(r"\b(?:downstairs|down (?:the |a |one |two |few |some |\w+ )?" + _STAIR_WORDS + r"|descend\w*)\b"),
    ),
    (LEFT, re.compile(_TURN_VERB + r"left\b|\bleft turn\b|\bleft$")),
    (RIGHT, re.compile(_TURN_VERB + r"right\b|\bright turn\b|\bright$")),
    (FORWARD, re.compile(r"\b(?:straight|forward|ahead|continue)\b")),
)
_STOP_WORDS_RE = re.compile(r"\b(?:stop|wait|stand|halt|stay)\b")
# Clause boundaries: punctuation and the connectives that begin a new instruction step.
_CLAUSE_SPLIT = re.compile(
    r"[.;!?,]|\band then\b|\bthen\b"
    r"|\band\b(?= (?:turn|walk|go|head|take|make|stop|wait|enter|exit|continue|proceed|climb|follow|pass|keep|veer|bear|stand))"
)

# REVERIE: the verb that starts the task on the object, after the "go to the room" part.
_TASK_VERBS = frozenset(
    """
    bring take pick grab get fetch carry clean wipe dust polish scrub wash rinse dry sweep mop vacuum tidy
    straighten organize organise arrange rearrange fold fluff flip turn switch open close shut push pull move
    lift raise lower empty remove replace put place set hang adjust fix tighten check look inspect examine
    observe find touch sit lie lay water spray extinguish light smash throw roll use unplug plug knock ring
    play read spin rotate tilt count unlock lock shake feed fill iron make pat press reposition
    photograph measure hold collect gather retrieve deliver stack sort plump
    """.split()
)
_TARGET_END = re.compile(
    r"\b(?:on|in|at|from|next|near|nearest|closest|beside|besides|by|under|underneath|above|below|behind|with|inside|"
    r"to|that|which|who|located|sitting|standing|hanging|across|along|against|between|off of|facing|opposite|so|"
    r"for|into|onto|over|where|whose|is|are|of)\b"
)
_TARGET_SKIP = frozenset("me us him her them it all any some".split())
_PARTICLES = frozenset("up off out on down in away over back me us the a an".split())
_PART_WORDS = frozenset("top side front back bottom edge surface middle inside contents lid door handle corner".split())


@dataclass(frozen=True)
class Clause:
    """One step of an R2R instruction: its words, the direction it asks for and the landmark stems it names."""

    text: str
    cue: str | None
    landmarks: frozenset[str]
    is_stop: bool


@dataclass(frozen=True)
class InstructionPlan:
    """What the heuristic takes from the instruction."""

    clauses: tuple[Clause, ...]
    target: frozenset[str]  # REVERIE: stems of the target object (empty for R2R)
    landmarks: frozenset[str]  # every landmark stem, rooms expanded to the objects they suggest
    goal_landmarks: frozenset[str]  # R2R: the landmarks of the last clauses, where the route ends
    estimated_moves: int | None  # R2R: moves after which to stop; None for REVERIE (it stops on the target)
    level_cue: str | None  # "up" / "down" when the instruction sends the agent to another floor


def _expand_rooms(stems: Iterable[str]) -> set[str]:
    out: set[str] = set()
    for s in stems:
        out.add(s)
        out.update(_ROOM_OBJECTS.get(s, ()))
    return out


def direction_cue(text: str) -> str | None:
    """The first direction the text asks for, in the order of the cue table (around before left, ...)."""
    lowered = text.lower()
    best: tuple[int, str] | None = None
    for cue, pattern in _CUES:
        match = pattern.search(lowered)
        if match and (best is None or match.start() < best[0]):
            best = (match.start(), cue)
    return best[1] if best else None


def split_clauses(instruction: str) -> list[Clause]:
    """R2R clauses in order, each with its direction cue and landmarks; empty pieces are dropped."""
    clauses: list[Clause] = []
    for piece in _CLAUSE_SPLIT.split(instruction):
        text = " ".join(piece.split())
        if not re.search(r"[a-zA-Z]", text):
            continue
        lowered = text.lower()
        clauses.append(
            Clause(
                text=text,
                cue=direction_cue(lowered),
                landmarks=frozenset(_expand_rooms(content_stems(lowered))),
                is_stop=bool(_STOP_WORDS_RE.search(lowered)),
            )
        )
    return clauses


def _object_phrase(words: Sequence[str]) -> list[str]:
    """Stems of the noun phrase at the start of `words`, up to a preposition or a relative clause."""
    first = 0
    while first < len(words) and words[first] in _PARTICLES:
        first += 1  # "turn on the lamp", "bring me the towel"
    stems: list[str] = []
    for k in range(first, len(words)):
        word, nxt = words[k], words[k + 1] if k + 1 < len(words) else ""
        if word == "of" and stems and stems[-1] in _PART_WORDS:
            stems = []  # "the top of the side table": the object comes after "of"
            continue
        if word == "and" and nxt not in _TASK_VERBS and nxt not in ("then", "go", "come", "return"):
            continue  # "the black and white pillow"
        if word == "and" or _TARGET_END.fullmatch(word):
            break
        if word in _TARGET_SKIP or (word in _STOP and word not in _PART_WORDS) or len(word) < 2:
            continue
        stems.append(word if word in _PART_WORDS else stem(word))
    return stems


def target_stems(instruction: str) -> frozenset[str]:
    """REVERIE: the target object's stems ('... and polish the candle on the right' -> {'candle'}).

    The object of the last task verb that names one ('bring it to me' names none); without a
    task verb, every content word of the instruction.
    """
    words = re.findall(r"[a-z]+", instruction.lower())
    found: list[str] = []
    for k, word in enumerate(words):
        if word not in _TASK_VERBS or not (k == 0 or words[k - 1] in ("and", "then", "please", "to")):
            continue
        if word == "turn" and k + 1 < len(words) and words[k + 1] in ("left", "right", "around"):
            continue
        phrase = _object_phrase(words[k + 1 :])
        if phrase:
            found = phrase
    return frozenset(found) if found else frozenset(content_stems(instruction))


def analyse_instruction(instruction: str, dataset: str) -> InstructionPlan:
    """Clauses, target, landmarks and a move budget for one instruction."""
    clauses = tuple(split_clauses(instruction))
    lowered = instruction.lower()
    level = UP if re.search(_CUES[1][1], lowered) else DOWN if re.search(_CUES[2][1], lowered) else None
    if dataset == "reverie":
        target = target_stems(instruction)
        location = set(content_stems(lowered)) - target
        return InstructionPlan(
            clauses=clauses,
            target=target,
            landmarks=frozenset(_expand_rooms(location)),
            goal_landmarks=frozenset(),
            estimated_moves=None,
            level_cue=level,
        )
    landmarks: set[str] = set()
    for clause in clauses:
        landmarks |= clause.landmarks
    goal: set[str] = set().union(*(c.landmarks for c in clauses[-2:]))
    movement = sum(1 for c in clauses if not (c.is_stop and c.cue is None))
    # R2R paths take 4 to 6 moves; longer instructions lean to the longer ones.
    estimated = max(R2R_MIN_MOVES, min(R2R_MAX_MOVES, round(R2R_BASE_MOVES + R2R_MOVES_PER_CLAUSE * movement)))
    return InstructionPlan(clauses, frozenset(), frozenset(landmarks), frozenset(goal), estimated, level)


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
class Choice:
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
        words = _expand_rooms(scene_stems(option.description))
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
    def decide(self) -> Choice:
        view, state = self.view, self.state
        stop = view.stop_option
        moves = [o for o in view.options if not o.is_stop and o.place_id is not None]
        if not moves:
            # Only stop is offered, or no move could be read: the first option is the honest answer.
            fallback = stop if stop is not None else view.options[0]
            return Choice(fallback, "there is nowhere else to go", state)
        if self.reverie:
            return self._decide_reverie(stop, moves)
        return self._decide_r2r(stop, moves)

    def _best(self, moves: Sequence[PromptOption]) -> tuple[PromptOption, float, list[str]]:
        scored = [(self.option_score(o), k, o) for k, o in enumerate(moves)]
        (score, why), _, option = max(scored, key=lambda item: (item[0][0], -item[1]))
        return option, score, why

    def _backtrack(self, stems: frozenset[str], head_only: bool) -> Choice | None:
        """Head back towards the best supplementary place: matching objects first, then the nearest."""
        view, state = self.view, self.state
        if state.goal is not None and state.goal in view.supplementary:
            option = _first_step_towards(view, state.goal)
            if option is not None:
                return Choice(option, f"keep walking back to Place {state.goal}", state)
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
                return Choice(option, f"every place nearby is explored, so walk back towards Place {place}", new_state)
        return None

    def _decide_reverie(self, stop: PromptOption | None, moves: Sequence[PromptOption]) -> Choice:
        view, state, plan = self.view, self.state, self.plan
        if self._target_in_view():
            # A target without the room's landmarks is often another object of the same name.
            in_room = not plan.landmarks or bool(_matches(self.here_names, plan.landmarks))
            if in_room:
                state = replace(state, target_at=view.here)
            elif state.maybe_at is None:
                state = replace(state, maybe_at=view.here)
            if stop is not None and (in_room or view.moves >= REVERIE_PATIENCE):
                why = "the target is among the surroundings" + ("" if in_room else ", and I have searched long enough")
                return Choice(stop, why, replace(state, goal=None))
        known = state.target_at
        if known is None and view.moves >= REVERIE_PATIENCE:
            known = state.maybe_at
        if stop is not None and known is not None and known != view.here:
            option = _first_step_towards(view, known)
            if option is not None:
                return Choice(option, f"the target was seen at Place {known}; go back there", state)
        if stop is not None and view.moves >= MAX_REVERIE_MOVES:
            return Choice(stop, "searched long enough", state)
        best, score, why = self._best(moves)
        if best.place_id in view.visited:
            back = self._backtrack(plan.target, head_only=True)
            if back is not None:
                return back
        goal = state.goal if state.goal in view.supplementary and best.place_id != state.goal else None
        return Choice(best, "; ".join(why) or "it leads to a place not explored yet", replace(state, goal=goal))

    def _decide_r2r(self, stop: PromptOption | None, moves: Sequence[PromptOption]) -> Choice:
        view, state, plan = self.view, self.state, self.plan
        budget = plan.estimated_moves if plan.estimated_moves is not None else R2R_MIN_MOVES
        remaining_m = AVERAGE_MOVE_M * max(budget - view.moves, 0)
        if stop is not None:
            if view.moves >= budget:
                return Choice(stop, f"{view.moves} moves made, about as long as the route", state, 0.0)
            goal_seen = _matches(self.here_names, plan.goal_landmarks)
            near_end = view.moves >= budget - R2R_LANDMARK_EARLY and state.clause >= len(plan.clauses) - 2
            if goal_seen and near_end:
                return Choice(stop, f"the final landmark ({', '.join(sorted(goal_seen))}) is here", state, 0.0)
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
        return Choice(best, reason, new_state, max(remaining_m - AVERAGE_MOVE_M, 0.0))


# -- the reply ------------------------------------------------------------------------


def _thought(view: PromptView, policy: HeuristicPolicy, choice: Choice) -> str:
    plan = policy.plan
    parts = [f"I am at Place {view.here} after {view.moves} move{'s' if view.moves != 1 else ''}."]
    if policy.reverie:
        target = ", ".join(sorted(plan.target)) or "unknown"
        parts.append(f"The target object is: {target}.")
    else:
        clause = policy.current_clause()
        if clause is not None:
            parts.append(f'The part of the instruction I am on: "{clause.text}".')
    option = choice.option
    chosen = "stop" if option.is_stop else f"{option.direction} to Place {option.place_id}"
    parts.append(f"I choose {option.label} ({chosen}) because {choice.reason}.")
    return " ".join(parts)


def _planning(policy: HeuristicPolicy, choice: Choice) -> str:
    plan, state = policy.plan, choice.state
    if choice.option.is_stop:
        text = "Navigation finished."
    elif policy.reverie:
        text = "Explore unvisited places until the target is among the surroundings, then stop."
    else:
        rest = [c.text for c in plan.clauses[state.clause :]]
        text = "Next: " + " -> ".join(rest) + "." if rest else "Reach the end of the route and stop."
    if state.goal is not None:
        text += f" Walking back to Place {state.goal}."
    return f"{text} {state.tag()}"


def reply_for(
    messages: Sequence[Mapping[str, Any]],
    *,
    response_format: str = "text",
    json_schema: Mapping[str, Any] | None = None,
) -> str:
    """The heuristic's reply to one prompt, in the prompt's output format."""
    view = read_prompt(messages)
    if not view.options:
        return "Thought: The prompt offers no options.\nAction: A"
    policy = HeuristicPolicy(view)
    choice = policy.decide()
    thought = _thought(view, policy, choice)
    planning = _planning(policy, choice)
    distance = "unknown" if choice.distance_m is None else f"{choice.distance_m:.1f} m"
    if response_format in ("json_schema", "json_object"):
        schema = (json_schema or {}).get("schema", json_schema or {})
        keys = list((schema or {}).get("properties", {})) or ["thought", "new_planning", "action"]
        values = {"thought": thought, "distance": distance, "new_planning": planning, "action": choice.option.label}
        return json.dumps({k: values.get(k, "") for k in keys})
    lines = [f"Thought: {thought}"]
    if view.dataset == "r2r":
        lines.append(f"Distance: {distance}")
    if view.has_planning:
        lines.append(f"New Planning: {planning}")
    lines.append(f"Action: {choice.option.label}")
    return "\n".join(lines)


class HeuristicBackend:
    """A chat backend that answers MapGPT prompts with the heuristic; no network, no tokens."""

    async def complete(self, request: ChatRequest) -> ChatResponse:
        started = time.perf_counter()
        text = reply_for(request.messages, response_format=request.response_format, json_schema=request.json_schema)
        return ChatResponse(
            text=text,
            prompt_tokens=None,
            completion_tokens=None,
            cache_hit=False,
            latency_s=time.perf_counter() - started,
            retries=0,
            response_format_used=request.response_format,
            raw={},
        )


def heuristic_agent(data_dir: Path, dataset: str, **prompt_overrides: Any) -> MapGPTAgent:
    """MapGPTAgent on the heuristic backend: text observations and text output unless overridden."""
    values: dict[str, Any] = {"observations": "text", "output": "text"}
    values.update({k: v for k, v in prompt_overrides.items() if v is not None})
    config = MapGPTConfig(model=MODEL_NAME, data_dir=Path(data_dir), dataset=dataset, **values)
    return MapGPTAgent(config, HeuristicBackend())
