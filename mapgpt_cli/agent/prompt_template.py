"""Prompt templates: every worded part of a MapGPT prompt, read from a TOML file (schema in docs/prompts.md).

The built-in template (templates/mapgpt.toml) is mapgpt's own wording. A template file may give
only the parts it changes: its tables are laid over the built-in one key by key (an array, such as
the system variants or the layout, replaces the built-in array whole). Reading a file checks every
key, type and format field, so a wrong template fails before any request, in one line.
"""

from __future__ import annotations

import hashlib
import string
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

from mapgpt_cli.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found,unused-ignore]

SCHEMA = 1
BUILTIN_NAME = "mapgpt"
SECTIONS = (
    "instruction",
    "history",
    "trajectory",
    "map",
    "supplementary",
    "surroundings",
    "previous_planning",
    "action_options",
)
# What a `when` table may select on, and the values each key takes.
CONDITION_VALUES: dict[str, tuple[str, ...]] = {
    "dataset": ("r2r", "reverie"),
    "observations": ("images", "text"),
    "output": ("text", "json"),
    "map": ("none", "coordinate", "topological"),
    "planning": ("none", "action", "adaptive"),
}
OPTION_STYLES = ("lines", "python_list")
ANSWER_KEYS = ("thought", "distance", "new_planning", "action")


@dataclass(frozen=True)
class Condition:
    """A `when` table: the settings it allows (empty = any), the sections it needs, whether stop comes later."""

    allowed: tuple[tuple[str, tuple[str, ...]], ...] = ()
    sections: tuple[str, ...] = ()
    stop_later: bool | None = None

    def holds(self, settings: Mapping[str, str], sections: Sequence[str] = (), stop_after: int = 0) -> bool:
        """Whether a prompt with these settings, user-message sections and first stop step is selected."""
        if any(settings[key] not in values for key, values in self.allowed):
            return False
        if any(name not in sections for name in self.sections):
            return False
        return self.stop_later is None or self.stop_later == (stop_after > 0)


@dataclass(frozen=True)
class SystemPart:
    text: str  # format: {stop_after}, {answer}
    when: Condition = Condition()
    join: str = "\n"  # put before this part (not before the first part used)


@dataclass(frozen=True)
class SystemVariant:
    when: Condition
    parts: tuple[SystemPart, ...]


@dataclass(frozen=True)
class Answer:
    text: str
    text_field: str
    json: str
    json_field: str
    field_join: str
    meaning: tuple[tuple[str, str], ...]

    def meaning_of(self, key: str) -> str:
        return dict(self.meaning)[key]


@dataclass(frozen=True)
class Lists:
    map_item: str
    map_join: str
    supplementary_item: str
    supplementary_join: str
    option: str
    options: str
    options_join: str


@dataclass(frozen=True)
class Phrases:
    stop: str
    jump: str
    initial_history: str
    initial_planning: str
    no_plan: str
    no_supplementary: str
    image_label: str
    history_item: str
    history_join: str
    place_image: str
    place_text: str
    place_plain: str
    move_image: str
    move_text: str
    move_plain: str
    via_one: str
    via_many: str
    via_join: str
    trajectory: str
    trajectory_join: str
    connectivity: str
    connectivity_join: str
    coordinate: str


# The format fields each format string may use; strings not named here are plain text.
_MOVE = frozenset({"direction", "place", "via"})
FORMAT_FIELDS: dict[str, frozenset[str]] = {
    "system.parts.text": frozenset({"stop_after", "answer"}),
    "answer.text": frozenset({"fields"}),
    "answer.json": frozenset({"fields"}),
    "answer.text_field": frozenset({"header", "key", "meaning"}),
    "answer.json_field": frozenset({"header", "key", "meaning"}),
    "lists.map_item": frozenset({"item"}),
    "lists.supplementary_item": frozenset({"item"}),
    "lists.option": frozenset({"label", "text"}),
    "phrases.image_label": frozenset({"place"}),
    "phrases.history_item": frozenset({"step", "action"}),
    "phrases.place_image": frozenset({"place"}),
    "phrases.place_text": frozenset({"place", "description"}),
    "phrases.place_plain": frozenset({"place"}),
    "phrases.move_image": _MOVE,
    "phrases.move_text": _MOVE | {"description"},
    "phrases.move_plain": _MOVE,
    "phrases.via_one": frozenset({"places"}),
    "phrases.via_many": frozenset({"places"}),
    "phrases.trajectory": frozenset({"places"}),
    "phrases.connectivity": frozenset({"place", "places"}),
    "phrases.coordinate": frozenset({"place", "x", "y", "z"}),
}


@dataclass(frozen=True)
class PromptTemplate:
    """A whole prompt template, checked; `data` is the merged TOML it was read from (for diffs and files)."""

    name: str
    strip_instruction: bool
    system: tuple[SystemVariant, ...]
    answer: Answer
    user_join: str
    layout: tuple[tuple[str, str], ...]
    lists: Lists
    phrases: Phrases
    rewrite_text: tuple[tuple[str, str], ...]
    rewrite_json: tuple[tuple[str, str], ...]
    source: str = BUILTIN_NAME  # the file it came from, for error messages
    data: Mapping[str, Any] = field(default_factory=dict, compare=False, hash=False, repr=False)

    def system_variant(self, settings: Mapping[str, str]) -> SystemVariant:
        """The first system-message variant whose `when` holds for these settings."""
        for variant in self.system:
            # A variant selects by settings only; sections and stop_later select parts within it.
            if all(settings[key] in values for key, values in variant.when.allowed):
                return variant
        wanted = ", ".join(f"{k}={v}" for k, v in settings.items())
        raise ConfigError(f"prompt template {self.source}: no [[system]] variant holds for {wanted}")

    def carried_plan(self, plan: str, output: str) -> str:
        """The plan as the next prompt's Previous Planning shows it (the template's rewrite rules applied)."""
        for old, new in self.rewrite_json if output == "json" else self.rewrite_text:
            plan = plan.replace(old, new)
        return plan


# -- reading -----------------------------------------------------------------------------


def _fail(source: str, message: str) -> ConfigError:
    return ConfigError(f"prompt template {source}: {message}")


@cache
def builtin_data() -> dict[str, Any]:
    """The built-in template's TOML, parsed."""
    text = resources.files("mapgpt_cli.agent").joinpath("templates/mapgpt.toml").read_text(encoding="utf-8")
    data: dict[str, Any] = tomllib.loads(text)
    return data


def merged(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """`over` laid on `base`: tables merge key by key, anything else (arrays included) replaces."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merged(out[key], value)
        else:
            out[key] = value
    return out


@cache
def builtin_template() -> PromptTemplate:
    """mapgpt's own wording."""
    return template_from_data(builtin_data(), BUILTIN_NAME)


def load_template(path: Path | None) -> PromptTemplate:
    """The template in `path` laid over the built-in one (None: the built-in one); refusals are one line."""
    if path is None:
        return builtin_template()
    return _load_file(Path(path).expanduser().resolve())


def _load_file(path: Path) -> PromptTemplate:
    if not path.is_file():
        raise ConfigError(f"--prompts {path} does not exist; give a prompt template file (TOML)")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise _fail(str(path), "not UTF-8 text") from None
    return _from_text(text, str(path))


@cache
def _from_text(text: str, source: str) -> PromptTemplate:
    # Keyed by the text, so an edited file is read afresh while every step of a run shares one parse.
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _fail(source, f"not valid TOML ({exc})") from None
    return template_from_data(merged(builtin_data(), data), source)


def template_sha256(path: Path) -> str:
    """sha256 of a template file's bytes: what a run's manifest records."""
    return hashlib.sha256(Path(path).expanduser().read_bytes()).hexdigest()


def _table(data: Mapping[str, Any], key: str, source: str) -> Mapping[str, Any]:
    value = data.get(key)
    if not isinstance(value, Mapping):
        raise _fail(source, f"[{key}] must be a table")
    return value


def _check_keys(table: Mapping[str, Any], allowed: Sequence[str], where: str, source: str) -> None:
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise _fail(source, f"unknown key {where}{unknown[0]!r} (known: {', '.join(allowed)})")


def _string(table: Mapping[str, Any], key: str, where: str, source: str, fields_key: str | None = None) -> str:
    value = table.get(key)
    if not isinstance(value, str):
        raise _fail(source, f"{where}{key} must be a string")
    allowed = FORMAT_FIELDS.get(fields_key or f"{where}{key}")
    if allowed is not None:
        _check_format(value, allowed, f"{where}{key}", source)
    return value


def _check_format(text: str, allowed: frozenset[str], where: str, source: str) -> None:
    try:
        names = [name for _, name, _, _ in string.Formatter().parse(text) if name is not None]
    except ValueError as exc:
        raise _fail(source, f"{where} is not a valid format string ({exc}; write braces as {{{{ and }}}})") from None
    stray = next((n for n in names if n not in allowed), None)
    if stray is not None:
        raise _fail(source, f"{where} uses {{{stray}}}; it may use {', '.join('{' + a + '}' for a in sorted(allowed))}")


def _condition(value: Any, where: str, source: str) -> Condition:
    if value is None:
        return Condition()
    if not isinstance(value, Mapping):
        raise _fail(source, f"{where}.when must be a table")
    _check_keys(value, [*CONDITION_VALUES, "sections", "stop_later"], f"{where}.when.", source)
    allowed: list[tuple[str, tuple[str, ...]]] = []
    for key, choices in CONDITION_VALUES.items():
        if key not in value:
            continue
        raw = value[key]
        values = (raw,) if isinstance(raw, str) else tuple(raw) if isinstance(raw, list) else None
        if values is None or any(v not in choices for v in values):
            raise _fail(source, f"{where}.when.{key} must be one of {', '.join(choices)} (or a list of them)")
        allowed.append((key, values))
    sections = value.get("sections", [])
    if not isinstance(sections, list) or any(s not in SECTIONS for s in sections):
        raise _fail(source, f"{where}.when.sections must list sections among {', '.join(SECTIONS)}")
    stop_later = value.get("stop_later")
    if stop_later is not None and not isinstance(stop_later, bool):
        raise _fail(source, f"{where}.when.stop_later must be true or false")
    return Condition(tuple(allowed), tuple(sections), stop_later)


def _system(data: Mapping[str, Any], source: str) -> tuple[SystemVariant, ...]:
    variants = data.get("system")
    if not isinstance(variants, list) or not variants:
        raise _fail(source, "[[system]] must give at least one system-message variant")
    out = []
    for v_index, variant in enumerate(variants):
        where = f"system[{v_index}]"
        if not isinstance(variant, Mapping):
            raise _fail(source, f"{where} must be a table")
        _check_keys(variant, ["when", "parts"], f"{where}.", source)
        parts = variant.get("parts")
        if not isinstance(parts, list) or not parts:
            raise _fail(source, f"{where}.parts must list at least one part")
        built = []
        for p_index, part in enumerate(parts):
            p_where = f"{where}.parts[{p_index}]"
            if not isinstance(part, Mapping):
                raise _fail(source, f"{p_where} must be a table")
            _check_keys(part, ["text", "when", "join"], f"{p_where}.", source)
            text = _string(part, "text", f"{p_where}.", source, "system.parts.text")
            join = part.get("join", "\n")
            if not isinstance(join, str):
                raise _fail(source, f"{p_where}.join must be a string")
            built.append(SystemPart(text, _condition(part.get("when"), p_where, source), join))
        out.append(SystemVariant(_condition(variant.get("when"), where, source), tuple(built)))
    return tuple(out)


def _record(cls: type[Any], table: Mapping[str, Any], where: str, source: str) -> Any:
    names = [f.name for f in fields(cls)]
    _check_keys(table, names, where, source)
    return cls(**{name: _string(table, name, where, source) for name in names})


def _pairs(value: Any, where: str, source: str) -> tuple[tuple[str, str], ...]:
    ok = isinstance(value, list) and all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(s, str) for s in p) for p in value
    )
    if not ok:
        raise _fail(source, f"{where} must be a list of [old, new] string pairs")
    return tuple((str(p[0]), str(p[1])) for p in value)


def template_from_data(data: Mapping[str, Any], source: str) -> PromptTemplate:
    """A checked template from parsed TOML (a whole template: lay a partial one over builtin_data() first)."""
    _check_keys(
        data, ["schema", "name", "instruction", "system", "answer", "user", "lists", "phrases", "planning"], "", source
    )
    if data.get("schema") != SCHEMA:
        raise _fail(source, f"schema must be {SCHEMA}, not {data.get('schema')!r}")
    name = data.get("name", "")
    if not isinstance(name, str):
        raise _fail(source, "name must be a string")
    instruction = _table(data, "instruction", source)
    _check_keys(instruction, ["strip"], "instruction.", source)
    if not isinstance(instruction.get("strip"), bool):
        raise _fail(source, "instruction.strip must be true or false")
    answer_table = _table(data, "answer", source)
    _check_keys(answer_table, ["text", "text_field", "json", "json_field", "field_join", "meaning"], "answer.", source)
    meaning = answer_table.get("meaning")
    if not isinstance(meaning, Mapping):
        raise _fail(source, "[answer.meaning] must be a table")
    _check_keys(meaning, ANSWER_KEYS, "answer.meaning.", source)
    texts = {k: _string(answer_table, k, "answer.", source) for k in ("text", "text_field", "json", "json_field")}
    answer = Answer(
        **texts,
        field_join=_string(answer_table, "field_join", "answer.", source),
        meaning=tuple((k, _string(meaning, k, "answer.meaning.", source)) for k in ANSWER_KEYS),
    )
    user = _table(data, "user", source)
    _check_keys(user, ["join", "layout"], "user.", source)
    layout = user.get("layout")
    if not isinstance(layout, list) or not all(isinstance(r, list) and len(r) == 2 for r in layout):
        raise _fail(source, "user.layout must be a list of [section, format] pairs")
    for section, line in layout:
        if section not in SECTIONS:
            raise _fail(source, f"user.layout names unknown section {section!r} (known: {', '.join(SECTIONS)})")
        if not isinstance(line, str):
            raise _fail(source, f"user.layout line of {section} must be a string")
        _check_format(line, frozenset({section, "step"}), f"user.layout[{section}]", source)
    if "action_options" not in [s for s, _ in layout]:
        raise _fail(source, "user.layout must show action_options")
    lists: Lists = _record(Lists, _table(data, "lists", source), "lists.", source)
    if lists.options not in OPTION_STYLES:
        raise _fail(source, f"lists.options must be {' or '.join(OPTION_STYLES)}, not {lists.options!r}")
    planning = _table(data, "planning", source)
    _check_keys(planning, ["rewrite_text", "rewrite_json"], "planning.", source)
    return PromptTemplate(
        name=str(name),
        strip_instruction=bool(instruction["strip"]),
        system=_system(data, source),
        answer=answer,
        user_join=_string(user, "join", "user.", source),
        layout=tuple((str(s), str(line)) for s, line in layout),
        lists=lists,
        phrases=_record(Phrases, _table(data, "phrases", source), "phrases.", source),
        rewrite_text=_pairs(planning.get("rewrite_text", []), "planning.rewrite_text", source),
        rewrite_json=_pairs(planning.get("rewrite_json", []), "planning.rewrite_json", source),
        source=source,
        data=dict(data),
    )
