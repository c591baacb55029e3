"""What a flight measured, from the vehicles' TELEMETRY: the run directory, summary.json and the table.

`FlightRecorder` is fed once per control tick with the positions the vehicles reported (never the
plan): δpf is the formation error with the actual leader positions, from ticks where every vehicle's
position is fresh (a held formation waiting for a stale vehicle does not count): `max_dpf_m`/`mean_dpf_m`
count from `dpf_settle_s` after the formation maneuver started (`start_maneuver`; the first tick if it
is never called), the issue's "after the first 10 s"; `max_dpf_all_m` is the peak over every fresh tick,
assembly included, so nothing is hidden. It also keeps the loop's period statistics (vehicle and ground
seconds) and overruns, and the live clearance / separation signals for the sinks. The safety numbers of
the summary (separation, clearance) are not the recorder's: they come from every reported position,
time-aligned, in `verdict.py`. `run_directory` makes `runs/<mission>-<timestamp>/`; `write_summary`
writes summary.json.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mavformation.formation.metrics import formation_error_m, min_separation_m
from mavformation.formation.stress import FormationGraph
from mavformation.world import World

FloatArray = NDArray[np.float64]

DPF_SETTLE_S = 10.0
REASON_WIDTH = 72  # characters of a text cell in the table
TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    # (summary key, header, format)
    ("mission", "mission", "s"),
    ("success", "ok", "s"),
    ("sim_duration_s", "sim s", ".1f"),
    ("wall_s", "wall s", ".1f"),
    ("real_time_factor", "rtf", ".2f"),
    ("min_clearance_m", "clear m", ".2f"),
    ("min_separation_m", "sep m", ".2f"),
    ("max_dpf_m", "max dpf", ".3f"),
    ("mean_dpf_m", "mean dpf", ".3f"),
    ("loop_jitter_ms", "jitter ms", ".1f"),
    ("reason", "reason", "s"),
)


def _stats(values: list[float], scale: float = 1.0) -> dict[str, float | None]:
    if not values:
        return {"mean": None, "std": None, "p99": None, "max": None}
    arr = np.asarray(values, dtype=np.float64) * scale
    return {"mean": round(float(arr.mean()), 3), "std": round(float(arr.std()), 3),
            "p99": round(float(np.percentile(arr, 99)), 3), "max": round(float(arr.max()), 3)}


@dataclass(slots=True)
class FlightRecorder:
    """Accumulates the formation numbers and the loop statistics of one flight, tick by tick.

    The live clearance and separation (for the sinks only) are computed every `live_clearance_every` /
    `live_separation_every` ticks, so the control loop does not pay for them on the ticks in between.
    """

    world: World
    graph: FormationGraph
    vehicle_radius_m: float
    rate_hz: float
    separation_m: float = 0.0  # d_sep, for the verdict (verdict.py)
    dpf_settle_s: float = DPF_SETTLE_S
    live_separation_every: int = 1
    live_clearance_every: int = 10
    ticks: int = 0
    overruns: int = 0
    overrun_s: float = 0.0
    stale_ticks: int = 0
    dpf_values: list[float] = field(default_factory=list)
    periods_vehicle_s: list[float] = field(default_factory=list)
    periods_wall_s: list[float] = field(default_factory=list)
    max_dpf_all_m: float | None = None
    _maneuver_start_s: float | None = None
    _first_s: float | None = None
    _last: tuple[float, float] | None = None

    def record(self, vehicle_s: float, wall_s: float, positions_xy_m: FloatArray, *,
               fresh: bool = True) -> dict[str, float]:
        """One tick's telemetry positions (N, 2, core frame); returns this tick's signals. `fresh`: every
        vehicle's position is current (False while the formation holds for a stale one)."""
        if self._maneuver_start_s is None and self._last is None:
            self._maneuver_start_s = vehicle_s  # until start_maneuver says otherwise
        if self._first_s is None:
            self._first_s = vehicle_s
        if self._last is not None:
            self.periods_vehicle_s.append(vehicle_s - self._last[0])
            self.periods_wall_s.append(wall_s - self._last[1])
        self._last = (vehicle_s, wall_s)
        p = np.asarray(positions_xy_m, dtype=np.float64)
        dpf = formation_error_m(self.graph, p)
        if fresh:
            self.max_dpf_all_m = dpf if self.max_dpf_all_m is None else max(self.max_dpf_all_m, dpf)
            if self._maneuver_start_s is not None and vehicle_s - self._maneuver_start_s >= self.dpf_settle_s:
                self.dpf_values.append(dpf)
        else:
            self.stale_ticks += 1
        signals = {"dpf_actual": dpf}
        if self.ticks % self.live_separation_every == 0:
            signals["min_separation_m"] = min_separation_m(p)
        if self.ticks % self.live_clearance_every == 0:
            leaders = list(self.graph.shape.leaders)
            points = np.vstack([p, p[leaders].mean(axis=0)[None, :]])
            distance = self.world.distance(points)
            signals["clearance_closest_m"] = float(np.min(distance[:-1])) - self.vehicle_radius_m
            signals["clearance_centroid_m"] = float(distance[-1])
        self.ticks += 1
        return signals

    def start_maneuver(self, vehicle_s: float) -> None:
        """The formation maneuver (after the assembly) starts now: δpf settles from here."""
        self._maneuver_start_s = vehicle_s
        self.dpf_values.clear()

    def note_overrun(self, lateness_s: float) -> None:
        """A tick started `lateness_s` vehicle seconds after its period (the reference was slowed)."""
        self.overruns += 1
        self.overrun_s += lateness_s

    def loop_stats(self) -> dict[str, Any]:
        nominal_ms = 1000.0 / self.rate_hz
        jitter = [abs(p * 1000.0 - nominal_ms) for p in self.periods_vehicle_s]
        return {"rate_hz": self.rate_hz, "ticks": self.ticks, "overruns": self.overruns,
                "overrun_s": round(self.overrun_s, 3), "stale_ticks": self.stale_ticks,
                "period_vehicle_ms": _stats(self.periods_vehicle_s, 1000.0),
                "period_wall_ms": _stats(self.periods_wall_s, 1000.0),
                "jitter_vehicle_ms": _stats(jitter)}

    def aligned_numbers(self, times_s: FloatArray, positions_xy_m: FloatArray) -> dict[str, Any]:
        """δpf over positions taken at the same vehicle times (`verdict.Aligned.fully_observed`), in the
        recorder's windows: from `dpf_settle_s` after the maneuver started, and over the whole loop."""
        if self._first_s is None or self._last is None:
            return self.numbers()
        start, end = self._first_s, self._last[0]
        maneuver = self._maneuver_start_s if self._maneuver_start_s is not None else start
        settled = maneuver + self.dpf_settle_s
        dpf = np.array([formation_error_m(self.graph, p) for p in positions_xy_m])
        loop = dpf[(times_s >= start) & (times_s <= end)]
        after = dpf[(times_s >= settled) & (times_s <= end)]
        return {"max_dpf_m": round(float(after.max()), 4) if after.size else None,
                "mean_dpf_m": round(float(after.mean()), 4) if after.size else None,
                "max_dpf_all_m": round(float(loop.max()), 4) if loop.size else None}

    def numbers(self) -> dict[str, Any]:
        """δpf of the ticks' snapshots (reports of slightly different ages; the live signal)."""
        return {
            "max_dpf_m": round(max(self.dpf_values), 4) if self.dpf_values else None,
            "mean_dpf_m": round(float(np.mean(self.dpf_values)), 4) if self.dpf_values else None,
            "max_dpf_all_m": None if self.max_dpf_all_m is None else round(self.max_dpf_all_m, 4),
        }


def run_directory(mission_name: str, out: str | Path | None, *, root: str | Path = "runs",
                  now: float | None = None) -> Path:
    """`out` if given (created), else `root/<mission>-<YYYYmmdd-HHMMSS>` (suffixed -2, -3... if taken)."""
    if out is not None:
        path = Path(out)
        path.mkdir(parents=True, exist_ok=True)
        return path
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    base = Path(root) / f"{mission_name}-{stamp}"
    path, k = base, 1
    while True:
        try:
            path.mkdir(parents=True, exist_ok=False)
            return path
        except FileExistsError:
            k += 1
            path = base.with_name(f"{base.name}-{k}")


def _json_ready(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_ready(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_summary(path: str | Path, summary: dict[str, Any]) -> Path:
    """Write summary.json (non-finite numbers become null)."""
    target = Path(path)
    target.write_text(json.dumps(_json_ready(summary), indent=2) + "\n", encoding="utf-8")
    return target


def _cell(value: Any, fmt: str) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "NO"
    if fmt != "s" and isinstance(value, int | float):
        return format(value, fmt)
    text = str(value)
    # the outcome line under the table prints a long reason whole
    return text if len(text) <= REASON_WIDTH else text[: REASON_WIDTH - 1] + "…"


def format_table(rows: list[dict[str, Any]]) -> str:
    """A plain-text table of summary rows (the columns of TABLE_COLUMNS)."""
    cells = [[header for _, header, _ in TABLE_COLUMNS]]
    for row in rows:
        cells.append([_cell(row.get(key), fmt) for key, _, fmt in TABLE_COLUMNS])
    widths = [max(len(r[c]) for r in cells) for c in range(len(TABLE_COLUMNS))]
    lines = ["  ".join(text.ljust(w) for text, w in zip(r, widths, strict=True)).rstrip() for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
