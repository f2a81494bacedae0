"""Reading the instruction: clauses with direction cues and landmarks (R2R), the target object (REVERIE)."""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from mapgpt_cli.agent.heuristic.lexicon import ROOM_OBJECTS, STOP_WORDS, content_stems, stem
from mapgpt_cli.agent.heuristic.tuning import R2R_BASE_MOVES, R2R_MAX_MOVES, R2R_MIN_MOVES, R2R_MOVES_PER_CLAUSE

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


def expand_rooms(stems: Iterable[str]) -> set[str]:
    out: set[str] = set()
    for s in stems:
        out.add(s)
        out.update(ROOM_OBJECTS.get(s, ()))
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
                landmarks=frozenset(expand_rooms(content_stems(lowered))),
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
        if word in _TARGET_SKIP or (word in STOP_WORDS and word not in _PART_WORDS) or len(word) < 2:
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
            landmarks=frozenset(expand_rooms(location)),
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
