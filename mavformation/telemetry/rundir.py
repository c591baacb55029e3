"""The run directory's plain-data files, written by a sink and read by `mavformation report`.

A flight's run directory holds `flight.tlog`, `flight.rrd`, `summary.json` (the runtime's) and the two
files of this module, which `RunDirectorySink` writes when added to the flight's `FanoutSink`:

`scene.json` — what the map needs, core frame (x east, y north, metres):
    {"bounds": [xmin, xmax, ymin, ymax], "circles": [[x, y, r], ...], "polygons": [[[x, y], ...], ...],
     "inflation_m": ρ, "start_xy_m": [x, y], "goal_xy_m": [x, y], "sysids": [...], "leaders": [...],
     "edges": [[sysid, sysid], ...], "raw_path_xy_m": [[x, y], ...], "pruned_xy_m": [...],
     "tape_xy_m": [[x, y], ...]}          (keys appear once the sink has received them)

`timeseries.csv` — one row per control tick, header first, empty cell = unknown:
    t_s                                   vehicle clock of the tick
    x_<sysid>_m, y_<sysid>_m, alt_<sysid>_m   each vehicle's position (core frame, altitude up)
    spx_<sysid>_m, spy_<sysid>_m          its position setpoint (core frame)
    then every name of `sink.SIGNAL_NAMES` (dpf_actual, dpf_cmd, s_perp, s_par, sc, theta_rad,
    sigma_m, clearance_centroid_m, clearance_closest_m, min_separation_m)
Vehicles appear in formation order (`on_formation`; the first snapshot's sorted sysids otherwise).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mavformation.state import Setpoint, VehicleState
from mavformation.tape import PathTape
from mavformation.telemetry.scene import bounds_tuple, split_obstacles
from mavformation.telemetry.sink import SIGNAL_NAMES

FloatArray = NDArray[np.float64]
SCENE_FILE = "scene.json"
TIMESERIES_FILE = "timeseries.csv"


def _points(value: ArrayLike) -> list[list[float]]:
    out: list[list[float]] = np.asarray(value, dtype=np.float64).reshape(-1, 2).tolist()
    return out


def world_scene(world: Any, start_xy_m: ArrayLike | None, goal_xy_m: ArrayLike | None,
                inflation_m: float) -> dict[str, Any]:
    """The world keys of `scene.json` (start/goal only when given)."""
    circles, polygons = split_obstacles(world)
    scene: dict[str, Any] = {"bounds": list(bounds_tuple(world)),
                             "circles": [[float(c[0]), float(c[1]), r] for c, r in circles],
                             "polygons": [_points(p) for p in polygons], "inflation_m": float(inflation_m)}
    for key, value in (("start_xy_m", start_xy_m), ("goal_xy_m", goal_xy_m)):
        if value is not None:
            scene[key] = _points(value)[0]
    return scene


def _cell(value: float | None) -> str:
    return "" if value is None or not math.isfinite(value) else repr(float(value))


class RunDirectorySink:
    """A `TelemetrySink` writing `scene.json` and `timeseries.csv` into `run_dir` (created if needed).

    Rows are buffered by the csv writer's file and flushed every `flush_every_ticks` ticks.
    """

    def __init__(self, run_dir: str | Path, *, flush_every_ticks: int = 20) -> None:
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._scene: dict[str, Any] = {}
        self._sysids: list[int] = []
        self._file: IO[str] | None = None
        self._writer: Any = None
        self._rows = 0
        self._flush_every = flush_every_ticks

    def _save_scene(self) -> None:
        (self.run_dir / SCENE_FILE).write_text(json.dumps(self._scene, indent=1), encoding="utf-8")

    def on_world(self, world: Any, start_xy_m: ArrayLike, goal_xy_m: ArrayLike, *,
                 inflation_m: float = 0.0) -> None:
        self._scene.update(world_scene(world, start_xy_m, goal_xy_m, inflation_m))
        self._save_scene()

    def on_formation(self, sysids: Sequence[int], leader_sysids: Sequence[int],
                     edges: Sequence[tuple[int, int]]) -> None:
        if self._writer is None:
            self._sysids = [int(s) for s in sysids]
        self._scene.update(sysids=[int(s) for s in sysids], leaders=[int(s) for s in leader_sysids],
                           edges=[[int(a), int(b)] for a, b in edges])
        self._save_scene()

    def on_plan(self, plan: Any, tape: PathTape | None, *, pruned_xy_m: ArrayLike | None = None,
                footprint_xy_m: Sequence[ArrayLike] | None = None) -> None:
        raw = getattr(plan, "path_xy_m", None)
        if raw is not None:
            self._scene["raw_path_xy_m"] = _points(raw)
        if pruned_xy_m is not None:
            self._scene["pruned_xy_m"] = _points(pruned_xy_m)
        if tape is not None:
            self._scene["tape_xy_m"] = _points(tape.xy_m)
        self._save_scene()

    def on_assembly(self, tracks_xy_m: Mapping[int, ArrayLike]) -> None:
        self._scene["assembly_xy_m"] = {str(sysid): _points(track) for sysid, track in tracks_xy_m.items()}
        self._save_scene()

    def on_maneuver(self, maneuver: Any) -> None:
        """The profile is in the .rrd; the report plots the flown signals."""

    def _open(self, snapshot: Mapping[int, VehicleState]) -> None:
        if not self._sysids:
            self._sysids = sorted(snapshot)
        self._file = open(self.run_dir / TIMESERIES_FILE, "w", newline="", encoding="utf-8")  # noqa: SIM115
        header = ["t_s"]
        for s in self._sysids:
            header += [f"x_{s}_m", f"y_{s}_m", f"alt_{s}_m", f"spx_{s}_m", f"spy_{s}_m"]
        self._writer = csv.writer(self._file)
        self._writer.writerow(header + list(SIGNAL_NAMES))

    def on_tick(self, vehicle_time_s: float, snapshot: Mapping[int, VehicleState],
                setpoints: Mapping[int, Setpoint], signals: Mapping[str, float], *,
                targets_xy_m: Mapping[int, ArrayLike] | None = None) -> None:
        if self._writer is None:
            self._open(snapshot)
        row = [_cell(vehicle_time_s)]
        for s in self._sysids:
            state, sp = snapshot.get(s), setpoints.get(s)
            ned = state.position_ned_m if state is not None else None
            row += [_cell(ned[1]), _cell(ned[0]), _cell(-ned[2])] if ned is not None else ["", "", ""]
            spn = sp.position_ned_m if sp is not None else None
            row += [_cell(spn[1]), _cell(spn[0])] if spn is not None else ["", ""]
        row += [_cell(signals.get(name)) for name in SIGNAL_NAMES]
        self._writer.writerow(row)
        self._rows += 1
        if self._file is not None and self._rows % self._flush_every == 0:
            self._file.flush()

    def on_signals(self, vehicle_time_s: float, signals: Mapping[str, float]) -> None:
        """timeseries.csv keeps the sink cadence (positions with the signals); the .rrd has every tick."""

    def on_event(self, time_s: float, sysid: int | None, text: str, *, level: str = "INFO") -> None:
        """Events are in the tlog and the .rrd."""

    def on_frames(self, origins_ned_m: Mapping[int, ArrayLike]) -> None:
        """The rows come from snapshots (mission frame already); the frames are in summary.json."""

    def close(self) -> None:
        if self._file is not None and not self._file.closed:
            self._file.close()


@dataclass(frozen=True, slots=True)
class Timeseries:
    """`timeseries.csv` as arrays: t_s (T,), positions / setpoints (T, N, 2) core frame, signals (T,)."""

    t_s: FloatArray
    sysids: tuple[int, ...]
    positions_xy_m: FloatArray
    setpoints_xy_m: FloatArray
    signals: dict[str, FloatArray]


def read_timeseries(path: str | Path) -> Timeseries:
    """Parse a `timeseries.csv`; ValueError naming the file and column if it is malformed."""
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or header[0] != "t_s":
            raise ValueError(f"{path}: not a timeseries.csv (first column must be t_s)")
        table = [[float(c) if c else math.nan for c in row] for row in reader]
    data = np.asarray(table, dtype=np.float64).reshape(len(table), len(header))
    col = {name: k for k, name in enumerate(header)}
    sysids = tuple(int(name[2:-2]) for name in header if name.startswith("x_") and name.endswith("_m"))

    def pair(a: str, b: str) -> FloatArray:
        try:
            return np.stack([data[:, [col[a.format(s)], col[b.format(s)]]] for s in sysids], axis=1)
        except KeyError as exc:
            raise ValueError(f"{path}: missing column {exc.args[0]}") from None

    return Timeseries(t_s=data[:, 0], sysids=sysids, positions_xy_m=pair("x_{}_m", "y_{}_m"),
                      setpoints_xy_m=pair("spx_{}_m", "spy_{}_m"),
                      signals={n: data[:, col[n]] for n in SIGNAL_NAMES if n in col})


def read_scene(path: str | Path) -> dict[str, Any]:
    scene: dict[str, Any] = json.loads(Path(path).read_text(encoding="utf-8"))
    return scene
