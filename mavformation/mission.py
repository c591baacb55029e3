"""Mission files (TOML, schema_version 1) -> a frozen `Mission`: world, start/goal and every setting.

The schema is documented in `missions/README.md`. Parsing is strict: an unknown key at any level, a
wrong type (ints are accepted where floats are expected, never bools), a non-finite number, a bad
shape, an infeasible start/goal or a missing required key raises `MissionError(file, key.path, problem,
value)`. The settings tables are parsed generically from the config dataclasses' fields, so a field
added to `config.py` is a valid mission key at once.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

import numpy as np
from numpy.typing import NDArray

from mavformation.config import (
    ControlConfig,
    FormationConfig,
    MotionConfig,
    PlannerConfig,
    VehiclesConfig,
    planner_inflation_m,
)
from mavformation.errors import FormationError, GeometryError, MissionError
from mavformation.formation.design import complete_design
from mavformation.formation.shape import build_shape
from mavformation.formation.stress import FormationGraph, build_graph
from mavformation.formation.stress_select import ProgressFn
from mavformation.geometry import Circle, Obstacle, Polygon, rectangle
from mavformation.random_maps import RandomMapSpec, generate_random_map
from mavformation.world import Bounds, FreeSpace, World

FloatArray = NDArray[np.float64]
Converter = Callable[[object, str], Any]
SCHEMA_VERSION = 1
MAX_SYSID = 254  # MAVLink system ids are one byte; 0 is broadcast and 255 the GCS by convention

_TOP_KEYS = ("schema_version", "name", "description", "start", "goal", "world", "planner", "formation",
             "motion", "control", "vehicles")
_WORLD_KEYS = ("bounds", "obstacles", "random")
_OBSTACLE_KEYS = {"circle": ("kind", "center", "radius_m"),
                  "rectangle": ("kind", "center", "size_m", "angle_deg"),
                  "polygon": ("kind", "vertices")}


@dataclass(frozen=True, slots=True, eq=False)
class Mission:
    """A validated mission. Positions in the core frame (x east, y north, metres)."""

    name: str
    description: str
    source: str
    world: World
    start_xy_m: FloatArray
    goal_xy_m: FloatArray
    planner: PlannerConfig
    formation: FormationConfig
    motion: MotionConfig
    control: ControlConfig
    vehicles: VehiclesConfig
    map_index: int | None = None
    graph: FormationGraph | None = None  # the formation's weights, computed once when the file is read

    def __post_init__(self) -> None:
        for name in ("start_xy_m", "goal_xy_m"):
            arr = np.array(getattr(self, name), dtype=np.float64).reshape(2)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def formation_graph(self) -> FormationGraph:
        """The weights of `formation`: the ones computed at load unless the formation was replaced since."""
        f, g = self.formation, self.graph
        if (g is not None and g.kind == f.laplacian and g.shape.leaders == f.leaders
                and set(g.shape.edges) == {(min(a, b), max(a, b)) for a, b in f.edges}
                and np.array_equal(g.shape.positions_m, f.positions_m)):
            return g
        return build_graph(build_shape(f), f.laplacian)

    @property
    def planner_inflation_m(self) -> float:
        """ρ_infl (docs/algorithms.md §1) for this mission's formation."""
        return planner_inflation_m(self.formation)

    def free_space(self) -> FreeSpace:
        """The planner's configuration space (builds its distance grid: keep the result)."""
        return self.world.free_space(self.planner_inflation_m)


class _Reader:
    """Typed access to one mission's raw TOML data; every failure names the file and key path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, problem: str, value: object = None) -> MissionError:
        return MissionError(self.source, path, problem, value)

    def table(self, value: object, path: str, allowed: tuple[str, ...]) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(path, "must be a table", value)
        for key in value:
            if key not in allowed:
                where = f"{path}.{key}" if path else key
                raise self.fail(where, f"unknown key (allowed: {', '.join(allowed)})")
        return value

    def require(self, table: Mapping[str, Any], key: str, path: str) -> Any:
        if key not in table:
            raise self.fail(f"{path}.{key}" if path else key, "missing required key")
        return table[key]

    def number(self, value: object, path: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(path, "must be a number", value)
        if not math.isfinite(value):
            raise self.fail(path, "must be finite", value)
        return float(value)

    def integer(self, value: object, path: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(path, "must be an integer", value)
        return value

    def string(self, value: object, path: str) -> str:
        if not isinstance(value, str):
            raise self.fail(path, "must be a string", value)
        return value

    def array(self, value: object, path: str) -> list[Any]:
        if not isinstance(value, list):
            raise self.fail(path, "must be an array", value)
        return value

    def numbers(self, value: object, path: str, length: int) -> list[float]:
        items = self.array(value, path)
        if len(items) != length:
            raise self.fail(path, f"must have {length} numbers", value)
        return [self.number(v, f"{path}[{k}]") for k, v in enumerate(items)]

    def points(self, value: object, path: str) -> FloatArray:
        rows = self.array(value, path)
        return np.array([self.numbers(r, f"{path}[{k}]", 2) for k, r in enumerate(rows)], dtype=np.float64)

    def typed(self, value: object, hint: Any, path: str) -> Any:
        """Convert a TOML value to a dataclass field type: bool, int, float, str, Literal, X | None,
        tuple[int, ...]."""
        origin = get_origin(hint)
        if origin in (Union, types.UnionType):  # `float | None`: TOML has no null, so present = X
            (inner,) = (a for a in get_args(hint) if a is not type(None))
            return self.typed(value, inner, path)
        if origin is Literal:
            choices = get_args(hint)
            if value not in choices or not isinstance(value, str):
                raise self.fail(path, f"must be one of {', '.join(map(repr, choices))}", value)
            return value
        if origin is tuple:
            return tuple(self.integer(v, f"{path}[{k}]") for k, v in enumerate(self.array(value, path)))
        if hint is bool:
            if not isinstance(value, bool):
                raise self.fail(path, "must be true or false", value)
            return value
        if hint is int:
            return self.integer(value, path)
        if hint is float:
            return self.number(value, path)
        if hint is str:
            return self.string(value, path)
        raise self.fail(path, f"unsupported setting type {hint!r}")  # a config.py field we cannot read

    def settings(self, cls: type[Any], raw: object, section: str,
                 special: Mapping[str, tuple[str, Converter]] | None = None) -> Any:
        """Build config dataclass `cls` from table `raw`. `special` maps a TOML key to the field it
        fills and a converter (for keys that differ from the field: positions, 1-based indices)."""
        special = special or {}
        by_field = {field_name: key for key, (field_name, _) in special.items()}
        fields = [f for f in dataclasses.fields(cls) if f.init]
        allowed = tuple(by_field.get(f.name, f.name) for f in fields)
        table = self.table({} if raw is None else raw, section, allowed)
        hints = get_type_hints(cls)
        kwargs: dict[str, Any] = {}
        for key, value in table.items():
            path = f"{section}.{key}"
            if key in special:
                field_name, convert = special[key]
                kwargs[field_name] = convert(value, path)
            else:
                kwargs[key] = self.typed(value, hints[key], path)
        for f in fields:
            if (f.name not in kwargs and f.default is dataclasses.MISSING
                    and f.default_factory is dataclasses.MISSING):
                raise self.fail(f"{section}.{by_field.get(f.name, f.name)}", "missing required key")
        try:
            return cls(**kwargs)
        except ValueError as exc:
            head, _, problem = str(exc).partition(": ")
            key_path = head if head.startswith(section) and problem else section
            raise self.fail(key_path, problem or str(exc)) from exc


def _formation(reader: _Reader, raw: object, progress: ProgressFn | None
               ) -> tuple[FormationConfig, FormationGraph]:
    def leaders(value: object, path: str) -> tuple[int, ...]:
        items = reader.array(value, path)
        return tuple(reader.integer(v, f"{path}[{k}]") - 1 for k, v in enumerate(items))

    def edges(value: object, path: str) -> tuple[tuple[int, int], ...]:
        out = []
        for k, pair in enumerate(reader.array(value, path)):
            items = reader.array(pair, f"{path}[{k}]")
            if len(items) != 2:
                raise reader.fail(f"{path}[{k}]", "an edge is a pair [i, j] of agent numbers", pair)
            i, j = (reader.integer(v, f"{path}[{k}][{m}]") for m, v in enumerate(items))
            if i == j:
                raise reader.fail(f"{path}[{k}]", "an edge joins two different agents", pair)
            out.append((i - 1, j - 1))
        return tuple(out)

    if raw is None:
        raise reader.fail("formation", "missing required table")
    result: FormationConfig = reader.settings(
        FormationConfig, raw, "formation",
        {"positions": ("positions_m", reader.points), "leaders": ("leaders", leaders),
         "edges": ("edges", edges)})
    if result.count > MAX_SYSID:  # before any stress work: 300 vehicles would take a minute to refuse
        raise reader.fail("formation.positions", f"{result.count} vehicles, but one MAVLink network has "
                          f"system ids 1..{MAX_SYSID}: fly at most {MAX_SYSID} per mission (see "
                          f"missions/README.md, 'More than 254 vehicles')")
    # leaders and edges left out are chosen/generated; then the design checks of the formation layer
    # (leaders spanning the plane, degrees, a PSD stress of the right rank, Ω_ff ≻ 0): a mission that
    # could never fly fails when it is read, naming its file (1 ms for 7 vehicles, ~1 s for 100)
    try:
        result = complete_design(result)
        graph = build_graph(build_shape(result), result.laplacian, progress)
    except FormationError as exc:
        head, _, problem = str(exc).partition(": ")
        key_path = head if head.startswith("formation") and problem else "formation"
        raise reader.fail(key_path, problem or str(exc)) from exc
    return result, graph


def _obstacle(reader: _Reader, raw: object, path: str) -> Obstacle:
    if not isinstance(raw, Mapping):
        raise reader.fail(path, "must be a table", raw)
    kind = reader.string(reader.require(raw, "kind", path), f"{path}.kind")
    if kind not in _OBSTACLE_KEYS:
        raise reader.fail(f"{path}.kind", f"must be one of {', '.join(_OBSTACLE_KEYS)}", kind)
    table = reader.table(raw, path, _OBSTACLE_KEYS[kind])
    try:
        if kind == "circle":
            center = reader.numbers(reader.require(table, "center", path), f"{path}.center", 2)
            radius = reader.number(reader.require(table, "radius_m", path), f"{path}.radius_m")
            return Circle(np.array(center), radius)
        if kind == "rectangle":
            center = reader.numbers(reader.require(table, "center", path), f"{path}.center", 2)
            size = reader.numbers(reader.require(table, "size_m", path), f"{path}.size_m", 2)
            angle = reader.number(table.get("angle_deg", 0.0), f"{path}.angle_deg")
            return rectangle(center, size, math.radians(angle))
        return Polygon(reader.points(reader.require(table, "vertices", path), f"{path}.vertices"))
    except GeometryError as exc:
        raise reader.fail(path, str(exc)) from exc


def _random_spec(reader: _Reader, raw: object) -> RandomMapSpec:
    def region(value: object, path: str) -> Bounds:
        x0, x1, y0, y1 = reader.numbers(value, path, 4)
        try:
            return Bounds(x0, x1, y0, y1)
        except GeometryError as exc:
            raise reader.fail(path, str(exc), value) from exc

    spec: RandomMapSpec = reader.settings(RandomMapSpec, raw, "world.random", {"region": ("region", region)})
    return spec


def _world(reader: _Reader, raw: object, rho_m: float, anchors: FloatArray, map_index: int | None
           ) -> tuple[World, int | None]:
    table = reader.table(reader.require({"world": raw} if raw is not None else {}, "world", ""),
                         "world", _WORLD_KEYS)
    bounds_raw = reader.require(table, "bounds", "world")
    x0, x1, y0, y1 = reader.numbers(bounds_raw, "world.bounds", 4)
    try:
        bounds = Bounds(x0, x1, y0, y1)
    except GeometryError as exc:
        raise reader.fail("world.bounds", str(exc), bounds_raw) from exc
    obstacles = [_obstacle(reader, o, f"world.obstacles[{k}]")
                 for k, o in enumerate(reader.array(table.get("obstacles", []), "world.obstacles"))]
    if "random" not in table:
        if map_index is not None:
            raise reader.fail("world.random", "map_index given but the mission has no random map block",
                              map_index)
        return World(bounds, tuple(obstacles)), None
    spec = _random_spec(reader, table["random"])
    index = 0 if map_index is None else map_index
    if not 0 <= index < spec.maps:
        raise reader.fail("world.random.maps", f"map_index must lie in 0..{spec.maps - 1}", index)
    try:
        generated = generate_random_map(spec, index, bounds=bounds, start_xy_m=anchors[0],
                                        goal_xy_m=anchors[1], rho_m=rho_m)
    except GeometryError as exc:
        raise reader.fail("world.random", str(exc)) from exc
    return World(bounds, (*obstacles, *generated.obstacles)), index


def _check_endpoint(reader: _Reader, world: World, xy: FloatArray, key: str, rho_m: float) -> None:
    shrunk = world.bounds.shrink(rho_m)
    if not bool(shrunk.contains(xy)[0]):
        box = f"[{shrunk.xmin}, {shrunk.xmax}] x [{shrunk.ymin}, {shrunk.ymax}]"
        raise reader.fail(key, f"outside the workspace shrunk by the inflation {rho_m:.2f} m ({box})",
                          xy.tolist())
    d, _, idx = world.nearest(xy)
    if float(d[0]) < rho_m:
        raise reader.fail(key, f"inside obstacle {int(idx[0])} inflated by {rho_m:.2f} m "
                               f"(distance {float(d[0]):.2f} m)", xy.tolist())


def parse_mission(data: Mapping[str, Any], source: str, map_index: int | None = None,
                  progress: ProgressFn | None = None) -> Mission:
    """Validate raw TOML data (already decoded) into a Mission; `source` names it in errors; `progress`
    receives the formation engine's progress lines (large formations take seconds)."""
    reader = _Reader(source)
    top = reader.table(data, "", _TOP_KEYS)
    version = reader.require(top, "schema_version", "")
    if isinstance(version, bool) or version != SCHEMA_VERSION:
        raise reader.fail("schema_version", f"unsupported (this reader knows version {SCHEMA_VERSION})",
                          version)
    name = reader.string(reader.require(top, "name", ""), "name")
    description = reader.string(top.get("description", ""), "description")
    start = np.array(reader.numbers(reader.require(top, "start", ""), "start", 2))
    goal = np.array(reader.numbers(reader.require(top, "goal", ""), "goal", 2))
    planner: PlannerConfig = reader.settings(PlannerConfig, top.get("planner"), "planner")
    formation, graph = _formation(reader, top.get("formation"), progress)
    motion: MotionConfig = reader.settings(MotionConfig, top.get("motion"), "motion")
    control: ControlConfig = reader.settings(ControlConfig, top.get("control"), "control")
    vehicles: VehiclesConfig = reader.settings(VehiclesConfig, top.get("vehicles"), "vehicles")
    if vehicles.sysids and len(vehicles.sysids) != formation.count:
        raise reader.fail("vehicles.sysids", f"must list one system id per agent ({formation.count})",
                          list(vehicles.sysids))
    try:
        rho = planner_inflation_m(formation)
    except ValueError as exc:  # nominal positions too close for the certified pair distance
        raise reader.fail("formation.positions", str(exc).removeprefix("formation: "),
                          formation.positions_m.tolist()) from exc
    world, index = _world(reader, top.get("world"), rho, np.array([start, goal]), map_index)
    _check_endpoint(reader, world, start, "start", rho)
    _check_endpoint(reader, world, goal, "goal", rho)
    return Mission(name, description, source, world, start, goal, planner, formation, motion, control,
                   vehicles, index, graph)


# where the vehicles start: the simulator spawns from the file itself, and preflight's home check and a
# SITL fleet's homes (`mavformation homes`) come from it, so a command line must not move them
_UNSETTABLE = ("start", "formation.positions", "vehicles.home_lat_deg", "vehicles.home_lon_deg",
               "vehicles.home_alt_m")


def load_mission(path: str | Path, *, map_index: int | None = None, progress: ProgressFn | None = None,
                 settings: Sequence[str] = ()) -> Mission:
    """Read and validate a mission file; `map_index` selects a map of a random-map mission (default 0);
    `settings`: `KEY=VALUE` replacements (`--set formation.separation_m=1.0`), VALUE in TOML syntax."""
    source = str(path)
    try:
        with Path(path).open("rb") as f:
            data = tomllib.load(f)
    except OSError as exc:
        raise MissionError(source, "", f"cannot read the file ({exc.strerror})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(source, "", f"not valid TOML: {exc}") from exc
    for setting in settings:
        _apply_setting(data, setting, source)
    return parse_mission(data, source, map_index, progress)


def _apply_setting(data: dict[str, Any], setting: str, source: str) -> None:
    key, sep, text = setting.partition("=")
    key = key.strip()
    if not sep or not key:
        raise MissionError(source, "--set", f"expected KEY=VALUE, got {setting!r}")
    if key in _UNSETTABLE:
        raise MissionError(source, key, "--set cannot move where the vehicles start (the simulator and the "
                           "home checks read the file): edit the mission file")
    try:
        value = tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        raise MissionError(source, key, f"--set value {text!r} is not a TOML value "
                           "(numbers as 1.5, strings in quotes, lists as [1, 2])") from None
    *tables, leaf = key.split(".")
    table = data
    for depth, name in enumerate(tables):
        table = table.setdefault(name, {})
        if not isinstance(table, dict):
            raise MissionError(source, ".".join(tables[:depth + 1]), "--set: not a table")
    table[leaf] = value
