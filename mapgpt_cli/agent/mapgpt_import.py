"""`mapgpt prompts import-official`: the official MapGPT prompt code, read with `ast`, as a prompt template.

The user's own checkout of chen-judge/MapGPT holds `GPT/one_stage_prompt_manager.py`; this module
parses that file (it never runs it) and finds each worded part where the official code keeps it:
the task descriptions of `make_r2r_prompts` (text output, the GPT-4V setting) and
`make_r2r_json_prompts` (JSON, GPT-4o), the step prompt's f-string, the option, history and map
phrases, the list-style options and the text-mode rewrite of the carried plan. It returns the
template's data: the official wording for the official setting (R2R, images, topological map,
adaptive planning), the built-in wording wherever the official code has none (REVERIE, text
observations, the other maps and planning modes). A file of another shape is refused in one line
naming the part that could not be found.
"""

from __future__ import annotations

import ast
import copy
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, TypeVar

from mapgpt_cli.agent.official_source import assigned_texts, parse_python
from mapgpt_cli.agent.prompt_template import builtin_data
from mapgpt_cli.errors import ConfigError

MANAGER_FILE = Path("GPT") / "one_stage_prompt_manager.py"
API_FILE = Path("GPT") / "api.py"
CLASS_NAME = "OneStagePromptManager"
# The setting the official code implements: its task descriptions apply there only.
OFFICIAL_SETTING = {"dataset": "r2r", "observations": "images", "map": "topological", "planning": "adaptive"}
# The step prompt's f-string fields, by the name they are read from, and the layout section each fills.
_PROMPT_FIELDS = {
    "instruction": "instruction",
    "init_history": "history",
    "history": "history",
    "trajectory_text": "trajectory",
    "graph_text": "map",
    "graph_supp_text": "supplementary",
    "planning": "previous_planning",
    "t": "step",
    "action_options_batch": "action_options",
}


T = TypeVar("T")


class _Missing(Exception):
    """A part of the official file was not where it should be; the message names it."""


def manager_path(checkout: Path) -> Path:
    """The prompt manager file of a checkout (or the file itself when given)."""
    checkout = Path(checkout).expanduser()
    return checkout if checkout.is_file() else checkout / MANAGER_FILE


def import_official(checkout: Path) -> dict[str, Any]:
    """The prompt template data that reproduces the official prompts of the checkout at `checkout`."""
    path = manager_path(checkout)
    if not path.is_file():
        raise ConfigError(
            f"{path} does not exist; give the folder of your chen-judge/MapGPT checkout (it holds {MANAGER_FILE})"
        )
    module = parse_python(path)
    try:
        manager = _class(module, CLASS_NAME)
        data = _template_data(manager)
        api = path.parent / API_FILE.name
        if api.is_file():
            label = _image_label(parse_python(api))
            if label is not None:
                data["phrases"]["image_label"] = label
    except _Missing as exc:
        raise ConfigError(f"{path}: could not find {exc}; is it the official MapGPT prompt manager?") from None
    return data


# -- finding things in the tree -------------------------------------------------------------


def _class(module: ast.Module, name: str) -> ast.ClassDef:
    for node in module.body:
        if isinstance(node, ast.ClassDef) and node.name == name:
            return node
    raise _Missing(f"class {name}")


def _method(cls: ast.ClassDef, name: str) -> ast.FunctionDef:
    for node in cls.body:
        if isinstance(node, ast.FunctionDef) and node.name == name:
            return node
    raise _Missing(f"method {cls.name}.{name}")


def _target_name(target: ast.expr) -> str:
    """`x`, `self.x`, `self.x[i]` -> 'x'."""
    while isinstance(target, ast.Subscript):
        target = target.value
    if isinstance(target, ast.Attribute):
        return target.attr
    return target.id if isinstance(target, ast.Name) else ""


def _assigned(func: ast.FunctionDef, name: str, augmented: bool = False) -> list[ast.expr]:
    """Every value assigned (or with `augmented`, added with +=) to `name` in the function, in order."""
    out: list[ast.expr] = []
    for node in ast.walk(func):
        if not augmented and isinstance(node, ast.Assign):
            if any(_target_name(t) == name for t in node.targets):
                out.append(node.value)
        elif augmented and isinstance(node, ast.AugAssign) and isinstance(node.op, ast.Add):
            if _target_name(node.target) == name:
                out.append(node.value)
    return sorted(out, key=lambda n: (n.lineno, n.col_offset))


def _one(values: Sequence[T], what: str) -> T:
    if not values:
        raise _Missing(what)
    return values[0]


def _texts(values: Sequence[ast.expr]) -> list[str]:
    """The string constants among assigned values."""
    return [v.value for v in values if isinstance(v, ast.Constant) and isinstance(v.value, str)]


def _constants(func: ast.FunctionDef) -> dict[str, str]:
    """The function's string variables whose values are known without running it (constants, +, f-strings of them)."""
    return assigned_texts(func.body)


def _escape(text: str) -> str:
    return text.replace("{", "{{").replace("}", "}}")


def _pieces(node: ast.expr, what: str) -> Iterator[str | ast.expr]:
    """An f-string as its literal texts and field expressions."""
    if isinstance(node, ast.Subscript):  # f"..."[:-1]
        node = node.value
    if not isinstance(node, ast.JoinedStr):
        raise _Missing(f"{what} (an f-string)")
    for value in node.values:
        if isinstance(value, ast.Constant) and isinstance(value.value, str):
            yield value.value
        elif isinstance(value, ast.FormattedValue):
            yield value.value
        else:
            raise _Missing(what)


def _format(node: ast.expr, fields: dict[str, str], what: str) -> str:
    """An f-string as a template format string, its fields renamed by `fields` (keyed by the name they read)."""
    out = []
    for piece in _pieces(node, what):
        if isinstance(piece, str):
            out.append(_escape(piece))
            continue
        name = _field_name(piece)
        if name not in fields:
            raise _Missing(f"{what} (it uses {ast.unparse(piece)})")
        out.append("{" + fields[name] + "}")
    return "".join(out)


def _field_name(node: ast.expr) -> str:
    """The variable a field reads: `str(t)` -> 't', `self.planning[i][-1]` -> 'planning'."""
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "str" and node.args:
        node = node.args[0]
    return _target_name(node)


# -- the parts ---------------------------------------------------------------------------------


def _task_description(func: ast.FunctionDef) -> str:
    text = _constants(func).get("task_description")
    if text is None:
        raise _Missing(f"the task description (task_description) of {func.name}")
    return text


def _layout(func: ast.FunctionDef) -> list[list[str]]:
    """The step prompt's lines, one per section: each starts where a literal opens with a newline."""
    prompts = _assigned(func, "prompt")
    if not prompts:
        raise _Missing(f"the step prompt (prompt = f'...') of {func.name}")
    layouts = [_layout_of(node, func.name) for node in prompts]
    if any(layout != layouts[0] for layout in layouts):
        raise _Missing(f"one step prompt layout in {func.name} (its prompts differ beyond the history)")
    return layouts[0]


def _layout_of(node: ast.expr, where: str) -> list[list[str]]:
    lines: list[list[str]] = []  # [section, format]
    text = ""
    section: str | None = None
    for piece in _pieces(node, f"the step prompt of {where}"):
        if isinstance(piece, str):
            if piece.startswith("\n") and section is not None:
                lines.append([section, text])
                text, section = "", None
                piece = piece[1:]
            text += _escape(piece)
            continue
        name = _PROMPT_FIELDS.get(_field_name(piece))
        if name is None:
            raise _Missing(f"the step prompt of {where} (it uses {ast.unparse(piece)})")
        text += "{" + name + "}"
        if name != "step":
            section = name
    if section is None:
        raise _Missing(f"the step prompt of {where} (its last line shows no section)")
    lines.append([section, text])
    return lines


def _with_builtin_sections(layout: list[list[str]], builtin: list[list[str]]) -> list[list[str]]:
    """The official layout, with the built-in line of each section it lacks after the section before it."""
    out = [list(row) for row in layout]
    for index, (section, line) in enumerate(builtin):
        if any(row[0] == section for row in out):
            continue
        before = [row[0] for row in builtin[:index]]
        at = max((i + 1 for i, row in enumerate(out) if row[0] in before), default=0)
        out.insert(at, [section, line])
    return out


def _move_phrase(func: ast.FunctionDef) -> str:
    """'{direction} Place {place}{via} ...' from `direction + f" to Place {node_index} ..."`."""
    value = _one(_assigned(func, "action_text"), "the option phrase (action_text) of make_action_prompt")
    if not (isinstance(value, ast.BinOp) and isinstance(value.left, ast.Name) and value.left.id == "direction"):
        raise _Missing("the option phrase (action_text = direction + f'...') of make_action_prompt")
    rest = _format(value.right, {"node_index": "place"}, "the option phrase of make_action_prompt")
    # mapgpt's direction phrases end in " to" ("turn left to"), which the official code appends here.
    if not rest.startswith(" to ") or "{place}" not in rest:
        raise _Missing("the option phrase ' to Place {node_index} ...' of make_action_prompt")
    head, tail = rest[len(" to ") :].split("{place}", 1)
    return "{direction} " + head + "{place}{via}" + tail


def _item_phrase(node: ast.expr, fields: dict[str, str], what: str) -> tuple[str, str]:
    """(the newline prefix of a list item, the item's format) from f'\\nPlace {node_index} ...'."""
    text = _format(node, fields, what)
    body = text.lstrip("\n")
    return "\n" * (len(text) - len(body)), body


def _joined(head: str, item: ast.expr, index: str, what: str, trimmed: bool = False) -> tuple[str, str]:
    """(format with '{places}', join) of `head` followed by a loop that adds f'<before>{i}<after>' per id.

    The official map line drops its last character (`[:-1]`), so `trimmed` leaves the last
    `after` out: ' 1,' ' 2,' trimmed reads ' 1, 2', i.e. ' {places}' joined with ', '.
    """
    pieces = list(_pieces(item, what))
    if len(pieces) not in (2, 3) or not isinstance(pieces[0], str) or isinstance(pieces[1], str):
        raise _Missing(what)
    if _field_name(pieces[1]) != index:
        raise _Missing(what)
    before = pieces[0]
    after = pieces[2] if len(pieces) == 3 else ""
    if not isinstance(after, str) or (trimmed and len(after) != 1):
        raise _Missing(f"{what} (one separator character, dropped by [:-1])")
    tail = "" if trimmed else after
    return _escape(head + before) + "{places}" + _escape(tail), after + before


def _map_phrases(func: ast.FunctionDef) -> dict[str, str]:
    """The trajectory, map-line and supplementary phrases of make_map_prompt, and how its lists are written."""
    out: dict[str, str] = {}
    head = _one(
        _texts(_assigned(func, "trajectory_text")), "the trajectory text (trajectory_text = '...') of make_map_prompt"
    )
    step = _one(_assigned(func, "trajectory_text", True), "the trajectory item (trajectory_text += ...)")
    out["trajectory"], out["trajectory_join"] = _joined(head, step, "node_index", "the trajectory item")
    graph = _one(_assigned(func, "graph_text", True), "the map line (graph_text += ...) of make_map_prompt")
    prefix, line = _item_phrase(graph, {"node_index": "place", "adj_text": "places"}, "the map line")
    trimmed = isinstance(graph, ast.Subscript)  # f"...{adj_text}"[:-1] drops the last neighbour's separator
    before, _, tail = line.partition("{places}")
    if trimmed and (ast.unparse(graph.slice) != ":-1" or tail):  # type: ignore[attr-defined]
        raise _Missing("the map line of make_map_prompt (f'...{adj_text}'[:-1])")
    adj = _one(_assigned(func, "adj_text", True), "the neighbour item (adj_text += ...) of make_map_prompt")
    places, out["connectivity_join"] = _joined("", adj, "adj_index", "the neighbour item", trimmed)
    out["connectivity"] = before + places + tail
    out["map_item"] = _escape(prefix) + "{item}"
    supp = _one(_assigned(func, "graph_supp_text", True), "the supplementary line (graph_supp_text += ...)")
    supp_prefix, out["place_image"] = _item_phrase(supp, {"node_index": "place"}, "the supplementary line")
    out["supplementary_item"] = _escape(supp_prefix) + "{item}"
    nothing = [text for text in _texts(_assigned(func, "graph_supp_text")) if text]
    if not nothing:
        raise _Missing("the empty supplementary text of make_map_prompt")
    out["no_supplementary"] = nothing[0]
    return out


def _history_phrases(func: ast.FunctionDef) -> tuple[str, str]:
    """(item, join) from `history += f'step {t}: {a}'` (first step) and `f', step {t}: {a}'` (later ones)."""
    items = _assigned(func, "history", True)
    if len(items) < 2:
        raise _Missing("the history items (self.history[i] += f'...') of make_history")
    fields = {"t": "step", "last_action": "action"}
    first, later = (_format(node, fields, "a history item of make_history") for node in items[:2])
    if not later.endswith(first) or later == first:
        raise _Missing("the history separator of make_history")
    return first, later[: -len(first)]


def _option_format(func: ast.FunctionDef) -> tuple[str, str]:
    """(option format, stop text) from `chr(j + 65) + '. ' + action_prompts[j]` and `['stop'] + action_prompts`."""
    option = None
    stop = None
    for node in ast.walk(func):
        if isinstance(node, ast.ListComp) and isinstance(node.elt, ast.BinOp):
            parts = _added(node.elt)
            if len(parts) == 3 and isinstance(parts[1], ast.Constant) and isinstance(parts[1].value, str):
                option = "{label}" + _escape(parts[1].value) + "{text}"
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add) and isinstance(node.left, ast.List):
            words = node.left.elts
            if len(words) == 1 and isinstance(words[0], ast.Constant) and isinstance(words[0].value, str):
                stop = words[0].value
    if option is None:
        raise _Missing("the option format (chr(j + 65) + '. ' + ...) of make_action_options")
    if stop is None:
        raise _Missing("the stop option (['stop'] + action_prompts) of make_action_options")
    return option, stop


def _added(node: ast.expr) -> list[ast.expr]:
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        return _added(node.left) + _added(node.right)
    return [node]


def _rewrites(func: ast.FunctionDef) -> list[list[str]]:
    """The [old, new] pairs of `planning = planning.replace(old, new).replace(...)`, innermost first."""
    pairs: list[list[str]] = []
    for value in _assigned(func, "planning"):
        found: list[list[str]] = []
        node: ast.expr = value
        while isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "replace":
            args = node.args
            if len(args) != 2 or not all(isinstance(a, ast.Constant) and isinstance(a.value, str) for a in args):
                raise _Missing(f"the plan rewrite (.replace('a', 'b')) of {func.name}")
            found.insert(0, [str(args[0].value), str(args[1].value)])  # type: ignore[attr-defined]
            node = node.func.value
        pairs.extend(found)
    return pairs


def _string_in(node: ast.expr, what: str) -> str:
    for child in ast.walk(node):
        if isinstance(child, ast.Constant) and isinstance(child.value, str):
            return child.value
    raise _Missing(what)


def _image_label(module: ast.Module) -> str | None:
    """'Image {place}:' from the f'Image {i}:' label of GPT/api.py, when it has one."""
    for node in ast.walk(module):
        if isinstance(node, ast.JoinedStr):
            pieces = [v for v in node.values]
            if len(pieces) == 3 and isinstance(pieces[1], ast.FormattedValue):
                head, tail = pieces[0], pieces[2]
                if isinstance(head, ast.Constant) and isinstance(tail, ast.Constant) and "Image" in str(head.value):
                    return _escape(str(head.value)) + "{place}" + _escape(str(tail.value))
    return None


def _template_data(manager: ast.ClassDef) -> dict[str, Any]:
    method: Callable[[str], ast.FunctionDef] = lambda name: _method(manager, name)  # noqa: E731
    data = copy.deepcopy(builtin_data())
    text_prompts, json_prompts = method("make_r2r_prompts"), method("make_r2r_json_prompts")
    official_system = [
        {"when": {**OFFICIAL_SETTING, "output": output}, "parts": [{"text": _escape(_task_description(func))}]}
        for output, func in (("text", text_prompts), ("json", json_prompts))
    ]
    data["name"] = "official"
    data["system"] = official_system + data["system"]
    layout = _layout(text_prompts)
    if _layout(json_prompts) != layout:
        raise _Missing("one step prompt layout (make_r2r_prompts and make_r2r_json_prompts differ)")
    data["user"]["layout"] = _with_builtin_sections(layout, data["user"]["layout"])
    instruction = _one(_assigned(text_prompts, "instruction"), "the instruction (instruction = ...)")
    data["instruction"]["strip"] = any(
        isinstance(n, ast.Attribute) and n.attr == "strip" for n in ast.walk(instruction)
    )
    phrases = data["phrases"]
    init_history = _constants(text_prompts).get("init_history")
    if init_history is None:
        raise _Missing("the first history text (init_history) of make_r2r_prompts")
    phrases["initial_history"] = init_history
    planning = _one(_assigned(method("__init__"), "planning"), "the first planning text (self.planning) of __init__")
    phrases["initial_planning"] = _string_in(planning, "the first planning text of __init__")
    parse_planning = method("parse_planning")
    no_plan = _one(
        _texts(_assigned(parse_planning, "planning")), "the no-plan text (planning = '...') of parse_planning"
    )
    phrases["no_plan"] = no_plan
    data["planning"]["rewrite_text"] = _rewrites(parse_planning)
    data["planning"]["rewrite_json"] = _rewrites(method("parse_json_planning"))
    move = _move_phrase(method("make_action_prompt"))
    phrases["move_image"] = move
    phrases["history_item"], phrases["history_join"] = _history_phrases(method("make_history"))
    data["lists"]["option"], phrases["stop"] = _option_format(method("make_action_options"))
    data["lists"]["options"] = "python_list"  # the f-string prints the list of option strings itself
    mapped = _map_phrases(method("make_map_prompt"))
    for key in ("map_item", "supplementary_item"):
        data["lists"][key] = mapped.pop(key)
    data["lists"]["map_join"] = data["lists"]["supplementary_join"] = ""
    phrases.update(mapped)
    return data
