"""`mapgpt prompts import-official PATH --agent navgpt`: the official NavGPT wording, read with `ast`.

The user's own checkout of GengzeZhou/NavGPT holds `nav_src/prompt/planner_prompt.py` (every
prompt and tool description, as module constants) and `nav_src/agent.py` (the tools' messages:
history lines, the turn description, the invalid-ID observation, the parser's error texts). Both
files are parsed, never run. The executor's own texts (LangChain's, not NavGPT's) keep mapgpt's
wording. A file of another shape is refused in one line naming what could not be found.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Any

from mapgpt_cli.agent.navgpt.template import AGENT, SCHEMA
from mapgpt_cli.agent.official_source import assigned_texts, parse_python
from mapgpt_cli.errors import ConfigError

PROMPT_FILE = Path("nav_src") / "prompt" / "planner_prompt.py"
AGENT_FILE = Path("nav_src") / "agent.py"
SUMMARIZER_FILE = Path("nav_src") / "scripts" / "obs_summarizer.py"
# The summarizer's `--sum_type` branches: "list" summarises one direction's views, "single" a viewpoint.
_SUMMARY_TYPES = {"list": "summary_direction", "single": "summary_viewpoint"}
# template key -> the official module constant.
_PROMPTS = {
    "gpt4": "VLN_GPT4_PROMPT",
    "gpt35": "VLN_GPT35_PROMPT",
    "orchestrator": "VLN_ORCHESTRATOR_PROMPT",
    "planner": "PLANNER_PROMPT",
    "history": "HISTORY_PROMPT",
    "back_trace": "BACK_TRACE_PROMPT",
    "action": "ACTION_PROMPT",
}
_TOOLS = {
    "action_maker": "MAKE_ACTION_TOOL_NAME",
    "action_maker_description": "MAKE_ACTION_TOOL_DESCRIPTION",
    "back_tracer": "BACK_TRACE_TOOL_NAME",
    "back_tracer_description": "BACK_TRACE_TOOL_DESCRIPTION",
}
_AGENT_CONSTANTS = {
    "missing_action": "MISSING_ACTION_AFTER_THOUGHT_ERROR_MESSAGE",
    "missing_action_input": "MISSING_ACTION_INPUT_AFTER_ACTION_ERROR_MESSAGE",
    "answer_and_action": "FINAL_ANSWER_AND_PARSABLE_ACTION_ERROR_MESSAGE",
}
# The official f-strings' expressions (as ast.unparse writes them) -> the template's field names.
_FIELDS = {
    "obs[0]['viewpoint']": "viewpoint",
    "obs[0]['obs_summary']": "summary",
    "obs['viewpoint']": "viewpoint",
    "obs['obs_summary']": "summary",
    "angle": "previous_action",
    "turned_angle": "turned",
    "cur_heading": "from_side",
    "new_heading": "to_side",
    "action": "viewpoint",
    "[key for key in navigable.keys()]": "choices",
    "text": "text",
}


class _Missing(Exception):
    """A part of the official files was not where it should be; the message names it."""


def prompt_path(checkout: Path) -> Path:
    """The planner_prompt.py of a checkout (or the file itself when given)."""
    checkout = Path(checkout).expanduser()
    return checkout if checkout.is_file() else checkout / PROMPT_FILE


def _template_text(node: ast.JoinedStr, what: str, cut: str | None = None) -> str:
    """The f-string as template text (braces doubled, each expression as its field), up to `cut`."""
    out = ""
    for part in node.values:
        if isinstance(part, ast.Constant) and isinstance(part.value, str):
            text = part.value
            if cut is not None and cut in text:
                return out + text[: text.index(cut)].replace("{", "{{").replace("}", "}}")
            out += text.replace("{", "{{").replace("}", "}}")
            continue
        assert isinstance(part, ast.FormattedValue)
        source = ast.unparse(part.value).replace('"', "'")
        name = _FIELDS.get(source)
        if name is None:
            raise _Missing(f"a known field in {what} (found {{{source}}})")
        spec = ""
        if isinstance(part.format_spec, ast.JoinedStr):
            spec = ":" + "".join(str(p.value) for p in part.format_spec.values if isinstance(p, ast.Constant))
        out += f"{{{name}{spec}}}"
    if cut is not None:
        raise _Missing(f"{cut!r} in {what}")
    return out


def _functions(module: ast.Module) -> dict[str, ast.FunctionDef]:
    return {n.name: n for n in ast.walk(module) if isinstance(n, ast.FunctionDef)}


def _assigned_fstring(func: ast.FunctionDef, name: str, what: str) -> ast.JoinedStr:
    for node in ast.walk(func):
        if isinstance(node, ast.Assign) and any(ast.unparse(t).endswith(name) for t in node.targets):
            found = [n for n in ast.walk(node.value) if isinstance(n, ast.JoinedStr)]
            if found:
                return found[0]
    raise _Missing(what)


def _invalid_branch(func: ast.FunctionDef, what: str) -> ast.If:
    """The `if action not in ...navigable_dict...:` branch of a tool function."""
    for node in ast.walk(func):
        if (
            isinstance(node, ast.If)
            and "not in" in ast.unparse(node.test)
            and "navigable_dict" in ast.unparse(node.test)
        ):
            return node
    raise _Missing(what)


def _returned_fstring(branch: ast.If, what: str) -> ast.JoinedStr:
    """The first f-string the branch returns (source order)."""
    for stmt in branch.body:
        for node in ast.walk(stmt):
            if isinstance(node, ast.Return) and isinstance(node.value, ast.JoinedStr):
                return node.value
    raise _Missing(what)


def _branch_assigned(branch: ast.If, name: str, what: str) -> ast.JoinedStr:
    for stmt in branch.body:
        if isinstance(stmt, ast.Assign) and any(ast.unparse(t).endswith(name) for t in stmt.targets):
            if isinstance(stmt.value, ast.JoinedStr):
                return stmt.value
    raise _Missing(what)


def _agent_messages(module: ast.Module) -> dict[str, str]:
    constants = assigned_texts(module.body)
    messages = {key: constants[name] for key, name in _AGENT_CONSTANTS.items() if name in constants}
    if len(messages) != len(_AGENT_CONSTANTS):
        missing = next(name for name in _AGENT_CONSTANTS.values() if name not in constants)
        raise _Missing(f"constant {missing}")
    funcs = _functions(module)
    for name in ("init_trajecotry", "get_history", "make_equiv_action", "_make_action", "_back_trace", "parse"):
        if name not in funcs:
            raise _Missing(f"function {name}")
    messages["start_history"] = _template_text(
        _assigned_fstring(funcs["init_trajecotry"], "history", "the first history line"), "the first history line"
    )
    messages["step_history"] = _template_text(
        _assigned_fstring(funcs["get_history"], "history", "get_history's line"), "get_history's line"
    )
    messages["turn"] = _template_text(
        _assigned_fstring(funcs["make_equiv_action"], "action_description", "the turn description"), "the turn"
    )
    make = _invalid_branch(funcs["_make_action"], "action_maker's invalid-ID branch")
    messages["invalid_history"] = _template_text(
        _branch_assigned(make, "history", "the invalid-ID history line"), "the invalid-ID history line"
    )
    invalid = _returned_fstring(make, "action_maker's invalid-ID observation")
    messages["invalid_observation"] = _template_text(invalid, "the invalid-ID observation", "\n\tCurrent Viewpoint:")
    back = funcs["_back_trace"]
    invalid_back = _returned_fstring(
        _invalid_branch(back, "back_tracer's invalid-ID branch"), "back_tracer's invalid-ID observation"
    )
    messages["back_trace_invalid"] = _template_text(
        invalid_back, "back_tracer's observation", "\n\tCurrent Orientation:"
    )
    for node in ast.walk(back):
        if isinstance(node, ast.Call) and ast.unparse(node.func).endswith("get_history") and len(node.args) == 2:
            arg = node.args[1]
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                messages["back_trace_history"] = arg.value
    if "back_trace_history" not in messages:
        raise _Missing("back_tracer's history line")
    unparsable = [
        n
        for n in ast.walk(funcs["parse"])
        if isinstance(n, ast.JoinedStr) and "`" in ast.unparse(n) and "text" in ast.unparse(n)
    ]
    if not unparsable:
        raise _Missing("the parser's 'could not parse' message")
    messages["unparsable"] = _template_text(unparsable[-1], "the parser's message")
    return messages


def _summary_prompts(tree: ast.Module) -> dict[str, str]:
    """The `PromptTemplate(template=...)` text of each `sum_type` branch of obs_summarizer.py, by template key."""
    found: dict[str, str] = {}
    for node in ast.walk(tree):
        if not isinstance(node, ast.If) or not isinstance(node.test, ast.Compare):
            continue
        compared = [c.value for c in node.test.comparators if isinstance(c, ast.Constant)]
        key = _SUMMARY_TYPES.get(compared[0]) if compared and isinstance(compared[0], str) else None
        if key is None:
            continue
        for call in (n for stmt in node.body for n in ast.walk(stmt) if isinstance(n, ast.Call)):
            for keyword in call.keywords:
                if keyword.arg == "template" and isinstance(keyword.value, ast.Constant):
                    found.setdefault(key, str(keyword.value.value))
    return found


def import_official(checkout: Path) -> tuple[dict[str, Any], list[str]]:
    """The template data of the checkout's official wording, and the parts that keep mapgpt's wording."""
    path = prompt_path(checkout)
    if not path.is_file():
        raise ConfigError(
            f"{path} does not exist; give the folder of your GengzeZhou/NavGPT checkout (it holds {PROMPT_FILE})"
        )
    strings = assigned_texts(parse_python(path).body)
    missing = [name for name in (*_PROMPTS.values(), *_TOOLS.values()) if name not in strings]
    if missing:
        raise ConfigError(f"{path}: could not find {missing[0]}; is it NavGPT's planner_prompt.py?")
    data: dict[str, Any] = {
        "schema": SCHEMA,
        "agent": AGENT,
        "prompts": {key: strings[name] for key, name in _PROMPTS.items()},
        "tools": {key: strings[name] for key, name in _TOOLS.items()},
    }
    kept = ["messages.incomplete", "messages.invalid_tool"]  # LangChain's texts, not in the checkout
    agent_path = path.parent.parent / AGENT_FILE.name
    if agent_path.is_file():
        try:
            data["messages"] = _agent_messages(parse_python(agent_path))
        except _Missing as exc:
            raise ConfigError(f"{agent_path}: could not find {exc}; is it NavGPT's agent.py?") from None
    else:
        kept.insert(0, "messages (no nav_src/agent.py beside nav_src/prompt/)")
    summarizer = path.parent.parent / SUMMARIZER_FILE.relative_to("nav_src")
    summaries = _summary_prompts(parse_python(summarizer)) if summarizer.is_file() else {}
    data["prompts"].update(summaries)
    kept += [f"prompts.{key}" for key in _SUMMARY_TYPES.values() if key not in summaries]
    return data, kept
