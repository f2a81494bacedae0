"""The run directory: durable appends, resume, torn lines, configuration checks."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.runs.episode_lines import UNREADABLE
from mapgpt_cli.runs.store import EPISODES, RunStore, TornLineWarning, UnreadableLineWarning, load_run, read_summary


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


def _write_lines(run_dir: Path, *lines: str) -> None:
    (run_dir / EPISODES).write_text("".join(line + "\n" for line in lines))


def test_a_corrupt_middle_line_is_left_out_with_its_line_number_and_episode(tmp_path: Path) -> None:
    RunStore.open(tmp_path / "run", _manifest()).close()
    good = [json.dumps(_line(f"1_{i}")) for i in range(3)]
    garbled = good[1][:30] + "\x00\x00 disk full"
    _write_lines(tmp_path / "run", good[0], garbled, good[2])
    with pytest.warns(UnreadableLineWarning) as caught:
        run = load_run(tmp_path / "run")
    assert [e["instr_id"] for e in run.episodes] == ["1_0", "1_2"]
    assert [(bad.number, bad.instr_id) for bad in run.unreadable] == [(2, "1_1")]
    (message,) = [str(w.message) for w in caught]
    assert f"{tmp_path / 'run' / EPISODES} line 2 (episode 1_1) cannot be read and is left out" in message
    assert "not written by mapgpt" not in message and "episodes.unreadable.jsonl" in message
    # Reading changed nothing.
    assert (tmp_path / "run" / EPISODES).read_text().splitlines()[1] == garbled


def test_lines_that_are_json_but_no_episode_record_are_unreadable_too(tmp_path: Path) -> None:
    RunStore.open(tmp_path / "run", _manifest()).close()
    _write_lines(tmp_path / "run", json.dumps(_line("1_0")), "[1, 2]", '{"status": "ok"}', json.dumps(_line("1_3")))
    with pytest.warns(UnreadableLineWarning, match="lines 2, 3 cannot be read and are left out"):
        run = load_run(tmp_path / "run")
    assert [e["instr_id"] for e in run.episodes] == ["1_0", "1_3"]


def test_resuming_moves_unreadable_lines_to_a_side_file_and_reruns_their_episodes(tmp_path: Path) -> None:
    RunStore.open(tmp_path / "run", _manifest()).close()
    good = [json.dumps(_line(f"1_{i}")) for i in range(5)]
    _write_lines(tmp_path / "run", good[0], "{broken", good[2], "@@" + good[3], good[4])
    with pytest.warns(
        UnreadableLineWarning, match=r"lines 2, 4 \(episode 1_3\) could not be read; moved to .*unreadable"
    ):
        store = RunStore.open(tmp_path / "run", _manifest())
    assert list(store.finished) == ["1_0", "1_2", "1_4"]
    assert store.needs_run("1_3") and not store.needs_run("1_2")
    store.append(_line("1_3"))
    store.close()
    side = tmp_path / "run" / UNREADABLE
    assert side.read_text().splitlines() == ["{broken", "@@" + good[3]]
    assert [json.loads(x)["instr_id"] for x in (tmp_path / "run" / EPISODES).read_text().splitlines()] == [
        "1_0",
        "1_2",
        "1_4",
        "1_3",
    ]
    # A crash after the side file was written but before the rewrite: the next open keeps each line once.
    _write_lines(tmp_path / "run", good[0], "{broken", good[2])
    with pytest.warns(UnreadableLineWarning):
        RunStore.open(tmp_path / "run", _manifest()).close()
    assert side.read_text().splitlines() == ["{broken", "@@" + good[3]]


def test_a_replaced_record_stays_until_its_successor_is_written_and_the_last_one_counts(tmp_path: Path) -> None:
    store = RunStore.open(tmp_path / "run", _manifest())
    for i in range(3):
        store.append({**_line(f"1_{i}"), "status": "parse_fallback" if i == 1 else "ok"})
    store.replace_records({"1_1", "9_9"})  # an id the run does not hold is no record to replace
    assert store.rerun == {"1_1"} and store.needs_run("1_1")
    store.append(_line("1_2"))  # not marked: finished once, written once
    # Before the successor is written, the old record is what every reader sees.
    assert load_run(tmp_path / "run").episodes[1]["status"] == "parse_fallback"
    store.append(_line("1_1"))
    assert not store.needs_run("1_1")
    # Both records are in the file now; the later one counts, at its own place.
    assert len((tmp_path / "run" / EPISODES).read_text().splitlines()) == 4
    loaded = load_run(tmp_path / "run")
    assert [(e["instr_id"], e["status"]) for e in loaded.episodes] == [("1_0", "ok"), ("1_2", "ok"), ("1_1", "ok")]
    store.finish({"done": True}, "t1")
    store.close()
    lines = (tmp_path / "run" / EPISODES).read_text().splitlines()
    assert [json.loads(x)["instr_id"] for x in lines] == ["1_0", "1_2", "1_1"]  # compacted at the end
    assert not list((tmp_path / "run").glob("*.tmp"))


def test_a_file_left_with_two_records_of_an_episode_is_compacted_when_the_run_resumes(tmp_path: Path) -> None:
    RunStore.open(tmp_path / "run", _manifest()).close()
    old, new = {**_line("1_0"), "status": "api_error"}, _line("1_0")
    _write_lines(tmp_path / "run", json.dumps(old), json.dumps(_line("1_1")), json.dumps(new))
    assert load_run(tmp_path / "run").episodes[-1] == new
    store = RunStore.open(tmp_path / "run", _manifest())
    assert store.finished == {"1_1": _line("1_1"), "1_0": new}
    store.close()
    assert (tmp_path / "run" / EPISODES).read_text() == json.dumps(_line("1_1")) + "\n" + json.dumps(new) + "\n"


def test_an_interrupted_session_writes_its_summary_but_no_end_time(tmp_path: Path) -> None:
    store = RunStore.open(tmp_path / "run", _manifest())
    store.append(_line("1_0"))
    store.finish({"run": {"interrupted": True}}, None)
    store.close()
    assert read_summary(tmp_path / "run") == {"run": {"interrupted": True}}
    assert "finished_at" not in load_run(tmp_path / "run").manifest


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
