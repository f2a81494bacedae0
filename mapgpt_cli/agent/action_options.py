"""The action-option lines of a MapGPT prompt ("A. stop", "B. turn left to Place 3: ..."), read back.

One parser for every reader of a prompt: the heuristic agent and the loopback scripted server.
The lines are written by `agent/prompts.py` as `f"{label}. {text}"` under an "Action options" line,
or (a template with `options = "python_list"`, as the official code prints them) as a Python list
on that line itself: `Action options (step 2): ['A. stop', 'B. turn left to Place 1 ...']`.
"""

from __future__ import annotations

import ast
import re

# Labels run A..Z, AA..AZ, ...; "(B)" and "B)" are accepted too since other prompt styles use them.
_OPTION_LINE = re.compile(r"^\s*\(?([A-Z]{1,3})[.)]\s*(.*?)\s*$")
_OPTIONS_HEADER = re.compile(r"action options", re.IGNORECASE)


def parse_option_line(line: str) -> tuple[str, str] | None:
    """`(label, text)` of one option line such as "B. go forward to Place 2", else None."""
    match = _OPTION_LINE.match(line)
    return (match.group(1), match.group(2)) if match else None


def parse_action_options(text: str) -> list[tuple[str, str]]:
    """The option lines that follow the first "Action options" line which has any, in order."""
    lines = text.splitlines()
    # The phrase may also occur in prose (a task description); the list follows the header line.
    for start in (i for i, line in enumerate(lines) if _OPTIONS_HEADER.search(line)):
        listed = _python_list(lines[start])
        if listed:
            return listed
        options: list[tuple[str, str]] = []
        for line in lines[start + 1 :]:
            option = parse_option_line(line)
            if option is not None:
                options.append(option)
            elif options or line.strip():
                break
        if options:
            return options
    return []


def _python_list(line: str) -> list[tuple[str, str]]:
    """The options of a header line that ends in a Python list of option strings, else []."""
    at = line.find("[")
    if at < 0 or not line.rstrip().endswith("]"):
        return []
    try:
        items = ast.literal_eval(line[at:].strip())
    except (ValueError, SyntaxError):
        return []
    if not isinstance(items, list) or not all(isinstance(item, str) for item in items):
        return []
    parsed = [parse_option_line(item) for item in items]
    return [option for option in parsed if option is not None] if all(parsed) else []
