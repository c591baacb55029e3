"""The flight: open the fleet, take off, enter OFFBOARD, run the formation loop, end safely, judge it.

Sequence (docs/architecture.md §5). The plan and the maneuver are computed before this runs
(`prepare.py`), so no socket is open while planning. Then: `Fleet.open` (GCS heartbeat, discovery by
sysid) -> wait healthy -> learn every vehicle's frame and limits (`vehicles.py`) -> take off every
vehicle to the mission altitude -> read / set the vehicles' lost-link failsafes and derive the stale
window from them (`failsafe.py`) -> stream hold setpoints for `prime_s` and switch to OFFBOARD (PX4) /
GUIDED (ArduPilot) while still streaming -> the control loop (`control_loop.py`) -> at the goal: LAND
(`safe.py`). With the built-in simulator the fleet's clock is the simulator's own in lockstep
(`lockstep.py`, `pacing.py`): it can never run ahead of the ground by more than one tick.

Ground-time watchdogs: every await is bounded on the ground's clock (discovery, health, take-off,
failsafe setup, OFFBOARD entry, the loop, make-safe, landing), and a silence watchdog aborts the flight
when no vehicle has been heard from for `silence_abort_wall_s` ground seconds — whatever the vehicles'
clock says (a dead simulator, a dead radio, a frozen network).

Abort paths — Ctrl-C, SIGTERM, SIGHUP (`abort.py`), the silence watchdog, the simulator exiting, a stale
vehicle beyond the window, a vehicle seen outside OFFBOARD or disarmed (a failsafe), a refused or
unconfirmed command, a link error, a ground-time bound, the loop timeout T = 3 L_tape / v_ref + 60 s, an
unexpected exception — all end in the same `finally`: every vehicle in the air is switched to HOLD (LAND
if it refuses), and the outcome is one line naming the cause and what each vehicle was left doing.

The verdict (`verdict.py`): `success` is goal reached AND separation >= d_sep AND clearance > 0, both
from every position the vehicles reported, time-aligned; a breach fails the flight with a reason that
names the pair or vehicle, the vehicle time, the depth and the phase it happened in.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from mavformation.bridge import Fleet, LinkOptions, Tap
from mavformation.bridge.signing import SigningKey
from mavformation.errors import CommandError, LinkError
from mavformation.frames import enu_to_ned
from mavformation.runtime.abort import AbortSwitch
from mavformation.runtime.assembly import AssemblyError, AssemblyPlan, movers, plan_assembly
from mavformation.runtime.control_loop import AbortError, ControlLoop, LoopSettings, Progress, positions
from mavformation.runtime.failsafe import FailsafeTiming, configure_failsafes
from mavformation.runtime.limits import LIMIT_MARGIN
from mavformation.runtime.lockstep import Lockstep
from mavformation.runtime.mission_mode import MissionModeResult, MissionMonitor, mission_guard, start_missions
from mavformation.runtime.pacing import FreePacing, LockstepPacing, Pacing, stream_setpoints
from mavformation.runtime.prepare import Prepared
from mavformation.runtime.safe import MakeSafe, SafeSettings
from mavformation.runtime.security import security, watch_rejections
from mavformation.runtime.summary import FlightRecorder
from mavformation.runtime.vehicles import VehicleSetup, set_up_vehicles
from mavformation.runtime.verdict import Verdict, align, judge
from mavformation.runtime.waypoint_transfer import upload_fleet
from mavformation.state import FlightMode, LandedState
from mavformation.telemetry.sink import TelemetrySink
from mavformation.waypoints.items import VehiclePlan

PlanFactory = Callable[[float], tuple[VehiclePlan, ...]]  # every vehicle's plan for a progress factor

__all__ = ["STALE_ABORT_S", "FlightOptions", "FlightOutcome", "GroundCheck", "Progress", "run_flight"]

log = logging.getLogger(__name__)
T = TypeVar("T")

# Telemetry the flight asks for (message id -> Hz): positions a little faster than the loop, the rest
# (which the loop does not read; kept for the log) slowed down, because at a sim speed-up K every
# vehicle-second of telemetry costs 1/K ground seconds of the ground's CPU.
LOCAL_POSITION_NED = 32
_SLOW_STREAMS_HZ = {
    1: 0.5,  # SYS_STATUS
    24: 0.2,  # GPS_RAW_INT
    30: 0.2,  # ATTITUDE
    33: 0.5,  # GLOBAL_POSITION_INT
    42: 0.1,  # MISSION_CURRENT
    74: 0.2,  # VFR_HUD
    147: 0.1,  # BATTERY_STATUS
    242: 0.1,  # HOME_POSITION
    245: 2.0,  # EXTENDED_SYS_STATE (landed state: take-off and landing wait on it)
}


STALE_AFTER_S = 1.0
STALE_ABORT_S = 5.0

GroundCheck = Callable[[Fleet], Awaitable[tuple[bool, str] | None]]
"""Run on the healthy fleet before anything arms (preflight): None = fly on; (success, reason) = the
flight ends there, on the ground (a no-go, or a dry run)."""


@dataclass(frozen=True, slots=True)
class FlightOptions:
    """Runtime settings of one flight. Times are vehicle seconds unless named `_wall_s` (ground)."""

    altitude_m: float
    rate_hz: float
    cruise_speed_m_s: float
    stale_after_s: float = STALE_AFTER_S  # a position older than this holds the formation ...
    stale_abort_s: float = STALE_ABORT_S  # ... older than this aborts (kept below the vehicles' failsafes)
    # PX4 COM_OF_LOSS_T to set before OFFBOARD (None = read the vehicle's and fit the window under it)
    offboard_loss_timeout_s: float | None = None
    silence_abort_wall_s: float = 3.0  # nothing heard from any vehicle this long: abort
    goal_hold_s: float = 2.0
    land_at_goal: bool = True
    wait_landed: bool = True  # after a successful flight, wait until every vehicle is on the ground
    prime_s: float = 1.0
    takeoff_timeout_s: float = 120.0
    land_timeout_s: float = 120.0
    discovery_timeout_wall_s: float = 15.0
    healthy_timeout_wall_s: float = 15.0
    phase_timeout_wall_s: float = 180.0  # take-off, failsafe setup, OFFBOARD entry, landing wait
    safe_deadline_wall_s: float = 8.0  # make-safe: one HOLD / LAND, retried, per vehicle
    unreachable_after_wall_s: float = 1.5  # make-safe gives up a vehicle not heard from this long
    overrun_tolerance: float = 0.25  # a tick later than (1 + this) periods slows the reference
    max_feedforward_m_s2: float = math.inf  # cap of the setpoints' acceleration (session: 2x the mission's)
    timeout_s: float | None = None  # control loop; None = 3 L_tape / v_ref + 60 s (docs/algorithms.md §8.1)
    sink_every_ticks: int = 1  # on_tick to the sinks every k-th tick (the tlog keeps every message)
    # "offboard": the ground flies the formation; "mission": the vehicles fly their uploaded waypoint
    # plans in AUTO after the assembly, the ground watches (mission_mode.py)
    mode: str = "offboard"
    anchor: tuple[float, float, float] = (47.397742, 8.545594, 488.0)  # the mission frame's geodetic origin
    origin_timeout_wall_s: float = 10.0  # how long to ask a vehicle where its frame is
    limit_margin: float = LIMIT_MARGIN  # the share of the slowest vehicle's limits the maneuver may use
    signing: SigningKey | None = None  # the fleet's MAVLink 2 signing key (None: unsigned links)

    def __post_init__(self) -> None:
        for name in ("altitude_m", "rate_hz", "cruise_speed_m_s", "stale_after_s", "stale_abort_s",
                     "silence_abort_wall_s", "safe_deadline_wall_s", "unreachable_after_wall_s",
                     "phase_timeout_wall_s", "max_feedforward_m_s2"):
            if not getattr(self, name) > 0:
                raise ValueError(f"FlightOptions.{name}: must be > 0 (got {getattr(self, name)!r})")
        if self.rate_hz <= 2.0:
            raise ValueError(f"FlightOptions.rate_hz: must be > 2 Hz for PX4 offboard (got {self.rate_hz})")
        if self.offboard_loss_timeout_s is not None and not self.offboard_loss_timeout_s > 0:
            raise ValueError(f"FlightOptions.offboard_loss_timeout_s: must be > 0 "
                             f"(got {self.offboard_loss_timeout_s!r})")

    def loop_timeout_s(self, tape_length_m: float, progress_factor: float = 1.0) -> float:
        """The loop's vehicle-time limit (a maneuver time-scaled by k to the vehicles' limits: 1/k longer)."""
        if self.timeout_s is not None:
            return self.timeout_s
        return 3.0 * tape_length_m / (self.cruise_speed_m_s * progress_factor) + 60.0


@dataclass(frozen=True, slots=True)
class FlightOutcome:
    """How the flight ended. `safe_state` says what every vehicle was left doing."""

    success: bool
    reason: str
    phase: str
    safe_state: str
    sim_duration_s: float | None
    flight_wall_s: float
    clock_rate: float
    vehicles: tuple[dict[str, Any], ...]
    events: tuple[str, ...] = ()
    connect_wall_s: float | None = None  # ground seconds from the start until the fleet was healthy
    verdict: Verdict | None = None
    formation: dict[str, Any] | None = None  # δpf numbers from time-aligned telemetry
    failsafe: FailsafeTiming | None = None
    reference_lag_s: float = 0.0
    mission_mode: MissionModeResult | None = None
    vehicle_setup: dict[str, Any] | None = None  # frames, limits and the progress factor used
    guard: dict[str, Any] | None = None  # the separation guard's interventions
    assembly: dict[str, Any] | None = None  # the planned assembly and the separation flown in it
    security: dict[str, Any] | None = None

    def line(self) -> str:
        verdict = "flight succeeded" if self.success else f"flight FAILED in {self.phase}"
        return f"{verdict}: {self.reason}; vehicles: {self.safe_state}"


async def run_flight(prepared: Prepared, endpoints: str | Sequence[str], sysids: Sequence[int], *,
                     options: FlightOptions, recorder: FlightRecorder, sink: TelemetrySink,
                     flavour: str = "auto", tap: Tap | None = None,
                     progress: Callable[[Progress], None] | None = None,
                     wall_clock: Callable[[], float] = time.monotonic, lockstep: Lockstep | None = None,
                     abort: AbortSwitch | None = None, stage: Callable[[str], None] | None = None,
                     ground_check: GroundCheck | None = None,
                     vehicle_plans: PlanFactory | None = None) -> FlightOutcome:
    """Fly `prepared` with the vehicles at `endpoints` (formation index i = position of sysids[i]).

    `lockstep`: the built-in simulator's pacing channel (None = vehicles on their own clock). `abort`:
    the switch signals and watchdogs trigger (default: a new one bound to the current task). `stage`:
    told each phase entered and each fleet-wide event, as a line for a person watching.
    `ground_check`: run before take-off (preflight, `GroundCheck`).
    `vehicle_plans`: what each vehicle flies in `options.mode` "mission", exported for the progress
    factor of the vehicles' limits (uploaded before take-off).
    """
    if options.mode == "mission" and vehicle_plans is None:
        raise ValueError("run_flight: mission mode needs the vehicles' waypoint plans")
    if abort is None:
        abort = AbortSwitch()
        abort.bind()
    flight = _Flight(prepared, options, recorder, sink=sink, progress=progress, wall_clock=wall_clock,
                     lockstep=lockstep, abort=abort, stage=stage)
    flight.ground_check = ground_check
    flight.vehicle_plans = vehicle_plans
    return await flight.run(endpoints, sysids, flavour, tap)


class _Flight:
    def __init__(self, prepared: Prepared, options: FlightOptions, recorder: FlightRecorder, *,
                 sink: TelemetrySink, progress: Callable[[Progress], None] | None,
                 wall_clock: Callable[[], float], lockstep: Lockstep | None, abort: AbortSwitch,
                 stage: Callable[[str], None] | None = None) -> None:
        self.prepared = prepared
        self.stage = stage
        self.options = options
        self.recorder = recorder
        self.sink = sink
        self.progress = progress
        self.wall_clock = wall_clock
        self.lockstep = lockstep
        self.abort = abort
        self.fleet: Fleet | None = None
        self.pacing: Pacing | None = None
        self.airborne = False
        self.phase = "connect"
        self.phases: list[tuple[float, str]] = []  # (vehicle time, phase entered)
        self.events: list[str] = []
        self.timing: FailsafeTiming | None = None
        self.loop: ControlLoop | None = None
        self.ground_check: GroundCheck | None = None
        self.vehicle_plans: PlanFactory | None = None
        self.plans: tuple[VehiclePlan, ...] = ()
        self.mission_mode: MissionModeResult | None = None
        self.setup: VehicleSetup | None = None
        self.assembly: AssemblyPlan | None = None

    def _set_phase(self, phase: str) -> None:
        self.phase = phase
        t = self.fleet.vehicle_time_s() if self.fleet is not None else -math.inf
        self.phases.append((t, phase))
        if self.stage is not None:
            self.stage(f"{phase} (vehicle time {t:.1f} s)")

    async def _bounded(self, work: Awaitable[T], wall_s: float, what: str) -> T:
        try:
            return await asyncio.wait_for(work, wall_s)
        except TimeoutError:
            raise AbortError(f"timeout: {what} took more than {wall_s:g} s of ground time") from None

    # ------------------------------------------------------------------ outline
    async def run(self, endpoints: str | Sequence[str], sysids: Sequence[int], flavour: str,
                  tap: Tap | None) -> FlightOutcome:
        opts = self.options
        wall0 = self.wall_clock()
        t_first: float | None = None
        connect_wall: float | None = None
        success, reason = False, ""
        watchdog: asyncio.Task[None] | None = None
        refusals: asyncio.Task[None] | None = None
        try:
            rates = {LOCAL_POSITION_NED: 1.25 * opts.rate_hz, **_SLOW_STREAMS_HZ}
            self.fleet = fleet = await self._bounded(
                Fleet.open(endpoints, sysids, flavour=flavour, tap=tap,
                           options=LinkOptions(signing=opts.signing),
                           discovery_timeout_s=opts.discovery_timeout_wall_s, message_rates_hz=rates),
                opts.discovery_timeout_wall_s + 60.0, "connecting")
            refusals = asyncio.create_task(watch_rejections(fleet, self._event), name="refused frames")
            fleet.record_tracks()
            if self.lockstep is not None:
                fleet.use_clock(self.lockstep.time_s)
                self.pacing = LockstepPacing(fleet, self.lockstep, stall_wall_s=opts.silence_abort_wall_s)
            else:
                self.pacing = FreePacing(fleet, 1.0 / opts.rate_hz, self.wall_clock)
            watchdog = asyncio.create_task(self._watch_silence(fleet), name="silence watchdog")
            await fleet.wait_healthy(opts.healthy_timeout_wall_s)
            t_first = fleet.vehicle_time_s()  # sim_duration_s counts from here
            connect_wall = self.wall_clock() - wall0
            self._event(None, f"fleet healthy: sysids {list(fleet.sysids)}")
            if self.prepared.controller is None:
                raise AbortError(self.prepared.failure or "nothing to fly")
            # frames first: every position from here on (the verdict's included) is in the mission frame
            self.setup = await self._bounded(
                set_up_vehicles(fleet, self.prepared.controller, opts.anchor,
                                timeout_s=opts.origin_timeout_wall_s, margin=opts.limit_margin),
                opts.origin_timeout_wall_s + opts.phase_timeout_wall_s, "learning the vehicles' frames")
            self._event(None, self.setup.describe())
            self.sink.on_frames(self.setup.origins_by_sysid(fleet.sysids))
            stop = None
            if self.ground_check is not None:
                self._set_phase("preflight")
                stop = await self._bounded(self.ground_check(fleet), opts.phase_timeout_wall_s, "preflight")
                if stop is None:
                    self._event(None, "preflight: go")
            if stop is not None:  # on the ground: nothing was armed
                success, reason = stop
            else:
                await self._fly(fleet)
                success = self.prepared.failure is None
                reason = "goal reached" if success else (self.prepared.failure or "maneuver ended early")
        except AbortError as exc:
            reason = f"aborted: {exc}"
        except CommandError as exc:  # FleetCommandError included
            reason = f"command refused: {exc}"
        except LinkError as exc:
            reason = f"link error: {exc}"
        except asyncio.CancelledError:
            task = asyncio.current_task()
            if task is not None:
                task.uncancel()  # the flight converts the cancellation into an outcome after making safe
            reason = self.abort.reason_for_cancel()
        except Exception as exc:  # a bug: still make the fleet safe and leave the results
            log.exception("the flight failed unexpectedly")
            reason = f"internal error: {type(exc).__name__}: {exc}"
        finally:
            self.abort.disarm()  # from here on a signal is noted, it cannot cut the make-safe short
            for task in (watchdog, refusals):
                if task is not None:
                    task.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await task
        self._event(None, reason)  # when it happened: before the make-safe
        safe_state = await self._finish(land=success and opts.land_at_goal)
        done = self.fleet
        duration = None
        if done is not None and t_first is not None:
            duration = done.vehicle_time_s() - t_first
        rate = done.vehicle_clock_rate() if done is not None else 1.0
        verdict, formation = self._judge()
        assembly = None if self.assembly is None else {**self.assembly.as_dict(),
                                                       "flown_min_separation_m": self._assembly_separation()}
        if verdict is not None and not verdict.safe:
            success = False
            breach = "; ".join(f"{b.reason()} (in {self._phase_at(b.time_s)})" for b in verdict.breaches)
            self._event(None, f"safety verdict: {breach}", level="WARN")
            reason = breach if reason in ("goal reached", "") else f"{reason}; {breach}"
        rows = self._vehicle_rows(verdict)
        if done is not None:
            await done.close()
        if opts.signing is not None:
            opts.signing.save()  # the next run's timestamps start after this one's (never reused)
        for late in self.abort.noted:
            self._event(None, f"{late} (after the flight had ended)")
        return FlightOutcome(success=success, reason=reason, phase=self.phase, safe_state=safe_state,
                             sim_duration_s=duration, flight_wall_s=self.wall_clock() - wall0,
                             clock_rate=rate, vehicles=rows, events=tuple(self.events),
                             connect_wall_s=connect_wall, verdict=verdict, formation=formation,
                             failsafe=self.timing,
                             reference_lag_s=self.loop.reference_lag_s if self.loop is not None else 0.0,
                             mission_mode=self.mission_mode,
                             vehicle_setup=None if self.setup is None or done is None
                             else self.setup.as_dict(done.sysids),
                             guard=self.loop.guard.as_dict() if self.loop is not None else None,
                             assembly=assembly,
                             security=security(done, opts.signing is not None))

    async def _fly(self, fleet: Fleet) -> None:
        """Take-off, failsafe timing, OFFBOARD entry and the control loop (the airborne part)."""
        opts, pacing = self.options, self.pacing
        assert pacing is not None and self.prepared.controller is not None
        factor = self.setup.rate.factor if self.setup is not None else 1.0
        if opts.mode == "mission":
            assert self.vehicle_plans is not None
            self.plans = self.vehicle_plans(factor)
            reports = await self._bounded(upload_fleet(fleet, self.plans), opts.phase_timeout_wall_s,
                                          "the waypoint-plan upload")
            self._event(None, f"waypoint plans uploaded and verified "
                              f"({max(r.elapsed_s for r in reports):.1f} s)")
        self._set_phase("takeoff")
        self.airborne = True  # from the first arm on, every exit must make the fleet safe
        await self._bounded(fleet.takeoff(opts.altitude_m, timeout_s=opts.takeoff_timeout_s),
                            opts.phase_timeout_wall_s, "the take-off")
        self._event(None, f"all vehicles at {opts.altitude_m:g} m")
        self._set_phase("offboard")
        self.timing = await self._bounded(
            configure_failsafes(fleet, stale_after_s=opts.stale_after_s, stale_abort_s=opts.stale_abort_s,
                                offboard_loss_timeout_s=opts.offboard_loss_timeout_s),
            opts.phase_timeout_wall_s, "the failsafe setup")
        self._event(None, f"failsafe timing: {self.timing.describe()}")
        xy, _ = positions(fleet.snapshot())
        hold = enu_to_ned(xy, opts.altitude_m)
        zeros = hold * 0.0

        controller = self.prepared.controller
        assert self.setup is not None
        limits = self.setup.limits

        async def offboard_then_plan() -> AssemblyPlan:
            await fleet.set_mode(FlightMode.OFFBOARD)
            self._event(None, "OFFBOARD on every vehicle")
            # planned off the event loop: the hold setpoints keep streaming meanwhile
            return await asyncio.to_thread(
                plan_assembly, xy, controller.maneuver.targets_at(0.0), movers(limits, opts.cruise_speed_m_s),
                separation_m=self.recorder.separation_m, world=self.recorder.world,
                vehicle_radius_m=self.recorder.vehicle_radius_m, sysids=fleet.sysids)

        try:
            self.assembly = await self._bounded(
                stream_setpoints(pacing, lambda: fleet.send_targets(hold, zeros, zeros), prime_s=opts.prime_s,
                                 then=offboard_then_plan), opts.phase_timeout_wall_s, "entering OFFBOARD")
        except AssemblyError as exc:
            raise AbortError(f"not flying on: {exc}") from exc
        assert self.assembly is not None
        self.sink.on_assembly(dict(zip(fleet.sysids, self.assembly.tracks_m, strict=True)))
        a = self.assembly
        if a.searched_out:
            self._event(None, "assembly: no collision-free plan within the search budget; straight moves, "
                              "the separation guard keeps the pairs apart")
        self._event(None, f"assembly planned: {a.duration_s:.1f} s, closest planned pair "
                          f"{a.min_separation_m:.2f} m (>= {a.required_m:.2f} m unless a pair starts or ends "
                          f"closer), {a.wait_s:.1f} s of waiting, {a.sidesteps} sidesteps")
        settings = LoopSettings(altitude_m=opts.altitude_m, rate_hz=opts.rate_hz,
                                cruise_speed_m_s=opts.cruise_speed_m_s, goal_hold_s=opts.goal_hold_s,
                                timeout_s=opts.loop_timeout_s(controller.maneuver.length_m, factor),
                                sink_every_ticks=opts.sink_every_ticks,
                                overrun_tolerance=opts.overrun_tolerance,
                                max_feedforward_m_s2=opts.max_feedforward_m_s2,
                                assemble_only=opts.mode == "mission", progress_factor=factor)
        loop_args: dict[str, Any] = dict(
            settings=settings, timing=self.timing, recorder=self.recorder, sink=self.sink,
            shared_clock=self.lockstep is not None, plan_failed=self.prepared.failure is not None,
            assembly=self.assembly, event=self._event, set_phase=self._set_phase, progress=self.progress,
            wall_clock=self.wall_clock,
            position_accuracy_m=None if self.setup is None else self.setup.accuracy_array())
        self.loop = ControlLoop(fleet, controller, pacing, **loop_args)
        # the loop's own timeout is in vehicle seconds; twice that on the ground clock only catches a hang
        await self._bounded(self.loop.run(), 2.0 * settings.timeout_s + 60.0, "the control loop")
        if opts.mode != "mission":
            return
        # assembled: hold the first station's shape until every vehicle flies its own plan
        places = controller.maneuver.targets_at(0.0)
        hold = enu_to_ned(places, opts.altitude_m)
        guard = mission_guard(controller.maneuver, factor, self.recorder.separation_m, fleet.sysids)
        start_s = await self._bounded(stream_setpoints(pacing, lambda: fleet.send_targets(hold, zeros, zeros),
                                                       then=lambda: start_missions(fleet, places)),
                                      opts.phase_timeout_wall_s, "starting the missions")
        assert start_s is not None
        monitor = MissionMonitor(fleet, controller, pacing, start_s=start_s, plans=self.plans,
                                 mission_guard=guard, time_scale=factor, **loop_args)
        try:
            await self._bounded(monitor.run(), 2.0 * settings.timeout_s + 60.0, "the missions")
        finally:
            self.mission_mode = monitor.result()

    async def _watch_silence(self, fleet: Fleet) -> None:
        """Abort when no vehicle has been heard from for `silence_abort_wall_s` ground seconds."""
        limit = self.options.silence_abort_wall_s
        step = min(0.1, limit / 4.0)
        while True:
            before = self.wall_clock()
            await asyncio.sleep(step)
            if self.wall_clock() - before > step + limit / 2.0:
                # this process itself was starved (a loaded box): what arrived meanwhile is still
                # unread, so the silence is ours, not the vehicles' — look again on the next turn
                continue
            quiet = self.wall_clock() - fleet.last_heard_s()
            if quiet > limit:
                t = fleet.vehicle_time_s()
                self.abort.trigger(f"aborted: no telemetry from any vehicle for {quiet:.1f} s of ground time "
                                   f"(> {limit:g} s; the vehicles' clock stopped at {t:.2f} s)")
                return

    async def _finish(self, *, land: bool) -> str:
        """Leave every vehicle safe: LAND after success, else HOLD (bounded, see safe.py)."""
        fleet, opts = self.fleet, self.options
        if fleet is None:
            return "not connected"
        if not self.airborne:
            return "on the ground (never armed)"
        settings = SafeSettings(altitude_m=opts.altitude_m, deadline_wall_s=opts.safe_deadline_wall_s,
                                unreachable_after_wall_s=opts.unreachable_after_wall_s,
                                wait_landed=opts.wait_landed, land_timeout_s=opts.land_timeout_s,
                                land_timeout_wall_s=opts.phase_timeout_wall_s)
        safe = MakeSafe(fleet, self.pacing, settings)
        try:
            return await (safe.land() if land else safe.hold())
        except Exception as exc:  # never let the make-safe's own failure hide the outcome
            log.exception("make safe failed")
            return f"unknown (make safe failed: {type(exc).__name__}: {exc})"

    # ------------------------------------------------------------------ results
    def _judge(self) -> tuple[Verdict | None, dict[str, Any] | None]:
        """The safety verdict and the δpf numbers, both from every reported position, time-aligned."""
        fleet = self.fleet
        if fleet is None:
            return None, None
        r = self.recorder
        aligned = align(fleet.tracks(), shared_clock=self.lockstep is not None)
        verdict = judge(aligned, fleet.sysids, r.world, vehicle_radius_m=r.vehicle_radius_m,
                        separation_m=r.separation_m)
        return verdict, r.aligned_numbers(*aligned.fully_observed())

    def _assembly_separation(self) -> float | None:
        """The closest pair the vehicles reported while assembling (the verdict's method, on that window)."""
        fleet = self.fleet
        begins = [t for t, phase in self.phases if phase == "assemble"]
        if fleet is None or not begins:
            return None
        ends = [t for t, phase in self.phases if t > begins[0]]
        window = (begins[0], ends[0] if ends else fleet.vehicle_time_s())
        r = self.recorder
        aligned = align(fleet.tracks(), window_s=window, shared_clock=self.lockstep is not None)
        closest = judge(aligned, fleet.sysids, r.world, vehicle_radius_m=r.vehicle_radius_m,
                        separation_m=r.separation_m).min_separation_m
        return None if closest is None else round(closest, 4)

    def _phase_at(self, t_s: float) -> str:
        current = "connect"
        for t, phase in self.phases:
            if t <= t_s:
                current = phase
        return current

    def _event(self, sysid: int | None, text: str, *, level: str = "INFO") -> None:
        fleet = self.fleet
        t = fleet.vehicle_time_s() if fleet is not None else math.nan
        who = "fleet" if sysid is None else f"sysid {sysid}"
        self.events.append(f"{t:9.2f} {who}: {text}")
        log.log(logging.WARNING if level == "WARN" else logging.INFO, "%s: %s", who, text)
        self.sink.on_event(t, sysid, text, level=level)
        if self.stage is not None and (sysid is None or level == "WARN"):
            self.stage(f"{who}: {text}")

    def _vehicle_rows(self, verdict: Verdict | None) -> tuple[dict[str, Any], ...]:
        fleet = self.fleet
        if fleet is None:
            return ()
        clearance = verdict.clearance_by_vehicle_m if verdict is not None else (None,) * len(fleet)
        rows = []
        snapshot = fleet.snapshot()  # in the mission frame
        for i in range(len(fleet)):
            link = fleet.link(i)
            s = snapshot[i]
            clear = clearance[i]
            rows.append({
                "index": i, "sysid": s.sysid, "mode": link.mode.name, "armed": link.armed,
                "landed_state": LandedState(s.landed_state).name, "link_ok": link.link_ok,
                "position_ned_m": [round(float(v), 3) for v in s.position_ned_m],
                "min_clearance_m": None if clear is None else round(clear, 4),
                "frames_in": link.codec.stats.frames_in, "frames_out": link.codec.stats.frames_out,
            })
        return tuple(rows)
