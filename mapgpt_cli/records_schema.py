"""JSON Schema (draft 2020-12) and field tables made from the TypedDicts of records.py.

`python scripts/make_schema.py` writes both into docs/; tests/test_records_schema.py fails when
the committed files and these types disagree. A hand-written generator, since the records are
TypedDicts of a handful of JSON types: each field's `Annotated` text is its description.
"""

from __future__ import annotations

import json
import types
import typing
from enum import Enum
from typing import Any, Union, get_args, get_origin, get_type_hints

from mapgpt_cli import records
from mapgpt_cli.records import SCHEMA_VERSION, EpisodeRecord, Manifest, RunSummary

# file name in docs/schema/ -> the record it describes, and the file of a run directory it holds
SCHEMAS: dict[str, tuple[type, str]] = {
    "manifest.schema.json": (Manifest, "manifest.json"),
    "episode.schema.json": (EpisodeRecord, "one line of episodes.jsonl"),
    "summary.schema.json": (RunSummary, "summary.json"),
}
OPEN_RECORDS = frozenset({"RunIdentity"})  # objects that may hold keys not listed (new run flags)
_SCALARS: dict[Any, str] = {str: "string", int: "integer", float: "number", bool: "boolean", type(None): "null"}


def _is_typeddict(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, dict) and hasattr(tp, "__required_keys__")


def _hints(record: type) -> dict[str, Any]:
    return get_type_hints(record, globalns=vars(records), include_extras=True)


def _description(hint: Any) -> str:
    return next((a for a in getattr(hint, "__metadata__", ()) if isinstance(a, str)), "")


def _bare(hint: Any) -> Any:
    return get_args(hint)[0] if get_origin(hint) is typing.Annotated else hint


def _type_schema(tp: Any, defs: dict[str, Any]) -> dict[str, Any]:
    """The schema of one type hint; nested records go to `defs` and are referenced."""
    origin, args = get_origin(tp), get_args(tp)
    if tp is Any:
        return {}
    if tp in _SCALARS:
        return {"type": _SCALARS[tp]}
    if isinstance(tp, type) and issubclass(tp, Enum):
        return {"type": "string", "enum": [member.value for member in tp]}
    if _is_typeddict(tp):
        if tp.__name__ not in defs:
            defs[tp.__name__] = {}  # reserved first, so a record that refers to itself ends
            defs[tp.__name__] = _object_schema(tp, defs)
        return {"$ref": f"#/$defs/{tp.__name__}"}
    if origin in (Union, types.UnionType):
        parts = [_type_schema(arg, defs) for arg in args]
        if all(set(part) == {"type"} for part in parts):
            return {"type": [part["type"] for part in parts]}
        return {"anyOf": parts}
    if origin is list:
        return {"type": "array", "items": _type_schema(args[0], defs)}
    if origin is tuple:
        items = [_type_schema(arg, defs) for arg in args]
        return {"type": "array", "prefixItems": items, "items": False, "minItems": len(items)}
    if origin is dict:
        values = _type_schema(args[1], defs)
        return {"type": "object"} if not values else {"type": "object", "additionalProperties": values}
    raise TypeError(f"no JSON Schema for the type {tp!r}; records.py may use JSON types only")


def _object_schema(record: type, defs: dict[str, Any]) -> dict[str, Any]:
    properties: dict[str, Any] = {}
    for name, hint in _hints(record).items():
        schema = _type_schema(_bare(hint), defs)
        if name == "schema_version":
            schema = {**schema, "minimum": 2, "maximum": SCHEMA_VERSION}  # version 1 has no such field
        description = _description(hint)
        properties[name] = {"description": description, **schema} if description else schema
    return {
        "type": "object",
        "description": " ".join((record.__doc__ or "").split()),
        "properties": properties,
        "required": sorted(record.__required_keys__),  # type: ignore[attr-defined]
        "additionalProperties": record.__name__ in OPEN_RECORDS,
    }


def record_schema(record: type, what: str) -> dict[str, Any]:
    """The JSON Schema of one record type, self-contained (its nested records under `$defs`)."""
    defs: dict[str, Any] = {}
    body = _object_schema(record, defs)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"mapgpt run record: {what}",
        **body,
        **({"$defs": dict(sorted(defs.items()))} if defs else {}),
    }


def schema_files() -> dict[str, str]:
    """docs/schema/'s files as they should read: name -> JSON text."""
    return {
        name: json.dumps(record_schema(record, what), indent=2, ensure_ascii=False) + "\n"
        for name, (record, what) in SCHEMAS.items()
    }


def _type_text(tp: Any) -> str:
    origin, args = get_origin(tp), get_args(tp)
    if tp is Any:
        return "any"
    if tp in _SCALARS:
        return _SCALARS[tp]
    if isinstance(tp, type) and issubclass(tp, Enum):
        return " / ".join(f"`{member.value}`" for member in tp)
    if _is_typeddict(tp):
        return f"[{tp.__name__}](#{tp.__name__.lower()})"
    if origin in (Union, types.UnionType):
        return " or ".join(_type_text(arg) for arg in args)
    if origin is list:
        return f"array of {_type_text(args[0])}"
    if origin is tuple:
        return "[" + ", ".join(_type_text(arg) for arg in args) + "]"
    if origin is dict:
        return "object" if args[1] is Any else f"object of {_type_text(args[1])}"
    return repr(tp)


def _nested(record: type, seen: dict[str, type]) -> None:
    for hint in _hints(record).values():
        stack = [_bare(hint)]
        while stack:
            tp = stack.pop()
            if _is_typeddict(tp) and tp.__name__ not in seen:
                seen[tp.__name__] = tp
                _nested(tp, seen)
            stack.extend(get_args(tp))


def field_tables() -> str:
    """Markdown: one table per record and per nested record (field, type, required, meaning)."""
    out: list[str] = []
    seen: dict[str, type] = {}
    for record, _ in SCHEMAS.values():
        seen[record.__name__] = record
        _nested(record, seen)
        del seen[record.__name__]
        out.append(_table(record))
    for name in sorted(seen):
        if name not in {record.__name__ for record, _ in SCHEMAS.values()}:
            out.append(_table(seen[name]))
    return "\n".join(out)


def _table(record: type) -> str:
    required = record.__required_keys__  # type: ignore[attr-defined]
    lead = " ".join((record.__doc__ or "").split())
    rows = [f"### {record.__name__}", "", lead, ""]
    rows += ["| field | type | required | meaning |", "| --- | --- | --- | --- |"]
    for name, hint in _hints(record).items():
        text = _type_text(_bare(hint)).replace("|", "\\|")
        rows.append(f"| `{name}` | {text} | {'yes' if name in required else ''} | {_description(hint)} |")
    if record.__name__ in OPEN_RECORDS:
        rows += ["", "Other keys may appear (the flags of later releases)."]
    return "\n".join(rows) + "\n"
