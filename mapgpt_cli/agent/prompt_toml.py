"""Prompt templates as TOML text (written with tomli-w; the standard library only reads TOML) and their differences."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import tomli_w

# tomli-w writes every key and value (quoting, escapes, multi-line strings); the layout around them
# stays here, because tomli-w's own (every dict a [section], every array one item a line) would pull
# a `when` condition away from the text it selects and spread a two-item layout row over four lines.


def _key(key: str) -> str:
    return tomli_w.dumps({key: 0}).rsplit(" = ", 1)[0]


def _scalar(value: Any, *, multiline: bool = False) -> str:
    # multi-line strings only as a section's own values: inside `{ }` and `[ ]` each item stays on its line
    return tomli_w.dumps({"v": value}, multiline_strings=multiline)[len("v = ") : -1]


def _value(value: Any, *, multiline: bool = False) -> str:
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + " }" if value else "{}"
    if isinstance(value, Sequence) and not isinstance(value, str):
        items = [_value(v) for v in value]
        if value and all(isinstance(v, list) for v in value):  # a table of rows: one row a line
            return "[\n" + "".join(f"  {item},\n" for item in items) + "]"
        return "[" + ", ".join(items) + "]"
    if isinstance(value, bool | int | float | str):
        return _scalar(value, multiline=multiline)
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, Mapping) for v in value)


def _section(table: Mapping[str, Any], path: str, header: str, out: list[str]) -> None:
    """Write one table: its plain keys under `header`, then its sub-tables and arrays of tables."""
    plain = {k: v for k, v in table.items() if not _is_sub(k, v)}
    if header:
        out.append(header)
    out.extend(f"{_key(k)} = {_value(v, multiline=True)}" for k, v in plain.items())
    for key, value in table.items():
        if not _is_sub(key, value):
            continue
        child = f"{path}.{_key(key)}" if path else _key(key)
        out.append("")
        if _is_table_array(value):
            for item in value:
                _section(item, child, f"[[{child}]]", out)
                out.append("")
            out.pop()
        else:
            _section(value, child, f"[{child}]", out)


def _is_sub(key: str, value: Any) -> bool:
    # `when` tables stay inline: they read as one condition, next to the text they select.
    return (isinstance(value, Mapping) and key != "when") or _is_table_array(value)


def dumps(data: Mapping[str, Any], comment: str = "") -> str:
    """TOML text for a template's data (tables, arrays of tables, strings, booleans, numbers, lists)."""
    out = [f"# {line}".rstrip() for line in comment.splitlines()]
    if out:
        out.append("")
    _section(data, "", "", out)
    return "\n".join(out).strip("\n") + "\n"


def flatten(value: Any, path: str = "") -> dict[str, Any]:
    """Every leaf of a template's data by its path (`system[0].parts[2].text`, `phrases.stop`)."""
    if isinstance(value, Mapping) and (path.rsplit(".", 1)[-1] != "when" or not value):
        out: dict[str, Any] = {}
        for key, item in value.items():
            out.update(flatten(item, f"{path}.{key}" if path else str(key)))
        return out
    if path.endswith("layout") and isinstance(value, list) and all(isinstance(r, list) and len(r) == 2 for r in value):
        # One leaf per section's line (the order of the lines is a leaf of its own).
        out = {f"{path}[{row[0]}]": row[1] for row in value}
        out[f"{path} order"] = [row[0] for row in value]
        return out
    if _is_table_array(value):
        out = {}
        for index, item in enumerate(value):
            # System variants are told apart by what they select, so adding one does not renumber the rest.
            label: Any = index
            if path == "system":
                when = item.get("when")
                label = ", ".join(f"{k}={v}" for k, v in when.items()) if isinstance(when, Mapping) and when else "any"
            out.update(flatten({k: v for k, v in item.items() if path != "system" or k != "when"}, f"{path}[{label}]"))
        return out
    return {path: value}


def template_diff(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[tuple[str, Any, Any]]:
    """(path, value in a, value in b) of every leaf that differs; None where one side lacks the leaf."""
    left, right = flatten(a), flatten(b)
    paths = list(left) + [p for p in right if p not in left]
    return [(p, left.get(p), right.get(p)) for p in paths if left.get(p) != right.get(p)]
