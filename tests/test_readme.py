"""Every command in README.md's ```bash blocks is run or checked, so the README cannot go stale.

Each command falls in exactly one class below: RUN (run against the real data, must exit 0),
SERVED (run with its --base-url pointed at a loopback ScriptedChatServer), CHECKED (needs a key,
the network, big data or a long run: every flag must be one the command has) or OTHER (not a
mapgpt command). A command in no class fails `test_every_readme_command_is_classified`, so a new
one cannot slip in unchecked. Inline `mapgpt ...` spans outside the blocks are flag-checked too.
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.testing import ScriptedChatServer

README = Path(__file__).resolve().parents[1] / "README.md"
EXAMPLES = README.parent / "examples"

# Run in README order in one folder (later ones read what earlier ones wrote), with MAPGPT_DATA set.
RUN = [
    "mapgpt run",
    "mapgpt run --split demo --llm heuristic --out runs/demo",
    "mapgpt score runs/demo",
    "mapgpt score runs/demo --ci --format markdown",
    "mapgpt run --split demo --llm random --seed 3 --out runs/demo-random",
    "mapgpt compare runs/demo-random runs/demo",
    "mapgpt analyze runs/demo runs/demo-random",
    "mapgpt report runs/demo runs/demo-random --out demo.html",
    "mapgpt replay 9001_0 --run runs/demo",
    "mapgpt export runs/demo --out submission.json",
    "mapgpt graph candidates demo_house 057a40b22188287e8c5c715f8c74fc1e",
    "mapgpt data check",
    "mapgpt views render --split demo --out views/",
    "mapgpt prompts show --split demo --llm gpt-4o",
    "mapgpt data check --strict --format json",
    "mapgpt run --split 72scenes --llm gpt-4o --dry-run",
    "mapgpt sweep examples/sweeps/table5.toml --dry-run",
    "mapgpt sweep examples/sweeps/table5.toml --status",
]

# Flags added when run, to keep the test short; the command is otherwise the README's.
EXTRA_ARGS = {
    # 9 cells x 216 episodes priced offline take about 1.5 min of the 2-core machine; 3 each show it works.
    "mapgpt sweep examples/sweeps/table5.toml --dry-run": ["--limit", "3"],
}

# Run against a loopback Chat Completions server that stands in for the one the README starts.
SERVED = [
    "mapgpt run --split demo --llm openai:gemma3-270m --base-url http://127.0.0.1:8765/v1 "
    "--observations text --output json",
]

CHECKED = {
    "mapgpt cache merge caches/shard1 caches/shard2 --into caches/all": "needs the caches of a sharded run",
    "mapgpt data download": "downloads from GitHub (tests/data covers it against a loopback mirror)",
    "mapgpt data download --dest ./data --only r2r,connectivity": "downloads from GitHub",
    "mapgpt data download --only reverie": "downloads from GitHub",
    "mapgpt run --split val_unseen --llm gpt-4o --dry-run --like runs/gpt4o-50 --format json": (
        "needs a finished gpt-4o run to be --like"
    ),
    "mapgpt sweep examples/sweeps/table5.toml": "1,944 gpt-4o episodes against api.openai.com",
    "mapgpt fork runs/a --class lost --at 2 --llm gpt-4o --out runs/a-b": (
        "needs a model run runs/a and gpt-4o (tests/cli/test_fork_cli.py forks the recorded example)"
    ),
    "mapgpt sweep examples/sweeps/table5.toml --table --format latex": "needs a finished sweep",
    "mapgpt sweep --split 72scenes --llm gpt-4o --images views --out sweeps/table5 "
    "--grid map=none,coordinate,topological --grid planning=none,action,adaptive "
    "--baseline map=topological,planning=adaptive": "1,944 gpt-4o episodes against api.openai.com",
    "mapgpt prompts import-official official-mapgpt --out official.toml": "needs a clone of the official code",
    "mapgpt run --llm openai:gpt-4o-2024-05-13 --output json --image-limit 20 --image-overflow stop "
    "--prompts official.toml --images DIR --split 72scenes": "needs an OpenAI key, rendered views and the import",
}

# Run after making the two 216-episode runs they read; their figures in the README are checked too.
RESULTS = [
    "mapgpt score runs/heuristic-72 runs/random-72 --ci --format markdown",
    "mapgpt compare runs/random-72 runs/heuristic-72 --list",
]

OTHER = {
    "python3 -m venv .venv": "makes the venv",
    ". .venv/bin/activate": "enters the venv",
    "pip install .": "installs the package",
    "pip install -e '.[test]'": "installs the package",
    "python -m pytest": "the suite this test is part of",
    "python3 -m venv ~/.venvs/llama": "makes the llama server's own venv",
    "export PYTHON=~/.venvs/llama/bin/python": "names it for scripts/llama_server.sh",
    "scripts/llama_server.sh start 8765": "installs and starts llama-cpp-python (tests/realserver runs it)",
    "scripts/llama_server.sh stop 8765": "stops it",
    "git clone https://github.com/chen-judge/MapGPT official-mapgpt": "the network",
    "ruff check mapgpt_cli tests scripts": "CI's lint (.ci/run)",
    "ruff format --check mapgpt_cli tests scripts": "CI's lint (.ci/run)",
    "mypy": "CI's type check (.ci/run)",
}

runner = CliRunner()


def fenced_blocks(text: str) -> tuple[list[tuple[str, str]], str]:
    """Every fenced block as (info string, body), and the text outside them."""
    blocks: list[tuple[str, str]] = []
    outside: list[str] = []
    info: str | None = None
    body: list[str] = []
    for line in text.splitlines():
        if line.startswith("```"):
            if info is None:
                info, body = line[3:].strip(), []
            else:
                blocks.append((info, "\n".join(body) + "\n"))
                info = None
        elif info is None:
            outside.append(line)
        else:
            body.append(line)
    return blocks, "\n".join(outside)


def bash_commands(text: str) -> list[str]:
    """The commands of every ```bash block: continuation lines joined, comments dropped, split at &&."""
    commands = []
    for block in [body for info, body in fenced_blocks(text)[0] if info == "bash"]:
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            # split at && by words, so that a quoted '&&' would stay whole
            part: list[str] = []
            for word in [*words, "&&"]:
                if word == "&&":
                    if part:
                        commands.append(shlex.join(part))
                    part = []
                else:
                    part.append(word)
    return commands


def normalised(command: str) -> str:
    return shlex.join(shlex.split(command))


def inline_mapgpt_spans(text: str) -> list[str]:
    """`mapgpt ...` in inline code outside the fenced blocks (tables and prose)."""
    spans = re.findall(r"`([^`\n]+)`", fenced_blocks(text)[1])
    return [s for s in spans if re.match(r"^(\w+=\S+ )*mapgpt [a-z]", s)]  # not `mapgpt COMMAND --help`


def mapgpt_words(command: str) -> list[str] | None:
    """The words after `mapgpt` (environment assignments before it skipped), or None."""
    words = shlex.split(command)
    while words and re.match(r"^[A-Z_]+=", words[0]):
        words = words[1:]
    return words[1:] if words and words[0] == "mapgpt" else None


def resolve(words: list[str]) -> tuple[Any, list[str]]:
    """The (sub)command the words name and the words left for it.

    Click objects are read by attribute: typer vendors Click in the releases it supports.
    """
    command: Any = typer.main.get_command(app)
    while hasattr(command, "commands") and words and not words[0].startswith("-"):
        sub = command.commands.get(words[0])
        assert sub is not None, f"no command {words[0]!r} under {command.name}"
        command, words = sub, words[1:]
    return command, words


def check_parses(command_line: str, *, whole: bool = True) -> None:
    """Every flag is one the command has; a whole command also gives each its value and fits the arguments."""
    words = mapgpt_words(command_line)
    assert words is not None, command_line
    command, rest = resolve(words)
    takes_value: dict[str, bool] = {"--help": False, "--debug": False, "--version": False}
    for param in command.params:
        if param.param_type_name == "option":
            for name in [*param.opts, *param.secondary_opts]:
                takes_value[name] = not (param.is_flag or param.count)
    arguments = [p for p in command.params if p.param_type_name == "argument"]
    given: list[str] = []
    i = 0
    while i < len(rest):
        word = rest[i]
        if word.startswith("-") and word != "-":
            name = word.split("=", 1)[0]
            assert name in takes_value, f"{command_line!r}: {command.name} has no option {name}"
            if takes_value[name] and "=" not in word and whole:
                assert i + 1 < len(rest), f"{command_line!r}: {name} needs a value"
                i += 1
        else:
            given.append(word)
        i += 1
    if not whole:
        return
    if any(a.nargs == -1 for a in arguments):
        most = len(given)
    else:
        most = sum(a.nargs for a in arguments)
    least = sum(a.nargs for a in arguments if a.required and a.nargs > 0)
    assert least <= len(given) <= most, f"{command_line!r}: {len(given)} arguments, {command.name} takes {least}-{most}"


def test_every_readme_command_is_classified() -> None:
    in_readme = [normalised(c) for c in bash_commands(README.read_text())]
    classes = {normalised(c) for c in [*RUN, *SERVED, *RESULTS, *CHECKED, *OTHER]}
    unclassified = [c for c in in_readme if c not in classes]
    assert not unclassified, f"README commands this test neither runs nor checks: {unclassified}"
    stale = sorted(classes - set(in_readme))
    assert not stale, f"commands listed here that the README no longer has: {stale}"
    assert len(classes) == len(RUN) + len(SERVED) + len(RESULTS) + len(CHECKED) + len(OTHER), "a command in two classes"
    others = [body for info, body in fenced_blocks(README.read_text())[0] if info != "bash"]
    commands_elsewhere = [b for b in others if re.search(r"^\s*(\w+=\S+ )*mapgpt ", b, re.M)]
    assert not commands_elsewhere, "a fenced block with mapgpt commands must be ```bash"


@pytest.mark.parametrize("command", [*RUN, *SERVED, *RESULTS, *CHECKED])
def test_readme_command_parses(command: str) -> None:
    check_parses(command)


def test_inline_readme_commands_name_real_flags() -> None:
    spans = inline_mapgpt_spans(README.read_text())
    assert len(spans) > 20  # the "Ways of running" table alone holds more
    for span in spans:
        # a mention such as `mapgpt replay --png` or `mapgpt run ... --dry-run` leaves only the flag names to check
        check_parses(span, whole=False)


def test_parse_check_catches_a_wrong_flag() -> None:
    with pytest.raises(AssertionError, match="has no option --split"):
        check_parses("mapgpt graph candidates demo_house vp --split demo")
    with pytest.raises(AssertionError, match="arguments"):
        check_parses("mapgpt replay")


@pytest.fixture()
def workdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    shutil.copytree(EXAMPLES / "sweeps", tmp_path / "examples" / "sweeps")
    monkeypatch.chdir(tmp_path)
    yield tmp_path


def invoke(words: list[str], data_dir: Path) -> str:
    result = runner.invoke(app, words, env={"MAPGPT_DATA": str(data_dir), "OPENAI_API_KEY": None})
    shown = shlex.join(["mapgpt", *words])
    assert result.exit_code == 0, f"{shown} exited {result.exit_code}:\n{result.output}\n{result.exception!r}"
    return result.stdout


def test_runnable_readme_commands_exit_0(workdir: Path, data_dir: Path) -> None:
    for command in RUN:
        words = mapgpt_words(command)
        assert words is not None
        invoke([*words, *EXTRA_ARGS.get(command, [])], data_dir)
    # what they wrote is what the README says they write
    assert (workdir / "runs" / "demo" / "episodes.jsonl").is_file()
    assert (workdir / "demo.html").read_text().startswith("<!")
    assert (workdir / "submission.json").is_file()
    assert len(list((workdir / "views").rglob("*.jpg"))) == 114


def test_served_readme_commands_exit_0(workdir: Path, data_dir: Path) -> None:
    for command in SERVED:
        words = mapgpt_words(command)
        assert words is not None
        with ScriptedChatServer() as server:
            words[words.index("--base-url") + 1] = server.base_url
            invoke([*words, "--cache", "off"], data_dir)
            assert server.request_count > 0


def test_the_keyless_model_run_works_against_the_loopback_server(workdir: Path, data_dir: Path) -> None:
    row = next(line for line in README.read_text().splitlines() if line.startswith("| a model run with no key"))
    server_span, run_span = re.findall(r"`([^`]+)`", row)
    assert server_span.startswith("python -m mapgpt_cli.testing.scripted_server --port ")
    words = mapgpt_words(run_span)
    assert words is not None
    with ScriptedChatServer() as server:  # what `python -m mapgpt_cli.testing.scripted_server` serves
        words[words.index("--base-url") + 1] = server.base_url
        invoke([*words, "--limit", "2", "--cache", "off", "--quiet"], data_dir)
        assert server.request_count > 0


def _readme_section(heading: str) -> str:
    text = README.read_text()
    start = text.index(heading)
    return text[start : text.index("\n#", start + len(heading))]


def test_the_intervals_example_prints_the_readme_s_figures(workdir: Path, data_dir: Path) -> None:
    for agent in ("heuristic", "random"):
        invoke(["run", "--split", "72scenes", "--llm", agent, "--quiet", "--out", f"runs/{agent}-72"], data_dir)
    score_words, compare_words = (mapgpt_words(c) for c in RESULTS)
    assert score_words is not None and compare_words is not None
    printed = invoke(score_words, data_dir)
    invoke(compare_words, data_dir)
    section = _readme_section("### Intervals and paired tests")
    # The README's table keeps SR, SPL and NE of the printed one, under the agent's name.
    header, *rows = [line for line in printed.splitlines() if line.startswith("| ") and "---" not in line]
    columns = [cell.strip() for cell in header.strip("|").split("|")]
    printed_rows = {cells[0]: cells for cells in ([c.strip() for c in r.strip("|").split("|")] for r in rows)}
    readme_rows = re.findall(r"^\| (heuristic|random) \| (.+?) \| (.+?) \| (.+?) \|$", section, re.M)
    assert len(readme_rows) == 2
    for name, sr, spl, ne in readme_rows:
        cells = printed_rows[f"{name}-72"]
        assert [cells[columns.index(c)] for c in ("SR↑", "SPL↑", "NE↓")] == [sr, spl, ne], name
    # The paired sentence: delta, its interval, the discordant counts and McNemar's p.
    compared = json.loads(invoke([*compare_words, "--format", "json"], data_dir))["comparisons"][0]
    sr = compared["metrics"]["sr"]
    lo, hi = sr["ci"]
    assert f"heuristic {sr['delta']:+.1f} points better" in " ".join(section.split())
    assert f"(paired 95 % interval [{lo:+.1f}, {hi:+.1f}]" in " ".join(section.split())
    success = compared["success"]
    solved = f"the heuristic solves {success['run_only']} and random {success['baseline_only']}"
    assert solved in " ".join(section.split())
    assert f"of the {success['run_only'] + success['baseline_only']} episodes only one of them" in " ".join(
        section.split()
    )
    assert f"(exact McNemar p = {success['mcnemar_p']:.4f})" in " ".join(section.split())
