"""The run directory: durable appends, resume, torn lines, configuration checks."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.runs.store import EPISODES, RunStore, TornLineWarning, load_run


def _manifest(**config) -> dict:
    return {"config": {"dataset": "r2r", "split": "val_unseen", "llm": "stop", **config}, "started_at": "t0"}


def _line(instr_id: str) -> dict:
    return {"instr_id": instr_id, "trajectory": [["a", 0.0, 0.0]], "status": "ok"}


def test_append_then_reopen_resumes(tmp_path: Path) -> None:
    store = RunStore.open(tmp_path / "run", _manifest())
    store.append(_line("1_0"))
    store.append(_line("1_1"))
    store.append(_line("1_1"))  # written once only
    store.close()
    again = RunStore.open(tmp_path / "run", _manifest())
    assert list(again.finished) == ["1_0", "1_1"]
    assert len((tmp_path / "run" / EPISODES).read_text().splitlines()) == 2
    assert load_run(tmp_path / "run").manifest["resumed_at"] == ["t0"]


def test_changed_configuration_is_refused(tmp_path: Path) -> None:
    RunStore.open(tmp_path / "run", _manifest()).close()
    with pytest.raises(ConfigError, match="differs in: llm"):
        RunStore.open(tmp_path / "run", _manifest(llm="oracle"))


def test_foreign_folder_is_refused(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(ConfigError, match="not a mapgpt run directory"):
        RunStore.open(tmp_path, _manifest())


def test_torn_last_line_is_dropped_with_a_warning(tmp_path: Path) -> None:
    store = RunStore.open(tmp_path / "run", _manifest())
    store.append(_line("1_0"))
    store.close()
    with open(tmp_path / "run" / EPISODES, "ab") as handle:
        handle.write(json.dumps(_line("1_1")).encode()[:20])  # a crash mid-write
    with pytest.warns(TornLineWarning):
        assert [e["instr_id"] for e in load_run(tmp_path / "run").episodes] == ["1_0"]
    with pytest.warns(TornLineWarning):
        store = RunStore.open(tmp_path / "run", _manifest())
    store.append(_line("1_1"))
    store.close()
    lines = (tmp_path / "run" / EPISODES).read_text().splitlines()
    assert [json.loads(x)["instr_id"] for x in lines] == ["1_0", "1_1"]


def test_corrupt_middle_line_is_an_error(tmp_path: Path) -> None:
    RunStore.open(tmp_path / "run", _manifest()).close()
    (tmp_path / "run" / EPISODES).write_text('{"instr_id": "1_0"}\nnot json\n{"instr_id": "1_1"}\n')
    with pytest.raises(DataError, match="line 2 is corrupt"):
        load_run(tmp_path / "run")


def test_rewrite_without_drops_episodes_atomically(tmp_path: Path) -> None:
    store = RunStore.open(tmp_path / "run", _manifest())
    for i in range(3):
        store.append(_line(f"1_{i}"))
    store.rewrite_without({"1_1"})
    store.append(_line("1_1"))
    store.close()
    assert [e["instr_id"] for e in load_run(tmp_path / "run").episodes] == ["1_0", "1_2", "1_1"]


def test_not_a_run_directory(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="not a run directory"):
        load_run(tmp_path)


def test_a_run_directory_is_locked_while_open(tmp_path: Path) -> None:
    store = RunStore.open(tmp_path / "run", _manifest())
    with pytest.raises(ConfigError, match="in use by another mapgpt run"):
        RunStore.open(tmp_path / "run", _manifest())
    store.close()
    RunStore.open(tmp_path / "run", _manifest()).close()


def test_concurrent_atomic_writes_never_collide(tmp_path: Path) -> None:
    from concurrent.futures import ThreadPoolExecutor

    from mapgpt_cli.runs.store import atomic_write_json

    target = tmp_path / "manifest.json"
    with ThreadPoolExecutor(max_workers=8) as pool:
        list(pool.map(lambda i: atomic_write_json(target, {"writer": i}), range(64)))
    assert json.loads(target.read_text())["writer"] in range(64)
    assert [p.name for p in tmp_path.iterdir()] == ["manifest.json"]
