"""Reading an official repository's Python without running it: parse a file, and evaluate its string constants.

Shared by `prompts import-official` for MapGPT (agent/mapgpt_import.py) and NavGPT
(agent/navgpt/prompt_import.py): both take wording from assignments whose value is known without
executing anything (string constants, `+` and f-strings of earlier such names).
"""

from __future__ import annotations

import ast
from collections.abc import Sequence
from pathlib import Path

from mapgpt_cli.errors import ConfigError


def parse_python(path: Path) -> ast.Module:
    """The file's syntax tree; a one-line ConfigError when it is not UTF-8 Python."""
    try:
        return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    except SyntaxError as exc:
        raise ConfigError(f"{path} is not Python (line {exc.lineno}: {exc.msg})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path} is not Python (not UTF-8 text)") from None


def assigned_texts(body: Sequence[ast.stmt]) -> dict[str, str]:
    """The `NAME = ...` string variables of a block (a module's or a function's) whose values are known."""
    known: dict[str, str] = {}
    for node in body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            value = evaluate_text(node.value, known)
            if value is not None:
                known[node.targets[0].id] = value
    return known


def evaluate_text(node: ast.expr, known: dict[str, str]) -> str | None:
    """The string `node` evaluates to given the `known` names, or None when that needs running code."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.Name):
        return known.get(node.id)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        left, right = evaluate_text(node.left, known), evaluate_text(node.right, known)
        return None if left is None or right is None else left + right
    if isinstance(node, ast.JoinedStr):
        parts = []
        for value in node.values:
            if isinstance(value, ast.FormattedValue):
                if value.conversion != -1 or value.format_spec is not None:
                    return None
                value = value.value
            text = evaluate_text(value, known)
            if text is None:
                return None
            parts.append(text)
        return "".join(parts)
    return None
