"""A sweep's spec: run flags fixed or gridded by their flag names, cells built as `mapgpt run` builds its config."""

from __future__ import annotations

import inspect

import pytest

from mapgpt_cli.cli.run import NOT_CONFIG_OPTIONS, run_command
from mapgpt_cli.config import MapMode, Planning, RunConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.sweep.sweep_spec import REFUSED, build_spec, field_for, read_spec_file

TABLE5 = {
    "split": "demo",
    "llm": "openai:any",
    "out": "sweeps/t5",
    "max-connections": 4,
    "grid": {"map": ["none", "coordinate", "topological"], "planning": ["none", "action", "adaptive"]},
    "baseline": {"map": "topological", "planning": "adaptive"},
}


def test_every_run_flag_names_a_config_field():
    # The sweep takes run_command's options; each one that configures a run maps to its field by its flag.
    names = [p.name for p in inspect.signature(run_command).parameters.values() if p.name != "ctx"]
    for name in names:
        if name in NOT_CONFIG_OPTIONS:
            continue
        option = inspect.signature(run_command).parameters[name].default
        flag = next(d for d in option.param_decls if d.startswith("--"))
        assert field_for(flag.lstrip("-"), "spec") == name, flag


def test_a_grid_of_nine_cells_each_built_as_run_builds_its_config():
    spec = build_spec(TABLE5, {})
    cells = spec.cells()
    assert len(cells) == 9 and spec.max_concurrency == 4
    assert cells[0].name == "map-none__planning-none" and cells[-1].name == "map-topological__planning-adaptive"
    assert str(cells[5].run_dir) == "sweeps/t5/map-coordinate__planning-adaptive"
    flags = {"split": "demo", "llm": "openai:any", "map_mode": "coordinate", "planning": "adaptive"}
    expected = RunConfig.from_flags(
        {**flags, "out": "sweeps/t5/map-coordinate__planning-adaptive", "max_concurrency": 4}
    )
    assert cells[5].config == expected
    assert cells[5].config.agent.map_mode is MapMode.COORDINATE and cells[5].config.agent.planning is Planning.ADAPTIVE
    assert spec.baseline_cell(cells) is cells[-1]


def test_command_line_values_win_over_the_file_and_text_values_are_typed():
    spec = build_spec(
        TABLE5, {"llm": "openai:other", "out": "elsewhere"}, ["planning=none,adaptive", "max-tokens=200,400"]
    )
    cells = spec.cells()
    assert len(cells) == 3 * 2 * 2 and str(spec.out) == "elsewhere"
    assert {c.config.agent.llm for c in cells} == {"openai:other"}
    assert sorted({c.config.agent.max_tokens for c in cells}) == [200, 400]
    assert cells[0].name == "map-none__planning-none__max-tokens-200"


@pytest.mark.parametrize(
    ("file", "flags", "grid", "baseline", "message"),
    [
        ({"mapp": "none"}, {}, [], None, "unknown run flag 'mapp'"),
        ({}, {}, ["max-connections=2,4"], None, "max-connections is one setting for the whole sweep"),
        ({}, {}, ["rpm=10,20"], None, "rpm is one setting for the whole sweep"),
        ({"batch": True}, {}, [], None, "a sweep does not take batch"),
        ({"map": "none", "grid": {"map": ["none", "topological"]}}, {}, [], None, "map is both fixed and in the grid"),
        ({}, {}, ["map"], None, "--grid must look like FLAG=VALUE"),
        ({}, {}, ["max-tokens=ten"], None, "max-tokens must be a whole number, got 'ten'"),
        ({}, {}, ["map=none,topological"], "planning=none", "--baseline names planning, which is not in the grid"),
        ({}, {}, ["map=none,topological"], "map=coordinate", "--baseline map=coordinate names no cell of the grid"),
        ({"grid": {"map": "none"}}, {}, [], None, "grid map must be a list of values"),
    ],
)
def test_bad_specs_fail_in_one_line(file, flags, grid, baseline, message):
    with pytest.raises(ConfigError, match=None) as caught:
        spec = build_spec({"out": "x", **file}, flags, grid, baseline)
        spec.baseline_cell(spec.cells())
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_refused_flags_and_bad_cell_values_name_the_cell():
    assert set(REFUSED) == {"retry_failed", "batch", "batch_poll_s"}
    with pytest.raises(
        ConfigError, match=r"sweep cell map-nowhere: --map must be one of none, coordinate, topological"
    ):
        build_spec({"out": "x"}, {}, ["map=nowhere"]).cells()
    with pytest.raises(ConfigError, match="a sweep needs --out"):
        build_spec({}, {}, ["map=none"])


def test_spec_files_are_read_as_toml(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text('out = "o"\nllm = "random"\n[grid]\nseed = [0, 1, 2]\n')
    assert [c.config.agent.seed for c in build_spec(read_spec_file(path), {}).cells()] == [0, 1, 2]
    path.write_text("out = [")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        read_spec_file(path)
    with pytest.raises(ConfigError, match="does not exist"):
        read_spec_file(tmp_path / "missing.toml")


def test_the_command_line_replaces_the_files_fixed_or_gridded_value_of_a_flag():
    file = {k: v for k, v in TABLE5.items() if k != "baseline"}
    spec = build_spec(file, {"map_mode": "none"}, ["llm=openai:a,openai:b"])
    assert [a.key for a in spec.axes] == ["planning", "llm"] and spec.fixed["map_mode"] == "none"
    assert "llm" not in spec.fixed and len(spec.cells()) == 6
