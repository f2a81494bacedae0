"""A sweep's specification: fixed run flags, a grid of run flags, a baseline cell; each cell an ordinary RunConfig.

The spec comes from a TOML file, from command-line flags, or both (flags win). Keys are `mapgpt run`'s
flags without their dashes (`map`, `max-tokens`, `llm`, `agent`) or the config's field names (`map_mode`),
and `agent.KEY` for an option of the agent (an `[agent]` table of a spec file sets them too);
the mapping is read off the config's fields, so a flag added to `mapgpt run` can be fixed or
gridded at once. A few flags belong to the sweep as a whole and cannot be gridded: where it is
written (`out`), how it is paced and bounded (`max-connections`, `cost-limit`, the client's cache,
rate and retry settings) and `shard`. Each cell's configuration is built by
`RunConfig.from_flags`, exactly as `mapgpt run` builds its own, and its run directory is named by
its grid values under the sweep's folder.
"""

from __future__ import annotations

import itertools
import re
import sys
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from mapgpt_cli.agent_options import parse_assignments as parse_option_texts
from mapgpt_cli.config import AgentConfig, Choice, ClientConfig, RunConfig
from mapgpt_cli.data.jsonio import read_json
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.runs.shards import parse_shard

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[import-not-found,unused-ignore]

SPEC_FILE = "sweep.json"  # what a sweep records of itself in its folder
SHARDS_DIR = "shards"
# Run fields the sweep sets for all its cells together; a spec may fix them, never grid them.
SWEEP_WIDE = ("out", "shard", "max_concurrency", "cost_limit_usd")
# Run flags a sweep does not take: a retry and the Batch API's lockstep rounds are per run.
REFUSED = ("retry_failed", "batch", "batch_poll_s")
# Client fields that differ per cell: the server, its key and the price table. The others (cache,
# rates, timeouts, retries) are one per server in a sweep.
PER_CELL_CLIENT = ("base_url", "api_key_env", "prices_file")
SPEC_KEYS = ("grid", "baseline")
# `agent.KEY` (`--grid agent.depth=2,3`, or KEY in an `[agent]` table) is the agent's option KEY; its
# pseudo-field is `agent_options.KEY`, checked against the agent's options class when a cell is built.
OPTION_KEY, OPTION_FIELD = "agent.", "agent_options."


def _config_fields() -> dict[str, tuple[type, str]]:
    """field name -> (the part that holds it, its flag without dashes), for every field that is a run flag."""
    out: dict[str, tuple[type, str]] = {}
    for part in (RunConfig, AgentConfig, ClientConfig):
        for f in fields(part):
            flag = f.metadata.get("flag")
            if flag:
                out[f.name] = (part, flag.lstrip("-"))
    return out


def field_for(key: str, where: str) -> str:
    """The config field a spec key names (`map` or `map_mode` -> map_mode); a one-line error for any other key."""
    if key.startswith((OPTION_KEY, OPTION_FIELD)) and key.partition(".")[2].strip():
        return OPTION_FIELD + key.partition(".")[2].strip()
    known = _config_fields()
    if key in known:
        return key
    spelled = key.replace("_", "-")
    for name, (_, flag) in known.items():
        if flag == spelled:
            return name
    raise ConfigError(f"{where}: unknown run flag {key!r}; use the flags of `mapgpt run` without their dashes")


def flag_of(field_name: str) -> str:
    """How the user spells a field: its flag without dashes (`map_mode` -> map; an agent option as agent.KEY)."""
    if field_name.startswith(OPTION_FIELD):
        return OPTION_KEY + field_name[len(OPTION_FIELD) :]
    return _config_fields()[field_name][1]


def _kinds(field_name: str) -> tuple[Any, ...]:
    part, _ = _config_fields()[field_name]
    hint = typing.get_type_hints(part)[field_name]
    members = typing.get_args(hint) if typing.get_origin(hint) in (typing.Union, types.UnionType) else ()
    members = members or (hint,)
    return tuple(typing.get_origin(m) or m for m in members if m is not type(None))


def coerce(field_name: str, value: Any, where: str) -> Any:
    """A spec value as the field's type: numbers and booleans written as text are read back (`--grid seed=0,1`)."""
    if field_name.startswith(OPTION_FIELD):  # typed by the agent's options class, when the cell is built
        if isinstance(value, list | dict):
            raise ConfigError(f"{where}: {flag_of(field_name)} takes one value, got {value!r}")
        return value
    kinds = _kinds(field_name)
    flag = flag_of(field_name)
    if isinstance(value, str) and bool not in kinds:
        text = value.strip()
        try:
            if int in kinds:
                return int(text)
            if float in kinds:
                return float(text)
        except ValueError:
            kind = "whole number" if int in kinds else "number"
            raise ConfigError(f"{where}: {flag} must be a {kind}, got {value!r}") from None
        return text
    if bool in kinds:
        if isinstance(value, str) and value.strip().lower() in ("true", "false"):
            return value.strip().lower() == "true"
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: {flag} must be true or false, got {value!r}")
        return value
    if isinstance(value, bool) or (isinstance(value, int | float) and not ({int, float} & set(kinds))):
        raise ConfigError(f"{where}: {flag} does not take {value!r}")
    if isinstance(value, int) and float in kinds:
        return float(value)
    if isinstance(value, list) and tuple in kinds:
        return tuple(str(v) for v in value)
    if isinstance(value, list | dict):
        raise ConfigError(
            f"{where}: {flag} takes one value, got {value!r}; list the values of a gridded flag in [grid]"
        )
    return value


def value_text(value: Any) -> str:
    """A value as it is written in a cell's name and a baseline (`topological`, `0`, `true`)."""
    if isinstance(value, Choice):
        return str(value.value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    if isinstance(value, tuple):
        return ",".join(value)
    return str(value)


def _name_part(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-") or "empty"


@dataclass(frozen=True)
class Axis:
    """One gridded flag: its key as the user wrote it (`map`), its config field, its values in order."""

    key: str
    field: str
    values: tuple[Any, ...]


@dataclass(frozen=True)
class SweepCell:
    """One configuration of the grid: its name (its folder), its grid values and its run configuration."""

    name: str
    values: tuple[tuple[str, str], ...]  # (axis key, value text) in axis order
    config: RunConfig

    @property
    def run_dir(self) -> Path:
        assert self.config.out is not None  # a sweep always names its cells' folders
        return self.config.out


@dataclass(frozen=True)
class SweepSpec:
    """Fixed flags (field -> value), the grid, the baseline cell's values, and the sweep-wide settings."""

    fixed: Mapping[str, Any]
    axes: tuple[Axis, ...]
    baseline: tuple[tuple[str, str], ...] | None
    out: Path
    max_concurrency: int = 8
    cost_limit_usd: float | None = None
    shard: str | None = None

    def cells(self, *, sharded: bool = True) -> list[SweepCell]:
        """Every cell of the grid, in grid order (the last axis varies fastest); `sharded=False`: the whole cells."""
        shard = self.shard if sharded else None
        root = self.out
        if shard is not None:
            part = parse_shard(shard)
            root = self.out / SHARDS_DIR / f"{part.index}of{part.count}"
        cells = []
        for combo in itertools.product(*(axis.values for axis in self.axes)) if self.axes else [()]:
            values = tuple((axis.key, value_text(v)) for axis, v in zip(self.axes, combo, strict=True))
            name = "__".join(f"{_name_part(key)}-{_name_part(text)}" for key, text in values) or "all"
            flags = _with_options({**self.fixed, **{axis.field: v for axis, v in zip(self.axes, combo, strict=True)}})
            flags.update(out=root / name, max_concurrency=self.max_concurrency, shard=shard)
            try:
                config = RunConfig.from_flags(flags)
            except ConfigError as exc:
                raise ConfigError(f"sweep cell {name}: {exc}") from None
            cells.append(SweepCell(name=name, values=values, config=config))
        names = [c.name for c in cells]
        clash = next((n for n in names if names.count(n) > 1), None)
        if clash is not None:
            raise ConfigError(f"two cells of the grid would share the folder {clash}; give the grid distinct values")
        return cells

    def baseline_cell(self, cells: Sequence[SweepCell]) -> SweepCell | None:
        """The cell whose grid values the baseline names (None without a baseline)."""
        if self.baseline is None:
            return None
        wanted = dict(self.baseline)
        matches = [c for c in cells if all(dict(c.values).get(k) == v for k, v in wanted.items())]
        described = ",".join(f"{k}={v}" for k, v in self.baseline)
        if len(matches) != 1:
            found = "no cell" if not matches else f"{len(matches)} cells"
            raise ConfigError(f"--baseline {described} names {found} of the grid; give one value of every grid flag")
        return matches[0]

    def to_json(self) -> dict[str, Any]:
        """What the sweep's folder records of its spec (sweep.json)."""
        return {
            "fixed": {flag_of(k): _json(v) for k, v in sorted(self.fixed.items())},
            "grid": {axis.key: [_json(v) for v in axis.values] for axis in self.axes},
            "baseline": dict(self.baseline) if self.baseline else None,
            "max_connections": self.max_concurrency,
            "cost_limit_usd": self.cost_limit_usd,
        }


def _with_options(flags: dict[str, Any]) -> dict[str, Any]:
    """Run flags with the `agent_options.KEY` values gathered into `agent_options` (KEY=VALUE texts included)."""
    given = flags.pop("agent_options", None) or ()
    options: dict[str, Any] = dict(parse_option_texts(str(t) for t in given)) if not isinstance(given, dict) else given
    for key in [k for k in flags if k.startswith(OPTION_FIELD)]:
        options[key[len(OPTION_FIELD) :]] = flags.pop(key)
    if options:
        flags["agent_options"] = options
    return flags


def _json(value: Any) -> Any:
    if isinstance(value, Choice | Path):
        return str(value)
    if isinstance(value, tuple):
        return list(value)
    return value


def read_spec_file(path: Path) -> dict[str, Any]:
    """The TOML table of a spec file; a one-line error when it is missing or not TOML."""
    try:
        with open(path, "rb") as handle:
            data: dict[str, Any] = tomllib.load(handle)
            return data
    except FileNotFoundError:
        raise ConfigError(f"sweep spec {path} does not exist; give a TOML file (see examples/sweeps/)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"sweep spec {path} is not valid TOML ({exc})") from None


def recorded_spec(out: Path) -> dict[str, Any] | None:
    """The spec a sweep recorded in its folder (sweep.json), as a spec file's table; None when there is none."""
    path = Path(out) / SPEC_FILE
    if not path.exists():
        return None
    record = read_json(path, "sweep record")
    if not isinstance(record, dict) or not isinstance(record.get("fixed"), dict):
        raise ConfigError(f"{path} is not a sweep record; give the sweep's spec or --grid instead")
    data: dict[str, Any] = dict(record["fixed"])
    data["grid"] = record.get("grid") or {}
    if record.get("baseline"):
        data["baseline"] = record["baseline"]
    if record.get("max_connections") is not None:
        data["max_concurrency"] = record["max_connections"]
    if record.get("cost_limit_usd") is not None:
        data["cost_limit_usd"] = record["cost_limit_usd"]
    return data


def parse_assignments(texts: Sequence[str], what: str) -> list[tuple[str, list[str]]]:
    """`map=none,coordinate` -> [("map", ["none", "coordinate"])], one per text."""
    out = []
    for text in texts:
        key, sep, rest = text.partition("=")
        values = [v.strip() for v in rest.split(",") if v.strip()]
        if not sep or not key.strip() or not values:
            raise ConfigError(f"{what} must look like FLAG=VALUE[,VALUE...] (e.g. map=none,topological), got {text!r}")
        out.append((key.strip(), values))
    return out


def parse_baseline(text: str) -> list[tuple[str, str]]:
    """`map=topological,planning=adaptive` -> [("map", "topological"), ("planning", "adaptive")]."""
    pairs = []
    for part in (p.strip() for p in text.split(",") if p.strip()):
        key, sep, value = part.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise ConfigError(f"--baseline must look like FLAG=VALUE,FLAG=VALUE (e.g. map=topological), got {text!r}")
        pairs.append((key.strip(), value.strip()))
    return pairs


def _checked_field(key: str, where: str, *, gridded: bool) -> str:
    name = field_for(key, where)
    if name.startswith(OPTION_FIELD):
        return name
    if name in REFUSED:
        raise ConfigError(f"{where}: a sweep does not take {flag_of(name)} (run that cell with `mapgpt run`)")
    if gridded and (
        name in SWEEP_WIDE or (name in {f.name for f in fields(ClientConfig)} and name not in PER_CELL_CLIENT)
    ):
        raise ConfigError(f"{where}: {flag_of(name)} is one setting for the whole sweep; fix it instead of gridding it")
    return name


def build_spec(
    file_data: Mapping[str, Any] | None,
    flags: Mapping[str, Any],
    grid: Sequence[str] = (),
    baseline: str | None = None,
    *,
    where: str = "sweep spec",
) -> SweepSpec:
    """The spec of a TOML table (`file_data`) and command-line values: run flags by field, `--grid` and `--baseline` texts."""
    data = dict(file_data or {})
    file_grid = data.pop("grid", {}) or {}
    file_baseline = data.pop("baseline", None)
    if not isinstance(file_grid, dict):
        raise ConfigError(f"{where}: grid must be a table ([grid] with one list per flag)")
    fixed: dict[str, Any] = {}
    agent_table = data.pop("agent", None)
    if isinstance(agent_table, dict):  # [agent]: the agent's options
        data.update({OPTION_KEY + str(k): v for k, v in agent_table.items()})
    elif agent_table is not None:
        data["agent"] = agent_table  # agent = "NAME"
    for key, value in data.items():
        name = _checked_field(key, where, gridded=False)
        fixed[name] = coerce(name, value, where)
    axes: dict[str, Axis] = {}
    for key, values in file_grid.items():
        _add_axis(axes, key, values, where)
    # The command line wins over the file: a flag fixed there leaves the file's grid, a gridded one its fixed value.
    for name, value in flags.items():
        name = _checked_field(name, "command line", gridded=False)
        axes.pop(name, None)
        fixed[name] = coerce(name, value, "command line")
    for key, values in parse_assignments(grid, "--grid"):
        name = _add_axis(axes, key, values, "--grid")
        if name not in flags:
            fixed.pop(name, None)
    both = sorted(flag_of(n) for n in set(fixed) & set(axes))
    if both:
        raise ConfigError(f"{', '.join(both)} is both fixed and in the grid; give it one way")
    baseline_pairs = _baseline(file_baseline, baseline, axes, where)
    out = fixed.pop("out", None)
    if out is None:
        raise ConfigError("a sweep needs --out (or `out = ...` in its spec): the folder its cells are written in")
    max_concurrency = int(fixed.pop("max_concurrency", 8))
    cost_limit_usd = fixed.pop("cost_limit_usd", None)
    shard = fixed.pop("shard", None)
    return SweepSpec(
        fixed=fixed,
        axes=tuple(axes.values()),
        baseline=baseline_pairs,
        out=Path(out),
        max_concurrency=max_concurrency,
        cost_limit_usd=cost_limit_usd,
        shard=shard,
    )


def _add_axis(axes: dict[str, Axis], key: str, values: Any, origin: str) -> str:
    if not isinstance(values, list) or not values:
        raise ConfigError(f"{origin}: grid {key} must be a list of values, got {values!r}")
    name = _checked_field(key, origin, gridded=True)
    axes.pop(name, None)  # a later list of the same flag replaces an earlier one
    axes[name] = Axis(key=flag_of(name), field=name, values=tuple(coerce(name, v, origin) for v in values))
    return name


def _baseline(
    file_value: Any, flag_value: str | None, axes: Mapping[str, Axis], where: str
) -> tuple[tuple[str, str], ...] | None:
    if flag_value is not None:
        pairs = parse_baseline(flag_value)
    elif file_value is None:
        return None
    elif isinstance(file_value, str):
        pairs = parse_baseline(file_value)
    elif isinstance(file_value, dict):
        pairs = [(str(k), v) for k, v in file_value.items()]
    else:
        raise ConfigError(f'{where}: baseline must be a table or text such as "map=topological,planning=adaptive"')
    out = []
    for key, value in pairs:
        name = field_for(key, "--baseline")
        if name not in axes:
            raise ConfigError(
                f"--baseline names {key}, which is not in the grid ({', '.join(a.key for a in axes.values())})"
            )
        out.append((flag_of(name), value_text(coerce(name, value, "--baseline"))))
    return tuple(out)
