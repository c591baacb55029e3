"""One `mavformation fly` run: mission -> plan -> run directory, sinks, simulator -> flight -> summary.

`fly_mission(request)` is the composition root of a flight (docs/architecture.md §1) and what the CLI, the
benchmark and the tests call. It loads the mission (with command-line overrides), prepares the plan and
the maneuver before any socket opens, creates the run directory (`runs/<mission>-<timestamp>/` or
`--out`), opens the sinks (`flight.tlog` through the bridge's frame tap, `flight.rrd` through the Rerun
sink, compacted on close, with every received position and each vehicle's link loss from a second
frame tap, `scene.json`/
`timeseries.csv` through the run-directory sink; all timed for `telemetry_overhead_ms`), starts the
built-in simulator unless endpoints were given, flies, and writes `summary.json`.

Results on every path: Ctrl-C / SIGTERM / SIGHUP (through the `AbortSwitch`, `abort.py`), the simulator
dying (watched: the flight aborts at once), link loss, a failsafe, a timeout, a safety breach and an
unexpected exception all end with the simulator stopped, the tlog flushed and closed, the Rerun sink
closed (a failure there is recorded, never allowed to skip the summary) and `summary.json` written.

The built-in simulator runs in lockstep (`SimOptions.lockstep`, default): the flight paces it, so its
vehicles wait for a late ground instead of flying on; `offboard_loss_timeout_s` (PX4 COM_OF_LOSS_T) is
set to the stale window plus the failsafe margin, so an outage shorter than the window resumes and a
longer one is the ground's controlled abort before the vehicle's failsafe (failsafe.py).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mavformation.bridge import Fleet
from mavformation.config import FollowerLaw, PlannerName, ShapeMode
from mavformation.errors import MavformationError, MissionError
from mavformation.fleetfile import FleetFile
from mavformation.formation.trajectory import maneuver_summary
from mavformation.mission import Mission, load_mission
from mavformation.preflight import (
    HOME_TOLERANCE_M,
    PreflightGate,
    PreflightReport,
    PreflightSettings,
    expectations,
)
from mavformation.progress import StatusLine
from mavformation.runtime.abort import AbortSwitch
from mavformation.runtime.failsafe import simulator_offboard_loss_timeout_s
from mavformation.runtime.flight import STALE_ABORT_S, FlightOptions, FlightOutcome, Progress, run_flight
from mavformation.runtime.prepare import Prepared, prepare_flight
from mavformation.runtime.simproc import SimOptions, SimProcess
from mavformation.runtime.summary import FlightRecorder, run_directory, write_summary
from mavformation.runtime.waypoint_transfer import upload_fleet
from mavformation.telemetry.overhead import TimedSink
from mavformation.telemetry.rundir import RunDirectorySink
from mavformation.telemetry.sink import FanoutSink, TelemetrySink
from mavformation.telemetry.tlog import TlogWriter
from mavformation.waypoints.export import ExportSettings, vehicle_plans

log = logging.getLogger(__name__)

TLOG_FILE = "flight.tlog"
RRD_FILE = "flight.rrd"
SUMMARY_FILE = "summary.json"
SIM_LOG_FILE = "sim.log"
FEEDFORWARD_HEADROOM = 2.0
FrameTap = Callable[[int, str, bytes], None]  # a bridge frame tap (timestamp_us, "in"|"out", frame)


@dataclass(frozen=True, slots=True)
class Overrides:
    """Command-line replacements for mission settings (None = keep the mission's)."""

    planner: PlannerName | None = None
    seed: int | None = None
    shape_mode: ShapeMode | None = None
    follower_law: FollowerLaw | None = None
    rate_hz: float | None = None

    def apply(self, mission: Mission) -> Mission:
        planner, formation, control = mission.planner, mission.formation, mission.control
        if self.planner is not None:
            planner = dataclasses.replace(planner, algorithm=self.planner)
        if self.seed is not None:
            planner = dataclasses.replace(planner, seed=self.seed)
        if self.shape_mode is not None:
            formation = dataclasses.replace(formation, shape_mode=self.shape_mode)
        if self.follower_law is not None:
            control = dataclasses.replace(control, follower_law=self.follower_law)
        if self.rate_hz is not None:
            control = dataclasses.replace(control, rate_hz=self.rate_hz)
        return dataclasses.replace(mission, planner=planner, formation=formation, control=control)


@dataclass(frozen=True, slots=True)
class FlyRequest:
    """Everything `mavformation fly` was asked to do.

    connect: None = start the built-in simulator with `sim`; else endpoints (template or list) of
        external vehicles. rerun: `--rerun` tokens (`["spawn"]`, `["off"]`...), None = save `flight.rrd`.
    """

    mission_path: Path
    map_index: int | None = None
    settings: tuple[str, ...] = ()  # `--set KEY=VALUE` replacements applied to the file before it is read
    overrides: Overrides = dataclasses.field(default_factory=Overrides)
    connect: str | None = None
    flavour: str = "auto"
    sim: SimOptions = dataclasses.field(default_factory=SimOptions)
    out: Path | None = None
    runs_root: Path = Path("runs")
    rerun: tuple[str, ...] | None = None
    flight: dict[str, Any] = dataclasses.field(default_factory=dict)  # extra FlightOptions fields
    fleet: FleetFile | None = None  # sysids and flavours by slot (its endpoints are in `connect`)
    preflight: bool = True  # the preflight gate before take-off (mavformation.preflight)
    dry_run: bool = False  # stop on the ground after preflight
    home_tolerance_m: float = HOME_TOLERANCE_M


@dataclass(frozen=True, slots=True)
class FlyResult:
    """`serving`: the recording stream of a `--rerun serve` flight, still up; the caller serves it
    (`telemetry.targets.serve_then_finish`) once the summary is out."""

    summary: dict[str, Any]
    run_dir: Path
    outcome: FlightOutcome | None
    serving: Any = None
    preflight: PreflightReport | None = None


async def fly_mission(request: FlyRequest, progress: Callable[[Progress], None] | None = None, *,
                      abort: AbortSwitch | None = None,
                      stage: Callable[[str], None] | None = None) -> FlyResult:
    """Plan, fly and record one mission; the summary is also written to `run_dir/summary.json`.

    `abort`: what signals and watchdogs trigger (default: a new switch bound to this task). Bad input
    raises MissionError before any file is written; every later failure is in the summary. `stage`:
    a line per step (planning, simulator, connecting, each phase) for a person watching.
    """
    say = stage if stage is not None else (lambda _line: None)
    wall0 = time.monotonic()
    if abort is None:
        abort = AbortSwitch()
    abort.bind()
    try:
        with StatusLine() as status:
            loaded = load_mission(request.mission_path, map_index=request.map_index, progress=status,
                                  settings=request.settings)
        mission = request.overrides.apply(loaded)
        options = _flight_options(mission, request)
    except ValueError as exc:  # a command-line override that the settings refuse
        raise MissionError(str(request.mission_path), "command line", str(exc)) from exc
    sysids = [mission.vehicles.sysid_of(i) for i in range(mission.formation.count)]
    if request.fleet is not None:
        request.fleet.require_count(mission.formation.count)
        sysids = request.fleet.sysids
    prepared = prepare_flight(mission, clock=time.perf_counter)
    gate = _preflight_gate(mission, request, options, sysids, prepared) if request.preflight else None
    say(f"{mission.name}: planned and deformed in {time.monotonic() - wall0:.1f} s"
        + (f" ({prepared.failure})" if prepared.failure else ""))
    run_dir = run_directory(_run_name(mission), request.out, root=request.runs_root)
    # the live separation on the sink ticks and the live clearance (World.distance, ~3 ms) on every 4th
    # of them (at 20x: 5 per ground second, the progress line's redraw rate), so neither adds to the
    # ticks in between; the summary's safety numbers come from every reported position (verdict.py)
    recorder = FlightRecorder(world=mission.world, graph=prepared.graph,
                              vehicle_radius_m=mission.formation.vehicle_radius_m,
                              rate_hz=mission.control.rate_hz, separation_m=mission.formation.separation_m,
                              live_separation_every=options.sink_every_ticks,
                              live_clearance_every=max(10, 4 * options.sink_every_ticks))
    sink, rrd, rerun_tap, serving = _open_sinks(run_dir, request.rerun, mission.name)
    outcome: FlightOutcome | None = None
    sim: SimProcess | None = None
    tlog: TlogWriter | None = None
    failure: str | None = None  # why there is no outcome (the flight never started)
    flight_cpu_s: float | None = None  # this process's CPU time during the flight
    raised: BaseException | None = None
    closing: list[str] = []
    try:
        _describe(sink, mission, prepared, sysids)
        if prepared.controller is not None:
            if request.connect is None:
                say(f"starting the built-in simulator: {mission.formation.count} {request.sim.flavour} "
                    f"vehicles at x{request.sim.speedup:g}" + (" (lockstep)" if request.sim.lockstep else ""))
                sim = await SimProcess.start(request.mission_path, mission.formation.count, request.sim,
                                             log_path=run_dir / SIM_LOG_FILE, period_s=1.0 / options.rate_hz)
                endpoints: str | list[str] = sim.endpoints
                flavour = request.sim.flavour if request.flavour == "auto" else request.flavour
            else:
                endpoints, flavour = request.connect, request.flavour
            tlog = TlogWriter(run_dir / TLOG_FILE)
            say(f"connecting to {len(sysids)} vehicles (sysids {sysids[0]}..{sysids[-1]}) on "
                f"{_where(endpoints)}; run directory {run_dir}")
            watcher = asyncio.create_task(_watch_simulator(sim, abort)) if sim is not None else None
            cpu0 = time.process_time()
            try:
                maneuver = prepared.controller.maneuver
                plans = (lambda scale: vehicle_plans(mission, maneuver, ExportSettings(time_scale=scale))) \
                    if options.mode == "mission" else None
                outcome = await run_flight(prepared, endpoints, sysids, options=options, recorder=recorder,
                                           sink=sink, flavour=flavour, tap=_taps(tlog, rerun_tap),
                                           progress=progress, lockstep=sim.lockstep if sim else None,
                                           abort=abort, stage=stage, ground_check=gate,
                                           vehicle_plans=plans)
            finally:
                flight_cpu_s = time.process_time() - cpu0
                if watcher is not None:
                    watcher.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await watcher
    except asyncio.CancelledError:  # before the flight started (it turns its own into an outcome)
        task = asyncio.current_task()
        if task is not None:
            task.uncancel()
        failure = f"{abort.reason_for_cancel()} before the flight started"
    except MavformationError as exc:  # e.g. the simulator did not start: summary first, then the error
        failure, raised = f"{type(exc).__name__}: {exc}", exc
    except Exception as exc:
        log.exception("fly: unexpected error")
        failure, raised = f"internal error: {type(exc).__name__}: {exc}", exc
    finally:
        abort.disarm()
        closing = await _close_all(sim, tlog, sink)
    summary = _summary(mission, request, prepared, recorder, outcome=outcome, sim=sim,
                       wall_s=time.monotonic() - wall0, failure=failure)
    summary["telemetry_overhead_ms"] = sink.as_dict()
    summary["cpu_s"] = {"ground_flight": None if flight_cpu_s is None else round(flight_cpu_s, 3),
                        "simulator": (sim.stats or {}).get("cpu_s") if sim is not None else None}
    summary["preflight"] = gate.report.as_dict() if gate is not None and gate.report is not None else None
    summary["dry_run"] = request.dry_run
    summary["files"] = {"run_dir": str(run_dir), "tlog": str(run_dir / TLOG_FILE) if tlog else None,
                        "rrd": str(rrd) if rrd else None, "tlog_records": tlog.records if tlog else 0,
                        "problems": closing}
    write_summary(run_dir / SUMMARY_FILE, summary)
    if raised is not None:
        raise raised
    return FlyResult(summary=summary, run_dir=run_dir, outcome=outcome, serving=serving,
                     preflight=gate.report if gate is not None else None)


def _preflight_gate(mission: Mission, request: FlyRequest, options: FlightOptions, sysids: list[int],
                    prepared: Prepared) -> PreflightGate:
    """The checks `fly` runs before take-off, against what this flight will set and expect; a dry run
    also uploads every vehicle's waypoint plan, fence and rally point (what `upload` sends)."""
    flavour = request.flavour if request.connect is not None else request.sim.flavour
    flavours = request.fleet.flavours if request.fleet is not None else [flavour] * len(sysids)
    settings = PreflightSettings(home_tolerance_m=request.home_tolerance_m,
                                 offboard_loss_timeout_s=options.offboard_loss_timeout_s,
                                 stale_abort_s=options.stale_abort_s)
    upload = None
    if request.dry_run and prepared.controller is not None:
        plans = vehicle_plans(mission, prepared.controller.maneuver)

        async def upload(fleet: Fleet) -> str:
            reports = await upload_fleet(fleet, plans)
            return (f"waypoint plans, fences and rally points uploaded and verified in "
                    f"{max(r.elapsed_s for r in reports):.1f} s")
    return PreflightGate(expectations(mission, sysids, flavours, settings), dry_run=request.dry_run,
                         upload=upload)


def _flight_options(mission: Mission, request: FlyRequest) -> FlightOptions:
    """The flight's settings: the mission's, what the built-in simulator needs, then the request's."""
    motion = mission.motion
    # setpoints' acceleration feed-forward: at most twice what the mission plans (control_loop.py)
    fields: dict[str, Any] = {"max_feedforward_m_s2": FEEDFORWARD_HEADROOM * max(
        motion.max_accel_m_s2, motion.max_lateral_accel_m_s2)}
    if request.connect is None:
        # the built-in sim's COM_OF_LOSS_T sits just above the stale window (failsafe.py)
        stale_abort = float(request.flight.get("stale_abort_s", STALE_ABORT_S))
        fields["offboard_loss_timeout_s"] = simulator_offboard_loss_timeout_s(stale_abort)
        # at a speed-up K the sinks get at most ~rate_hz calls per ground second (the tlog keeps all)
        fields["sink_every_ticks"] = max(1, math.ceil(request.sim.speedup))
    fields.update(request.flight)
    return FlightOptions(altitude_m=mission.vehicles.altitude_m, rate_hz=mission.control.rate_hz,
                         cruise_speed_m_s=mission.motion.cruise_speed_m_s, anchor=mission.vehicles.home,
                         **fields)


async def _watch_simulator(sim: SimProcess, abort: AbortSwitch) -> None:
    """The flight aborts the moment its simulator exits (killed, crashed)."""
    code = await sim.exited()
    how = "was killed by signal " + str(-code) if code is not None and code < 0 else f"exit code {code}"
    abort.trigger(f"aborted: the simulator exited ({how})")


async def _close_all(sim: SimProcess | None, tlog: TlogWriter | None, sink: TimedSink) -> list[str]:
    """Stop the simulator, flush and close the tlog and the sinks — each one even if another fails;
    what went wrong, for the summary."""
    problems: list[str] = []
    steps: list[tuple[str, Callable[[], Any]]] = []
    if sim is not None:
        steps.append(("stopping the simulator", sim.stop))
    if tlog is not None:
        steps.append(("closing the tlog", tlog.close))
    steps.append(("closing the recording", sink.close))
    for what, step in steps:
        try:
            result = step()
            if asyncio.iscoroutine(result):
                await result
        except Exception as exc:
            log.exception("%s failed", what)
            problems.append(f"{what}: {type(exc).__name__}: {exc}")
    return problems


def _where(endpoints: str | list[str]) -> str:
    """The ground's endpoints in a line: a --connect template as given, the sim's ports as a range."""
    if isinstance(endpoints, str):
        return endpoints
    return endpoints[0] if len(endpoints) == 1 else f"{endpoints[0]} .. {endpoints[-1]}"


def _run_name(mission: Mission) -> str:
    return mission.name if mission.map_index is None else f"{mission.name}-map{mission.map_index}"


def _open_sinks(run_dir: Path, rerun: tuple[str, ...] | None, name: str
                ) -> tuple[TimedSink, Path | None, FrameTap | None, Any]:
    """The run-directory sink plus the Rerun sinks (`telemetry/recorders.py`: saving flight.rrd unless
    `--rerun off`), timed as the control loop sees them; the complete recording's frame tap (every
    received position and the link loss; None without a recording), timed with the sinks; the live
    stream left open for a `serve` target (else None)."""
    # imported here: rerun is only loaded when a recording is wanted
    from mavformation.telemetry.recorders import open_recorders  # noqa: PLC0415
    from mavformation.telemetry.targets import RerunTarget, parse_target  # noqa: PLC0415

    rrd = run_dir / RRD_FILE
    target = parse_target(list(rerun) if rerun else None, RerunTarget("save", str(rrd)))
    recorders = open_recorders(target, rrd, recording_id=f"{name}-{run_dir.name}")
    sinks: list[TelemetrySink] = [RunDirectorySink(run_dir), *recorders.sinks]
    timed = TimedSink(FanoutSink(sinks))
    tap = timed.timed_tap(recorders.recorder.tap) if recorders.recorder is not None else None
    return timed, recorders.saved, tap, recorders.serving


def _taps(tlog: TlogWriter, rerun_tap: FrameTap | None) -> FrameTap:
    """The bridge's frame tap: every frame to the tlog and, when recording, to the Rerun sink."""
    if rerun_tap is None:
        return tlog.tap

    def tap(timestamp_us: int, direction: str, frame: bytes) -> None:
        tlog.tap(timestamp_us, direction, frame)
        rerun_tap(timestamp_us, direction, frame)

    return tap


def _describe(sink: TelemetrySink, mission: Mission, prepared: Prepared, sysids: list[int]) -> None:
    sink.on_world(mission.world, mission.start_xy_m, mission.goal_xy_m,
                  inflation_m=mission.planner_inflation_m)
    f = mission.formation
    sink.on_formation(sysids, [sysids[i] for i in f.leaders], [(sysids[a], sysids[b]) for a, b in f.edges])
    planned = prepared.planned
    pruned = planned.pruned_xy_m if planned.pruned_xy_m.shape[0] else None
    sink.on_plan(planned.result, planned.tape, pruned_xy_m=pruned)
    if prepared.maneuver is not None:
        sink.on_maneuver(prepared.maneuver)


def _summary(mission: Mission, request: FlyRequest, prepared: Prepared, recorder: FlightRecorder, *,
             outcome: FlightOutcome | None, sim: SimProcess | None, wall_s: float,
             failure: str | None = None) -> dict[str, Any]:
    loop = recorder.loop_stats()
    flight_wall = outcome.flight_wall_s if outcome else None
    duration = outcome.sim_duration_s if outcome else None
    connect_wall = outcome.connect_wall_s if outcome else None
    # the real-time factor over the span sim_duration_s measures (fleet healthy -> links closed);
    # start-up = planning, sim start, discovery and the health wait
    flown_wall = flight_wall - connect_wall if flight_wall is not None and connect_wall is not None else None
    rtf = duration / flown_wall if duration and flown_wall else None
    startup = wall_s - flown_wall if flown_wall is not None else None
    reason = outcome.reason if outcome else (failure or prepared.failure or "nothing to fly")
    verdict = outcome.verdict if outcome else None
    lockstep = sim.lockstep if sim is not None else None
    summary: dict[str, Any] = {
        "mission": _run_name(mission),
        "mission_settings": list(request.settings),  # `--set` replacements of the mission file's values
        "success": bool(outcome and outcome.success),
        "reason": reason,
        "sim_duration_s": None if duration is None else round(duration, 3),
        "wall_s": round(wall_s, 3),
        "min_clearance_m": None if verdict is None or verdict.min_clearance_m is None
        else round(verdict.min_clearance_m, 4),
        "min_separation_m": None if verdict is None or verdict.min_separation_m is None
        else round(verdict.min_separation_m, 4),
        **(outcome.formation if outcome and outcome.formation else recorder.numbers()),
        "dpf_ticks": recorder.numbers(),  # the same from the ticks' snapshots (reports of mixed ages)
        "safety": verdict.as_dict() if verdict is not None else None,
        "vehicles": list(outcome.vehicles) if outcome else [],
        "outcome": outcome.line() if outcome else f"flight not started: {reason}",
        "phase": outcome.phase if outcome else "plan",
        "safe_state": outcome.safe_state if outcome else "on the ground (never connected)",
        "flight_wall_s": None if flight_wall is None else round(flight_wall, 3),
        "real_time_factor": None if rtf is None else round(rtf, 3),
        "startup_wall_s": None if startup is None else round(startup, 3),
        "requested_speedup": request.sim.speedup if request.connect is None else None,
        "achieved_speedup": None if rtf is None or request.connect is not None else round(rtf, 3),
        "lockstep": None if lockstep is None else lockstep.stats().as_dict(),
        "sim_real_time_factor": sim.real_time_factor if sim else None,
        "sim_counters": (sim.stats or {}).get("counters") if sim else None,
        "sim_lockstep": (sim.stats or {}).get("lockstep") if sim else None,
        "failsafe": outcome.failsafe.as_dict() if outcome and outcome.failsafe else None,
        "reference_lag_s": round(outcome.reference_lag_s, 3) if outcome else 0.0,
        "mission_mode": outcome.mission_mode.as_dict() if outcome and outcome.mission_mode else None,
        "vehicle_setup": outcome.vehicle_setup if outcome else None,
        "guard": outcome.guard if outcome else None,
        "assembly": outcome.assembly if outcome else None,
        "loop": loop,
        "loop_jitter_ms": loop["jitter_vehicle_ms"]["p99"],
        "planner": prepared.stats.as_dict(),
        "stall_xy_m": None if prepared.stall_xy_m is None else [float(v) for v in prepared.stall_xy_m],
        "maneuver": maneuver_summary(prepared.maneuver) if prepared.maneuver is not None else None,
        "separation_required_m": mission.formation.separation_m,
        "vehicle_radius_m": mission.formation.vehicle_radius_m,
        "dpf_settle_s": recorder.dpf_settle_s,
        "settings": {"mode": request.flight.get("mode", "offboard"),
                     "shape_mode": mission.formation.shape_mode, "follower_law": mission.control.follower_law,
                     "rate_hz": mission.control.rate_hz, "planner": mission.planner.algorithm,
                     "seed": mission.planner.seed, "altitude_m": mission.vehicles.altitude_m,
                     "flavour": request.flavour if request.connect else request.sim.flavour,
                     "connect": request.connect, "loss": request.sim.loss, "delay_ms": request.sim.delay_ms,
                     "lockstep": request.connect is None and request.sim.lockstep},
        "security": outcome.security if outcome else None,
        "events": list(outcome.events) if outcome else [],
    }
    return summary
