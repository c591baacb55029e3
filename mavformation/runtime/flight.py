"""The flight: open the fleet, take off, enter OFFBOARD, run the fixed-rate formation loop, end safely.

Sequence (docs/architecture.md §5). The plan and the maneuver are computed before this runs
(`prepare.py`), so no socket is open while planning. Then: `Fleet.open` (GCS heartbeat, discovery by
sysid) -> wait healthy -> take off every vehicle to the mission altitude -> stream hold setpoints for
>= 1 s and switch to OFFBOARD (PX4) / GUIDED (ArduPilot) -> the control loop -> at the goal: hold, then
land.

The control loop runs at `rate_hz` on the VEHICLES' clock (`Fleet.vehicle_time_s`), so a sim at any
speed-up is followed. Each tick: snapshot (no await) -> pure control step -> one setpoint per vehicle
(core frame -> LOCAL_NED at the mission altitude) -> recorder and sinks. Phases: `assemble` (an affine
move from the take-off shape to the maneuver's first station, `assembly.py`), `maneuver` (leaders
track their affine targets, followers run the configured law on their neighbours' telemetry), `goal`
(hold at the last station for `goal_hold_s`; `end_of_tape` when the plan did not reach the goal).

Stale-vehicle policy: a vehicle whose position telemetry is older than `stale_after_s` vehicle seconds
(1 s; and older than `stale_after_floor_wall_s` ground seconds) makes the whole formation HOLD: progress
along the tape is paused and every vehicle gets its current station target with zero velocity,
setpoints keep streaming. If it comes back within `stale_abort_s` vehicle seconds (5 s; at least
`stale_abort_floor_wall_s` ground seconds) still in OFFBOARD, the maneuver resumes where it paused;
otherwise the flight aborts. (The ground-time floors keep a ground-side hiccup, which a sim at
speed-up K stretches K-fold in vehicle time, from passing for a lost vehicle.)

Abort paths — Ctrl-C (task cancellation), a stale vehicle beyond the timeout, a vehicle seen outside
OFFBOARD or disarmed (a failsafe), a refused or unacknowledged command, a link error, the loop timeout
T = 3 L_tape / v_ref + 60 s — all end in the same `finally`: every vehicle in the air is switched to
HOLD, a vehicle that refuses HOLD is told to LAND, and the outcome is one line naming the cause and
the state each vehicle was left in. A planner that stalled (pure APF) flies its truncated path, holds
there and reports the failure with the stall point.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mavformation.bridge import Fleet, FleetCommandError, Tap
from mavformation.errors import CommandError, FlightAbortedError, LinkError
from mavformation.formation.control import Commands, ControllerState, FormationController
from mavformation.formation.metrics import formation_error_m, shape_signals
from mavformation.frames import enu_to_ned, ned_to_enu, planar_to_ned
from mavformation.runtime.assembly import Assembly
from mavformation.runtime.prepare import Prepared
from mavformation.runtime.summary import FlightRecorder
from mavformation.state import FlightMode, LandedState, Setpoint, VehicleState
from mavformation.telemetry.sink import TelemetrySink

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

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


@dataclass(frozen=True, slots=True)
class FlightOptions:
    """Runtime settings of one flight. Times are vehicle seconds unless named `_wall_s`."""

    altitude_m: float
    rate_hz: float
    cruise_speed_m_s: float
    stale_after_s: float = 1.0
    stale_abort_s: float = 5.0
    # ground-time floors of the two stale thresholds: at a sim speed-up K a ground hiccup of h seconds
    # looks like K h vehicle seconds of silence, which is the ground's problem, not the vehicle's
    stale_after_floor_wall_s: float = 0.3
    stale_abort_floor_wall_s: float = 1.5
    # PX4 COM_OF_LOSS_T to set before OFFBOARD (None = keep the vehicle's; see session.py)
    offboard_loss_timeout_s: float | None = None
    goal_hold_s: float = 2.0
    land_at_goal: bool = True
    wait_landed: bool = True  # after a successful flight, wait until every vehicle is on the ground
    prime_s: float = 1.0
    takeoff_timeout_s: float = 120.0
    land_timeout_s: float = 120.0
    discovery_timeout_wall_s: float = 15.0
    healthy_timeout_wall_s: float = 15.0
    timeout_s: float | None = None  # control loop; None = 3 L_tape / v_ref + 60 s (docs/algorithms.md §8.1)
    sink_every_ticks: int = 1  # on_tick to the sinks every k-th tick (the tlog keeps every message)

    def __post_init__(self) -> None:
        for name in ("altitude_m", "rate_hz", "cruise_speed_m_s", "stale_after_s", "stale_abort_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"FlightOptions.{name}: must be > 0 (got {getattr(self, name)!r})")
        if self.rate_hz <= 2.0:
            raise ValueError(f"FlightOptions.rate_hz: must be > 2 Hz for PX4 offboard (got {self.rate_hz})")

    def loop_timeout_s(self, tape_length_m: float) -> float:
        if self.timeout_s is not None:
            return self.timeout_s
        return 3.0 * tape_length_m / self.cruise_speed_m_s + 60.0


@dataclass(frozen=True, slots=True)
class Progress:
    """A live view of the flight for the progress line (called every tick; the caller throttles)."""

    phase: str
    vehicle_time_s: float
    sigma_m: float
    length_m: float
    dpf_m: float
    clearance_m: float
    separation_m: float
    stale_sysids: tuple[int, ...]
    clock_rate: float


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

    def line(self) -> str:
        verdict = "flight succeeded" if self.success else f"flight FAILED in {self.phase}"
        return f"{verdict}: {self.reason}; vehicles: {self.safe_state}"


class _AbortError(FlightAbortedError):
    """Raised inside the loop; caught by `run_flight`, which makes the fleet safe."""


@dataclass(slots=True)
class _Loop:
    """Mutable state of the control loop between ticks."""

    phase: str = "assemble"
    state: ControllerState | None = None
    assembly: Assembly | None = None
    assembly_elapsed_s: float = 0.0
    previous_tick_s: float | None = None
    accelerations_m_s2: FloatArray | None = None
    stale_since_s: dict[int, float] = field(default_factory=dict)
    holding: bool = False
    goal_since_s: float | None = None


async def run_flight(prepared: Prepared, endpoints: str | Sequence[str], sysids: Sequence[int], *,
                     options: FlightOptions, recorder: FlightRecorder, sink: TelemetrySink,
                     flavour: str = "auto", tap: Tap | None = None,
                     progress: Callable[[Progress], None] | None = None,
                     wall_clock: Callable[[], float] = time.monotonic) -> FlightOutcome:
    """Fly `prepared` with the vehicles at `endpoints` (formation index i = position of sysids[i])."""
    flight = _Flight(prepared, options, recorder, sink=sink, progress=progress, wall_clock=wall_clock)
    return await flight.run(endpoints, sysids, flavour, tap)


class _Flight:
    def __init__(self, prepared: Prepared, options: FlightOptions, recorder: FlightRecorder, *,
                 sink: TelemetrySink, progress: Callable[[Progress], None] | None,
                 wall_clock: Callable[[], float]) -> None:
        self.prepared = prepared
        self.options = options
        self.recorder = recorder
        self.sink = sink
        self.progress = progress
        self.wall_clock = wall_clock
        self.fleet: Fleet | None = None
        self.airborne = False
        self.phase = "connect"
        self.events: list[str] = []
        self.last_snapshot: dict[int, VehicleState] = {}
        self._last_targets_ned: tuple[FloatArray, FloatArray, FloatArray] | None = None  # pos, vel, acc
        self._live_clearance_m = math.nan  # the recorder's live signals, refreshed every few ticks
        self._live_separation_m = math.nan
        self._rate = 1.0  # the vehicles' clock rate, sampled once per tick

    # ------------------------------------------------------------------ outline
    async def run(self, endpoints: str | Sequence[str], sysids: Sequence[int], flavour: str,
                  tap: Tap | None) -> FlightOutcome:
        wall0 = self.wall_clock()
        t_first: float | None = None
        connect_wall: float | None = None
        success, reason, goal = False, "", False
        try:
            rates = {LOCAL_POSITION_NED: 1.25 * self.options.rate_hz, **_SLOW_STREAMS_HZ}
            self.fleet = await Fleet.open(endpoints, sysids, flavour=flavour, tap=tap,
                                          discovery_timeout_s=self.options.discovery_timeout_wall_s,
                                          message_rates_hz=rates)
            fleet = self.fleet
            await fleet.wait_healthy(self.options.healthy_timeout_wall_s)
            t_first = fleet.vehicle_time_s()  # sim_duration_s counts from here
            connect_wall = self.wall_clock() - wall0
            self._event(None, f"fleet healthy: sysids {list(fleet.sysids)}")
            if self.prepared.controller is None:
                raise _AbortError(self.prepared.failure or "nothing to fly")
            self.phase = "takeoff"
            self.airborne = True  # from the first arm on, every exit must make the fleet safe
            await fleet.takeoff(self.options.altitude_m, timeout_s=self.options.takeoff_timeout_s)
            self._event(None, f"all vehicles at {self.options.altitude_m:g} m")
            self.phase = "offboard"
            await self._set_offboard_loss_timeout(fleet)
            hold = self._hold_here(fleet)
            await fleet.enter_offboard(lambda: hold, prime_s=self.options.prime_s,
                                       rate_hz=self.options.rate_hz)
            self._event(None, "OFFBOARD on every vehicle")
            goal = await self._loop(fleet, self.prepared.controller)
            success = goal and self.prepared.failure is None
            reason = "goal reached" if success else (self.prepared.failure or "maneuver ended early")
        except _AbortError as exc:
            reason = f"aborted: {exc}"
        except CommandError as exc:  # FleetCommandError included
            reason = f"command refused: {exc}"
        except LinkError as exc:
            reason = f"link error: {exc}"
        except asyncio.CancelledError:
            task = asyncio.current_task()
            if task is not None:
                task.uncancel()  # the flight converts Ctrl-C into an outcome after making the fleet safe
            reason = "interrupted (Ctrl-C)"
        finally:
            # also on an unexpected error (which then propagates): make safe, then close the links
            try:
                safe_state = await self._finish(land=success and self.options.land_at_goal)
            finally:
                done = self.fleet
                rate = done.vehicle_clock_rate() if done is not None else 1.0
                duration = None
                if done is not None and t_first is not None:
                    duration = done.vehicle_time_s() - t_first
                if done is not None:
                    await done.close()
        self._event(None, reason)
        return FlightOutcome(success=success, reason=reason, phase=self.phase, safe_state=safe_state,
                             sim_duration_s=duration, flight_wall_s=self.wall_clock() - wall0,
                             clock_rate=rate, vehicles=self._vehicle_rows(), events=tuple(self.events),
                             connect_wall_s=connect_wall)

    async def _finish(self, *, land: bool) -> str:
        """Leave every vehicle safe: LAND after success, else HOLD (LAND for a vehicle refusing HOLD)."""
        fleet = self.fleet
        if fleet is None:
            return "not connected"
        if not self.airborne:
            self.last_snapshot = fleet.snapshot()
            return "on the ground (never armed)"
        if land:
            try:
                await fleet.land(wait=self.options.wait_landed, timeout_s=self.options.land_timeout_s)
                self.last_snapshot = fleet.snapshot()
                return "all landed" if self.options.wait_landed else "all LAND"
            except FleetCommandError as exc:  # the ones that refused LAND are held instead
                log.warning("landing: %s", exc)
                landed = f"{_names(fleet, exc.succeeded)} LAND; " if exc.succeeded else ""
                return landed + await self._make_safe(fleet, sorted(exc.failures))
            except LinkError as exc:
                log.warning("landing: %s", exc)
        return await self._make_safe(fleet)

    async def _make_safe(self, fleet: Fleet, indices: Sequence[int] | None = None) -> str:
        chosen = list(range(len(fleet))) if indices is None else list(indices)
        refused: dict[int, Exception] = {}
        try:
            await fleet.hold(chosen)
        except FleetCommandError as exc:
            refused = dict(exc.failures)
        unreachable: list[int] = []
        landing: list[int] = []
        if refused:
            try:
                await fleet.land(indices=sorted(refused))
                landing = sorted(refused)
            except FleetCommandError as exc:
                unreachable = sorted(exc.failures)
                landing = [i for i in refused if i not in exc.failures]
        self.last_snapshot = fleet.snapshot()
        holding = [i for i in chosen if i not in refused]
        parts = []
        if holding:
            parts.append(f"{_names(fleet, holding)} HOLD")
        if landing:
            parts.append(f"{_names(fleet, landing)} LAND")
        if unreachable:
            parts.append(f"{_names(fleet, unreachable)} unreachable (left to its own failsafe: "
                         f"{', '.join(fleet.link(i).mode.name for i in unreachable)} when last heard)")
        return "; ".join(parts)

    # ------------------------------------------------------------------ the control loop
    async def _loop(self, fleet: Fleet, controller: FormationController) -> bool:
        """Run the formation until the goal hold is over (True) or the tape ended short (False)."""
        opts = self.options
        maneuver = controller.maneuver
        dt = 1.0 / opts.rate_hz
        n = len(fleet)
        t0 = fleet.vehicle_time_s()
        deadline = t0 + opts.loop_timeout_s(maneuver.length_m)
        xy, _ = self._positions(fleet.snapshot())
        loop = _Loop(state=controller.initial_state(), accelerations_m_s2=np.zeros((n, 2)))
        loop.assembly = Assembly.to_maneuver(maneuver, xy, opts.cruise_speed_m_s)
        if loop.assembly.fit_residual_m > 1.0:
            log.warning("the vehicles are up to %.1f m away from the nominal shape: the assembly starts "
                        "with a jump", loop.assembly.fit_residual_m)
        self.phase = "assemble"
        next_t = t0
        while True:
            await self._sleep_until(fleet, next_t)
            now = fleet.vehicle_time_s()
            if now >= next_t:  # else the vehicles' clock stalled: tick anyway, keep streaming
                if now - next_t > dt:
                    self.recorder.note_overrun()
                    next_t = now
                next_t += dt
            snapshot = fleet.snapshot()
            self.last_snapshot = snapshot
            xy, vel = self._positions(snapshot)  # once per tick: the control step and the recorder share it
            commands = self._tick(fleet, controller, loop, snapshot, now, xy=xy, vel=vel)
            if now > deadline:
                raise _AbortError(f"timeout: control loop exceeded {deadline - t0:.0f} s "
                             f"(σ = {self._sigma(loop):.1f} of {maneuver.length_m:.1f} m)")
            self._send(fleet, commands)
            self._record(fleet, controller, loop, snapshot=snapshot, xy=xy, commands=commands, now=now)
            loop.previous_tick_s = now
            held = now - loop.goal_since_s if loop.goal_since_s is not None else -math.inf
            if held >= opts.goal_hold_s:
                return self.prepared.failure is None

    def _tick(self, fleet: Fleet, controller: FormationController, loop: _Loop,
              snapshot: dict[int, VehicleState], now: float, *, xy: FloatArray, vel: FloatArray) -> Commands:
        """One control decision from the snapshot; _AbortError on a failsafe or a lost vehicle."""
        opts = self.options
        maneuver = controller.maneuver
        rate = self._rate = fleet.vehicle_clock_rate()
        # position age is the sharper signal (tens of Hz against the 1 Hz HEARTBEAT behind link_ok)
        stale = [i for i, s in snapshot.items()
                 if s.age_s > opts.stale_after_floor_wall_s and s.age_s * rate > opts.stale_after_s]
        for i, s in snapshot.items():
            if i in stale:
                continue
            if not s.armed or s.mode is not FlightMode.OFFBOARD:
                state = "disarmed" if not s.armed else f"mode {s.mode.name}"
                raise _AbortError(f"failsafe: sysid {s.sysid} left OFFBOARD ({state})")
        for i in stale:
            if i not in loop.stale_since_s:
                loop.stale_since_s[i] = now
                self._event(snapshot[i].sysid, "link stale: the formation holds", level="WARN")
        for i in [i for i in loop.stale_since_s if i not in stale]:
            del loop.stale_since_s[i]
            self._event(snapshot[i].sysid, "link back: the formation resumes")
        if loop.stale_since_s:
            worst = max(loop.stale_since_s, key=lambda i: now - loop.stale_since_s[i])
            silent = now - loop.stale_since_s[worst]
            if silent > max(opts.stale_abort_s, opts.stale_abort_floor_wall_s * rate):
                raise _AbortError(f"sysid {snapshot[worst].sysid} silent for {silent:.1f} s "
                             f"(> {opts.stale_abort_s:g} s stale timeout)")
            loop.holding = True
            return self._hold_commands(maneuver, loop)
        dt_tick = 0.0 if loop.previous_tick_s is None else now - loop.previous_tick_s
        resumed, loop.holding = loop.holding, False
        if loop.phase == "assemble":
            assert loop.assembly is not None
            if not resumed:
                loop.assembly_elapsed_s += dt_tick
            if not loop.assembly.done(loop.assembly_elapsed_s):
                return loop.assembly.commands(loop.assembly_elapsed_s)
            loop.phase = self.phase = "maneuver"
            self.recorder.start_maneuver(now)
            self._event(None, "assembled: maneuver starts")
        assert loop.state is not None and loop.accelerations_m_s2 is not None
        if resumed and loop.state.last_t_s is not None:
            # a hold paused the progress clock: continue as if the previous tick had just happened
            loop.state = dataclasses.replace(loop.state, last_t_s=loop.previous_tick_s)
        loop.state, commands = controller.step(loop.state, now, xy, vel, loop.accelerations_m_s2)
        loop.accelerations_m_s2 = np.array(commands.acceleration_m_s2)
        if loop.phase == "maneuver" and controller.finished(loop.state):
            loop.phase = self.phase = "end_of_tape" if self.prepared.failure else "goal"
            loop.goal_since_s = now
            ended = "end of the tape: holding" if self.prepared.failure else "goal reached: holding"
            self._event(None, ended)
        return commands

    async def _set_offboard_loss_timeout(self, fleet: Fleet) -> None:
        timeout = self.options.offboard_loss_timeout_s
        px4 = [i for i in range(len(fleet)) if (f := fleet.link(i).flavour) is not None and f.name == "px4"]
        if timeout is None or not px4:
            return
        results = await asyncio.gather(*(fleet.link(i).set_param("COM_OF_LOSS_T", timeout) for i in px4),
                                       return_exceptions=True)
        for i, result in zip(px4, results, strict=True):
            if isinstance(result, Exception):
                raise CommandError(f"sysid {fleet.sysids[i]}: PARAM_SET COM_OF_LOSS_T failed: {result}")
        self._event(None, f"COM_OF_LOSS_T = {timeout:g} s on every vehicle")

    def _hold_commands(self, maneuver: Any, loop: _Loop) -> Commands:
        if loop.phase == "assemble":
            assert loop.assembly is not None
            pos = loop.assembly.targets_at(loop.assembly_elapsed_s)
        else:
            pos = maneuver.targets_at(self._sigma(loop))
        zeros = np.zeros_like(pos)
        if loop.accelerations_m_s2 is not None:
            loop.accelerations_m_s2 = zeros
        return Commands(position_m=pos, velocity_m_s=zeros, acceleration_m_s2=zeros)

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _sigma(loop: _Loop) -> float:
        return 0.0 if loop.state is None else loop.state.progress.sigma_m

    @staticmethod
    def _positions(snapshot: dict[int, VehicleState]) -> tuple[FloatArray, FloatArray]:
        order = sorted(snapshot)
        xy, _ = ned_to_enu(np.stack([snapshot[i].position_ned_m for i in order]))
        vel, _ = ned_to_enu(np.stack([snapshot[i].velocity_ned_m_s for i in order]))
        return xy, vel

    def _hold_here(self, fleet: Fleet) -> list[Setpoint]:
        snapshot = fleet.snapshot()
        xy, _ = self._positions(snapshot)
        ned = enu_to_ned(xy, self.options.altitude_m)
        return [Setpoint(fleet.sysids[i], ned[i], np.zeros(3), None) for i in range(len(fleet))]

    def _send(self, fleet: Fleet, commands: Commands) -> None:
        # arrays straight to the wire: Setpoint objects are built only for the (decimated) sinks
        targets = (enu_to_ned(commands.position_m, self.options.altitude_m),
                   planar_to_ned(commands.velocity_m_s), planar_to_ned(commands.acceleration_m_s2))
        fleet.send_targets(*targets)
        self._last_targets_ned = targets

    def _last_setpoints(self, fleet: Fleet) -> dict[int, Setpoint]:
        if self._last_targets_ned is None:
            return {}
        pos, vel, acc = self._last_targets_ned
        return {sysid: Setpoint(sysid, pos[i], vel[i], acc[i]) for i, sysid in enumerate(fleet.sysids)}

    def _record(self, fleet: Fleet, controller: FormationController, loop: _Loop, *,
                snapshot: dict[int, VehicleState], xy: FloatArray, commands: Commands, now: float) -> None:
        signals = self.recorder.record(now, self.wall_clock(), xy)
        self._live_clearance_m = signals.get("clearance_closest_m", self._live_clearance_m)
        self._live_separation_m = signals.get("min_separation_m", self._live_separation_m)
        maneuver = controller.maneuver
        sigma = self._sigma(loop) if loop.phase != "assemble" else 0.0
        if (self.recorder.ticks - 1) % self.options.sink_every_ticks == 0:
            shape = shape_signals(maneuver, sigma)
            leaders = list(controller.graph.shape.leaders)
            signals.update(sigma_m=sigma, s_par=shape.s_par, s_perp=shape.s_perp, sc=shape.sc,
                           theta_rad=shape.theta_rad,
                           dpf_cmd=formation_error_m(controller.graph, xy, commands.position_m[leaders]))
            self.sink.on_tick(now, {s.sysid: s for s in snapshot.values()},
                              self._last_setpoints(fleet), signals,
                              targets_xy_m=dict(zip(fleet.sysids, commands.position_m, strict=True)))
        else:  # the ticks in between: their signals only, so every tick's δpf is recorded
            self.sink.on_signals(now, signals)
        if self.progress is not None:
            stale = tuple(snapshot[i].sysid for i in loop.stale_since_s)
            self.progress(Progress(phase="hold" if loop.holding else loop.phase, vehicle_time_s=now,
                                   sigma_m=sigma, length_m=maneuver.length_m, dpf_m=signals["dpf_actual"],
                                   clearance_m=self._live_clearance_m,
                                   separation_m=self._live_separation_m, stale_sysids=stale,
                                   clock_rate=self._rate))

    async def _sleep_until(self, fleet: Fleet, t_vehicle_s: float) -> None:
        """Sleep until the vehicles' clock reaches `t_vehicle_s`, but at most 1.5 nominal periods of
        ground time: when the vehicles' clock estimate stalls (a simulator that fell behind its
        extrapolation), the stream must go on or PX4 leaves OFFBOARD (COM_OF_LOSS_T)."""
        wall_limit = self.wall_clock() + 1.5 / (self.options.rate_hz * max(self._rate, 1.0))
        while (left := t_vehicle_s - fleet.vehicle_time_s()) > 0.0:
            wall_left = wall_limit - self.wall_clock()
            if wall_left <= 0.0:
                return
            await asyncio.sleep(min(left / max(self._rate, 1e-3), wall_left))

    def _event(self, sysid: int | None, text: str, *, level: str = "INFO") -> None:
        fleet = self.fleet
        t = fleet.vehicle_time_s() if fleet is not None else math.nan
        who = "fleet" if sysid is None else f"sysid {sysid}"
        self.events.append(f"{t:9.2f} {who}: {text}")
        log.log(logging.WARNING if level == "WARN" else logging.INFO, "%s: %s", who, text)
        self.sink.on_event(t, sysid, text, level=level)

    def _vehicle_rows(self) -> tuple[dict[str, Any], ...]:
        fleet = self.fleet
        if fleet is None:
            return ()
        clearance = self.recorder.clearance_by_vehicle_m()
        rows = []
        for i in range(len(fleet)):
            link = fleet.link(i)
            s = self.last_snapshot.get(i) or link.state()
            assert s is not None
            rows.append({
                "index": i, "sysid": s.sysid, "mode": link.mode.name, "armed": link.armed,
                "landed_state": LandedState(s.landed_state).name, "link_ok": link.link_ok,
                "position_ned_m": [round(float(v), 3) for v in s.position_ned_m],
                "min_clearance_m": None if clearance is None else round(float(clearance[i]), 4),
                "frames_in": link.codec.stats.frames_in, "frames_out": link.codec.stats.frames_out,
            })
        return tuple(rows)


def _names(fleet: Fleet, indices: Sequence[int]) -> str:
    ids = [str(fleet.sysids[i]) for i in indices]
    if len(ids) == len(fleet):
        return "all"
    return ("sysid " if len(ids) == 1 else "sysids ") + ",".join(ids)
