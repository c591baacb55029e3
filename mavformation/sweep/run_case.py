"""One sweep case, run inside a worker: a pure function of the case, returning its result row.

A plan case is one run of the planner benchmark (`bench.planners.plan_record`: free space, the planner,
post-processing, the optimal reference). A flight case is `mavformation fly` (`runtime.session.
fly_mission`) with the case's settings: its own built-in simulator on free loopback ports, in lockstep,
inside this worker, so parallel flights on a loaded machine slow down instead of flying on stale
setpoints. Whatever goes wrong in a case (a refused setting, a simulator that does not start, a bug)
becomes its row — `success` false, `reason` and `error` naming it — never an exception that loses the
sweep.
"""

from __future__ import annotations

import asyncio
import dataclasses
import functools
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

from mavformation.mission import Mission, load_mission
from mavformation.sweep.cases import Case
from mavformation.sweep.options import case_namespace

# sweep flights run at this lockstep speed-up unless the grid sets `speedup`: lockstep keeps them valid
# on a loaded machine, and a sweep wants throughput, not a watchable flight
SWEEP_SPEEDUP = 10.0


@dataclasses.dataclass(frozen=True, slots=True)
class FlightSettings:
    """How a sweep flies its flight cases (the same for every case of a sweep).

    runs_dir: keep each flight's run directory as `<runs_dir>/<case_id>` (None: a temporary one, removed).
    record: also save flight.rrd there. wait_landed: wait for touchdown after the goal, as `fly` does;
    by default a sweep flight ends once every vehicle confirmed LAND (its private simulator is stopped
    then), which saves the ~14 vehicle s of descent from 10 m that no verdict number depends on.
    """

    runs_dir: str | None = None
    record: bool = False
    wait_landed: bool = False


def run_case(case: Case, flights: FlightSettings | None = None) -> dict[str, Any]:
    """The case's flat result row."""
    t0 = time.monotonic()
    try:
        row = _plan_row(case) if case.kind == "plan" else _flight_row(case, flights or FlightSettings())
    except Exception as exc:
        row = {"success": False, "reason": f"error: {type(exc).__name__}: {exc}",
               "error": traceback.format_exc(limit=-3)}
    return {**flatten(row), **case.fields(), "case_wall_s": round(time.monotonic() - t0, 3)}


@functools.lru_cache(maxsize=16)
def _mission(path: str, map_index: int | None) -> Mission:
    """A worker loads each (mission, map) once: missions are immutable, loading designs the formation."""
    return load_mission(path, map_index=map_index)


def _plan_row(case: Case) -> dict[str, Any]:
    from mavformation.bench.planners import plan_record  # noqa: PLC0415 - planning stack only

    args = case_namespace("plan", case.mission_path, dict(case.settings))
    mission = _mission(case.mission_path, case.map_index)
    config = mission.planner if args.planner is None else dataclasses.replace(mission.planner,
                                                                                algorithm=args.planner)
    row = plan_record(mission.name, mission, config, case.seed, raw=args.raw)
    row["reason"] = row["status"]
    return row


def _flight_row(case: Case, flights: FlightSettings) -> dict[str, Any]:
    from mavformation.commands.fly import request_from_args  # noqa: PLC0415 - loads the runtime
    from mavformation.runtime.session import fly_mission  # noqa: PLC0415

    settings = dict(case.settings)
    settings.setdefault("speedup", SWEEP_SPEEDUP)
    request = request_from_args(case_namespace("flight", case.mission_path, settings))
    # the seed is the planner's and the simulator's (its loss and jitter draws), so seeds sample both
    request = dataclasses.replace(
        request, map_index=case.map_index, overrides=dataclasses.replace(request.overrides, seed=case.seed),
        sim=dataclasses.replace(request.sim, seed=case.seed), rerun=None if flights.record else ("off",),
        flight={**request.flight, "wait_landed": flights.wait_landed})
    runs_dir = flights.runs_dir
    with tempfile.TemporaryDirectory(prefix="mavformation-sweep-") as scratch:
        out = Path(runs_dir) / case.case_id if runs_dir is not None else Path(scratch) / case.case_id
        summary = asyncio.run(fly_mission(dataclasses.replace(request, out=out))).summary
    if runs_dir is None:
        summary["files"] = None  # the run directory is gone
    minimum, required = summary["min_separation_m"], summary["separation_required_m"]
    summary["separation_breach"] = minimum is not None and minimum < required
    summary["plan_ms"] = 1e3 * summary["planner"]["plan_s"]
    return summary


def flatten(row: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested tables as dotted columns (`loop.overruns`); lists stay values (results.py stores them)."""
    out: dict[str, Any] = {}
    for key, value in row.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out
