"""The sweep spec (TOML, schema_version 1): what to run, validated before any worker starts.

    schema_version = 1
    kind = "flight"                    # or "plan"
    missions = ["../random_dense.toml"]  # relative to this file, or absolute
    maps = [0, 1, 2]                   # optional: map indices of random-map missions
    seeds = [0, 1]                     # planner seed (and, for flights, the simulator's loss seed)
    [grid]                             # `fly` / `plan` option names (argparse dests), each with a list
    follower_law = ["target", "consensus"]
    loss = [0.0, 0.1, 0.3]

Grid keys are checked against the real options of `mavformation fly` (kind flight) or `mavformation
plan` (kind plan), and every value through the option's own type and choices, so a sweep accepts exactly
what the command line accepts. Errors are `MissionError`s: one line naming the spec file, the key and the
value, like a mission file's.
"""

from __future__ import annotations

import argparse
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from mavformation.errors import MissionError
from mavformation.mission import _Reader, load_mission
from mavformation.sweep.options import GridOption, check_value, sweep_options

SCHEMA_VERSION = 1
Kind = Literal["plan", "flight"]
KINDS: tuple[Kind, ...] = ("plan", "flight")
_TOP_KEYS = ("schema_version", "kind", "description", "missions", "maps", "seeds", "grid")
GridValue = str | int | float | bool


@dataclass(frozen=True, slots=True)
class SweepSpec:
    """A validated spec. `grid` maps an option dest to its converted values (in the spec's order)."""

    source: Path
    kind: Kind
    missions: tuple[Path, ...]
    maps: tuple[int, ...]  # empty = each mission's own (default) map
    seeds: tuple[int, ...]
    grid: tuple[tuple[str, tuple[GridValue, ...]], ...]
    description: str = ""


def load_spec(path: Path) -> SweepSpec:
    """Read and validate a spec file; MissionError (one line) on anything wrong."""
    source = str(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except OSError as exc:
        raise MissionError(source, "", f"cannot read the file ({exc.strerror})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(source, "", f"not valid TOML: {exc}") from exc
    return parse_spec(data, path)


def parse_spec(data: Mapping[str, Any], path: Path) -> SweepSpec:
    reader = _Reader(str(path))
    top = reader.table(data, "", _TOP_KEYS)
    version = reader.require(top, "schema_version", "")
    if isinstance(version, bool) or version != SCHEMA_VERSION:
        raise reader.fail("schema_version", f"unsupported (this reader knows version {SCHEMA_VERSION})",
                          version)
    kind = reader.require(top, "kind", "")
    if kind not in KINDS:
        raise reader.fail("kind", f"must be one of {', '.join(map(repr, KINDS))}", kind)
    description = reader.string(top.get("description", ""), "description")
    raw_missions = reader.array(reader.require(top, "missions", ""), "missions")
    if not raw_missions:
        raise reader.fail("missions", "must name at least one mission file")
    missions = tuple(_resolve(path, reader.string(m, f"missions[{k}]")) for k, m in enumerate(raw_missions))
    maps = tuple(_non_negative(reader, v, f"maps[{k}]")
                 for k, v in enumerate(reader.array(top.get("maps", []), "maps")))
    seeds = tuple(_non_negative(reader, v, f"seeds[{k}]")
                  for k, v in enumerate(reader.array(top.get("seeds", [0]), "seeds")))
    if not seeds:
        raise reader.fail("seeds", "must list at least one seed")
    for name, values in (("missions", missions), ("maps", maps), ("seeds", seeds)):
        if len(set(values)) != len(values):
            raise reader.fail(name, "duplicate value", [str(v) if isinstance(v, Path) else v for v in values])
    options = sweep_options(kind)
    raw_grid = reader.table(top.get("grid", {}), "grid", tuple(options))
    grid = tuple((key, _grid_values(reader, kind, options[key], value, f"grid.{key}"))
                 for key, value in raw_grid.items())
    for k, mission in enumerate(missions):
        _check_mission(mission, maps, f"missions[{k}]", reader)
    return SweepSpec(path, kind, missions, maps, seeds, grid, description)


def _resolve(spec_path: Path, text: str) -> Path:
    mission = Path(text).expanduser()
    return mission if mission.is_absolute() else (spec_path.parent / mission).resolve()


def _non_negative(reader: _Reader, value: object, path: str) -> int:
    number = reader.integer(value, path)
    if number < 0:
        raise reader.fail(path, "must be >= 0", number)
    return number


def _grid_values(reader: _Reader, kind: Kind, option: GridOption, raw: object, path: str
                 ) -> tuple[GridValue, ...]:
    values = reader.array(raw, path)
    if not values:
        raise reader.fail(path, "must list at least one value")
    out = tuple(_grid_value(reader, option, v, f"{path}[{k}]") for k, v in enumerate(values))
    for k, value in enumerate(out):
        try:
            check_value(kind, option.dest, value)
        except ValueError as exc:  # its message names the value
            raise reader.fail(f"{path}[{k}]", str(exc)) from None
    if len(set(out)) != len(out):
        raise reader.fail(path, "duplicate value", values)
    return out


def _grid_value(reader: _Reader, option: GridOption, value: object, path: str) -> GridValue:
    """The value as the command line would have it: through the option's type and choices."""
    if option.flag:
        if not isinstance(value, bool):
            raise reader.fail(path, f"must be true or false (the {option.flag_name} flag)", value)
        return value
    if isinstance(value, bool) or not isinstance(value, str | int | float):
        raise reader.fail(path, "must be a string or a number", value)
    try:
        converted: GridValue = option.convert(value)
    except (argparse.ArgumentTypeError, TypeError, ValueError) as exc:
        raise reader.fail(path, f"not a valid {option.flag_name} value: {exc}", value) from None
    if option.choices and converted not in option.choices:
        raise reader.fail(path, f"must be one of {', '.join(map(repr, option.choices))}", value)
    return converted


def _check_mission(mission: Path, maps: tuple[int, ...], path: str, reader: _Reader) -> None:
    """Each mission loads (its own one-line error otherwise), with the lowest and highest map asked for."""
    if not mission.is_file():
        raise reader.fail(path, "no such mission file", str(mission))
    for index in sorted({min(maps), max(maps)}) if maps else (None,):
        load_mission(mission, map_index=index)
