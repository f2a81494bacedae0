"""Each subpackage's face: the names it exports are pinned, resolve, and load without heavy imports."""

from __future__ import annotations

import importlib
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from mapgpt_cli._lazy import exported_names

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "mapgpt_cli"

EXPORTED = {
    "mapgpt_cli.agent": [
        "Agent", "AgentHandle", "Decision", "EpisodeRun", "MapGPTAgent", "MapGPTOptions", "OracleAgent",
        "RandomAgent", "StepRecord",
        "StopAgent", "TopologicalMap", "build_agent", "build_prompt", "heuristic_agent", "parse_action_options",
        "parse_reply", "run_episode",
    ],
    "mapgpt_cli.agent.heuristic": [
        "Clause", "HeuristicAgent", "HeuristicBackend", "HeuristicPolicy", "HeuristicState", "InstructionPlan", "MODEL_NAME",
        "ObjectName", "PastStep", "PickedOption", "PromptOption", "PromptView", "analyse_instruction", "content_stems",
        "direction_cue", "heuristic_agent", "object_names", "read_prompt", "reply_for", "reply_to", "scene_stems",
        "split_clauses", "stem", "target_stems", "view_of",
    ],
    "mapgpt_cli.agent.navgpt": [
        "NavGPTAgent", "NavGPTOptions", "NavGPTPolicy", "NavGPTSettings", "NavGPTTemplate", "build", "load_template",
    ],
    "mapgpt_cli.cli": ["app", "main"],
    "mapgpt_cli.data": [
        "DEFAULT_SUBSET_SEED", "DEMO_DATA_DIR", "DEMO_SPLIT", "DataReport", "DownloadReport", "Episode",
        "FileChecksum", "GROUPS", "ProgressEvent", "SplitReport", "available_splits", "check_data", "download_data",
        "load_episodes", "load_manifest", "objects_at", "plan_download", "read_json", "readable_name",
        "resolve_data_dir", "select_episodes",
    ],
    "mapgpt_cli.eval": [
        "EpisodeMetrics", "REVERIE_SPL_MODES", "ScoreReport", "episodes_frame", "parse_submission",
        "read_submission", "score_episode", "score_trajectories", "summarize", "summarize_lines", "summary_frame",
    ],
    "mapgpt_cli.llm": [
        "BUILTIN_MODELS", "CACHE_MODES", "ChatClient", "ChatRequest", "ChatResponse", "ClientStats", "ModelSpec",
        "RESPONSE_FORMATS", "RateLimiter", "ResponseCache", "cost_usd", "default_cache_path", "message_text",
        "resolve_api_key", "resolve_base_url", "resolve_model",
    ],
    "mapgpt_cli.report": [
        "FORMATS", "build_replay", "draw_episode_png", "load_replay", "render", "render_json", "render_replay",
        "render_table",
    ],
    "mapgpt_cli.runs": [
        "DEFAULT_RUNS_ROOT", "LoadedRun", "RunProgress", "RunResult", "RunStore", "TornLineWarning", "execute_run",
        "find_run_with_episode", "load_run", "read_manifest", "run_episodes", "score_path", "score_run",
    ],
    "mapgpt_cli.sim": ["Candidate", "NavigableLocation", "Scan", "Simulator", "VIEW_COUNT", "load_scan"],
    "mapgpt_cli.views": [
        "CaptionJob", "CaptionOptions", "Camera", "FORMATS", "RenderPlan", "SETTINGS_FILE", "SkyboxSource",
        "VIEW_MODES", "ViewSettings", "ViewpointViews", "camera_axes", "caption_request", "default_jobs",
        "demo_skybox_dir", "find_source", "load_strip", "needed_views", "parse_caption_reply", "plan_captions",
        "plan_render", "prepare_out_dir", "render_discretized", "render_view", "resolve_scans", "run_render",
        "run_captions", "select_views", "view_angles", "view_path",
    ],
    "mapgpt_cli.sweep": [
        "SweepCell", "SweepSpec", "SweepTable", "build_spec", "build_sweep_table", "estimate_sweep", "execute_sweep",
        "merge_sweep", "render_sweep", "sweep_status",
    ],
    "mapgpt_cli.testing": [
        "CHAT_PATH", "Exchange", "FAULT_KINDS", "FaultPlan", "LOOPBACK", "LoopbackServer", "MODELS_PATH",
        "PROFILES", "ProviderLimits", "RecordedRequest", "Responder", "ScriptedChatServer", "ScriptedHTTPError",
        "ServerProfile", "TRANSIENT_FAULTS", "TokenUsage", "estimate_usage", "first_move_responder",
        "navgpt_responder", "parse_action_options", "request_cost",
    ],
}  # fmt: skip


@pytest.mark.parametrize("package", sorted(EXPORTED))
def test_exported_names_are_pinned_and_resolve(package: str) -> None:
    module = importlib.import_module(package)
    assert sorted(module.__all__) == sorted(EXPORTED[package])
    for name in module.__all__:
        value = getattr(module, name)
        origin = getattr(value, "__module__", None)
        if origin is not None and isinstance(value, type | type(test_exported_names_are_pinned_and_resolve)):
            assert origin.startswith("mapgpt_cli."), f"{package}.{name} comes from {origin}"


def test_every_subpackage_has_a_face() -> None:
    packages = {
        ".".join(p.parent.relative_to(PACKAGE_DIR.parent).parts)
        for p in PACKAGE_DIR.rglob("__init__.py")
        if p.parent != PACKAGE_DIR
    }
    assert packages == set(EXPORTED)


LAZY_FACES = sorted(p for p in EXPORTED if p != "mapgpt_cli.agent.heuristic")


@pytest.mark.parametrize("package", LAZY_FACES)
def test_type_checkers_see_what_runs_resolve(package: str) -> None:
    # The TYPE_CHECKING block is the one list of a lazy face: what mypy sees is what resolves at run time.
    path = PACKAGE_DIR.parent / Path(*package.split(".")) / "__init__.py"
    typed = exported_names(path.read_text(encoding="utf-8"))
    module = importlib.import_module(package)
    assert sorted(module.__all__) == sorted(typed)
    for name, source in typed.items():
        assert source.startswith(package + "."), f"{package}.{name} is re-exported from outside: {source}"
        value = getattr(importlib.import_module(source), name)
        # A submodule of the same name (mapgpt_cli.cli.app) replaces the attribute once it is imported.
        if importlib.util.find_spec(f"{package}.{name}") is None:
            assert getattr(module, name) is value


def test_a_face_reads_its_names_from_its_type_checking_block() -> None:
    source = (
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n"
        "    from pkg.a import X as X\n"
        "    from pkg.b import Y as Y\n"
        "    from pkg.b import Z as Z\n"
        "from pkg.c import W\n"
    )
    assert exported_names(source) == {"X": "pkg.a", "Y": "pkg.b", "Z": "pkg.b"}


@pytest.mark.parametrize(
    "line",
    ["from pkg.a import X", "from pkg.a import X as Y", "from .a import X as X", "import pkg.a", "X = 1"],
)
def test_a_face_refuses_what_its_lazy_table_cannot_serve(line: str) -> None:
    with pytest.raises(ImportError, match="<face>:3"):
        exported_names(f"from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    {line}\n")


def test_an_unknown_name_is_an_attribute_error() -> None:
    module = importlib.import_module("mapgpt_cli.sim")
    with pytest.raises(AttributeError, match="'mapgpt_cli.sim' has no attribute 'Nope'"):
        module.Nope  # noqa: B018


def test_importing_the_faces_pulls_no_heavy_dependency() -> None:
    code = (
        "import sys\n"
        "import mapgpt_cli.agent, mapgpt_cli.data, mapgpt_cli.eval, mapgpt_cli.llm, mapgpt_cli.report\n"
        "import mapgpt_cli.runs, mapgpt_cli.sim, mapgpt_cli.sweep, mapgpt_cli.views\n"
        "heavy = ('httpx', 'numpy', 'pandas', 'scipy', 'matplotlib', 'rich', 'typer', 'tenacity', 'numba', 'cv2')\n"
        "print(','.join(m for m in heavy if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_the_package_ships_py_typed() -> None:
    assert (PACKAGE_DIR / "py.typed").is_file()
