"""Words: stems, stop words and the object names a prompt shows."""

from __future__ import annotations

import re
from dataclasses import dataclass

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
STOP_WORDS = frozenset(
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
ROOM_OBJECTS: dict[str, tuple[str, ...]] = {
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
    return [stem(w) for w in re.findall(r"[a-z]+", text.lower()) if w not in STOP_WORDS and len(w) > 1]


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
