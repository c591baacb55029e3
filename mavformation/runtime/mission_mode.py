"""`fly --mode mission`: the vehicles fly their uploaded waypoint plans in AUTO; the ground only watches.

The flight up to the maneuver is the offboard one (take-off, OFFBOARD, the assembly into the first
station's shape: `ControlLoop` with `assemble_only`), so the missions start from where the vehicles
actually are. Then, still streaming hold setpoints, every vehicle's current item is set to its first leg
(`export.MANEUVER_START_INDEX`) and all are switched to MISSION in one go (`start_missions`): in lockstep
they receive it in the same tick, and that tick's vehicle time is the start of the maneuver's clock.

`MissionMonitor` is the control loop without control: on the same ticks, in the same time base (vehicle
time since the start = the maneuver's nominal time, which the offboard reference also follows when no
tick overruns), it checks every vehicle is still armed and in MISSION (a fence action or any other mode
change aborts, as leaving OFFBOARD does), aborts on a vehicle silent beyond the stale window (there is
no hold to fall back on: the vehicles fly on), records each tick for the sinks with the nominal targets,
and measures each vehicle's distance from where its plan says it should be at that time. It ends when
every vehicle reported its last item reached (or sits on it), after the goal hold.

Each tick the mission guard (mission_guard.py) decides which vehicle to pause and which to continue;
the commands go out as tasks of their own (a PX4 pause is a confirmed switch to HOLD, so a paused PX4
vehicle in HOLD is not a failsafe), each decision is an event, and a command that fails aborts.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mavformation.bridge import Fleet
from mavformation.formation.control import Commands
from mavformation.formation.trajectory import Maneuver
from mavformation.runtime.control_loop import AbortError, ControlLoop, _State, positions
from mavformation.runtime.guard import guard_margin_m
from mavformation.runtime.mission_guard import MissionGuard, Tracks
from mavformation.runtime.stale import StalePolicy
from mavformation.state import FlightMode, VehicleState
from mavformation.waypoints.export import MANEUVER_START_INDEX, ExportSettings, schedules
from mavformation.waypoints.items import VehiclePlan
from mavformation.waypoints.track import chord_positions

ON_LAST_ITEM_M = 1.0  # a vehicle this close to its last waypoint, on it, has finished (a lost REACHED)
# the missions start from the first station's shape: every vehicle within this of its place, this slow
SETTLED_M = 0.1
SETTLED_M_S = 0.1
SETTLE_POLL_S = 0.1
TRACK_SAMPLE_S = 0.1  # the guard's planned tracks, sampled (the projection interpolates between)


@dataclass(frozen=True, slots=True)
class MissionModeResult:
    """Vehicle time the missions started, how long until all finished, and per vehicle the largest
    distance between its reported position and its plan's position at the same time."""

    start_s: float
    duration_s: float | None
    plan_deviation_m: tuple[float, ...]
    guard: dict[str, object]

    def as_dict(self) -> dict[str, Any]:
        return {"start_s": round(self.start_s, 3),
                "duration_s": None if self.duration_s is None else round(self.duration_s, 3),
                "max_plan_deviation_m": round(max(self.plan_deviation_m, default=math.nan), 3),
                "plan_deviation_m": [round(d, 3) for d in self.plan_deviation_m], "guard": self.guard}


def mission_guard(maneuver: Maneuver, time_scale: float, separation_m: float, sysids: tuple[int, ...]
                  ) -> MissionGuard:
    """The guard over the tracks the plans fly (exported with progress factor `time_scale`): every
    vehicle's time-aligned legs between its switch points, on the flight's clock; the offboard guard's
    band above d_sep."""
    legs = schedules(maneuver, ExportSettings(time_scale=time_scale), separation_m)
    times = np.arange(0.0, max(float(leg.times_s[-1]) for leg in legs) + TRACK_SAMPLE_S, TRACK_SAMPLE_S)
    positions_m = np.stack([chord_positions(times, leg.switch_m, leg.times_s) for leg in legs], axis=1)
    margin = guard_margin_m(separation_m, float(np.min(maneuver.separation_m)))
    return MissionGuard(Tracks(times, positions_m), separation_m, margin, sysids)


async def start_missions(fleet: Fleet, places_xy_m: np.ndarray) -> float:
    """Once every vehicle has settled on its place (`SETTLED_M`, `SETTLED_M_S`), every vehicle's current
    item to its first leg, then all to MISSION together; returns the vehicle time the mode change went
    out (the start of the maneuver's clock). The caller streams the hold setpoints meanwhile."""

    def settled() -> bool:
        xy, vel = positions(fleet.snapshot())
        return bool(np.all(np.hypot(*(xy - places_xy_m).T) <= SETTLED_M)
                    and np.all(np.hypot(*vel.T) <= SETTLED_M_S))

    while not settled():
        await fleet.sleep_vehicle_s(SETTLE_POLL_S)
    await asyncio.gather(*(fleet.link(i).set_current_item(MANEUVER_START_INDEX) for i in range(len(fleet))))
    start_s = fleet.vehicle_time_s()
    await fleet.set_mode(FlightMode.MISSION)
    return start_s


class MissionMonitor(ControlLoop):
    """The ticks of a mission-mode flight (see the module docstring); `run()` -> True at the goal."""

    def __init__(self, *args: Any, start_s: float, plans: tuple[VehiclePlan, ...],
                 mission_guard: MissionGuard, time_scale: float = 1.0, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.start_s = start_s
        self.time_scale = time_scale
        self.mission_guard = mission_guard
        self._supervised: set[int] = set()  # paused by the guard, not yet seen flying its mission again
        self._commands: set[asyncio.Future[None]] = set()
        self._failed: str | None = None
        order = {p.sysid: p for p in plans}
        self._last = [len(order[s].mission) - 1 for s in self.fleet.sysids]
        self._finished = np.zeros(len(self.fleet), dtype=bool)
        self._deviation = np.zeros(len(self.fleet))
        self._finish_s: float | None = None

    def result(self) -> MissionModeResult:
        duration = None if self._finish_s is None else self._finish_s - self.start_s
        return MissionModeResult(self.start_s, duration, tuple(float(d) for d in self._deviation),
                                 self.mission_guard.as_dict())

    async def run(self) -> bool:
        try:
            return await super().run()
        finally:
            for task in self._commands:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await task

    def _command(self, index: int, pause: bool) -> None:
        """Pause or continue vehicle `index` in a task of its own; a failure aborts at the next tick."""
        link = self.fleet.link(index)
        if pause:
            self._supervised.add(index)

        async def send() -> None:
            try:
                await link.pause_mission(pause)
            except Exception as exc:
                self._failed = f"mission guard: sysid {self.fleet.sysids[index]} " \
                               f"{'pause' if pause else 'continue'} " \
                               f"failed ({exc})"
                return
            if not pause and index not in self.mission_guard.waiting_for:
                self._supervised.discard(index)

        task = asyncio.ensure_future(send())
        self._commands.add(task)
        task.add_done_callback(self._commands.discard)

    def _supervise(self, now: float, xy: np.ndarray, vel: np.ndarray) -> None:
        guard = self.mission_guard
        if self._failed is not None:
            raise AbortError(self._failed)
        logged = len(guard.log)
        decision = guard.decide(xy, vel, now_s=now - self.start_s, dt_s=1.0 / self.settings.rate_hz,
                                finished=self._finished)
        for entry in guard.log[logged:]:
            sysid = int(entry["sysid"])  # type: ignore[call-overload]
            self.event(sysid, guard.describe(entry), level="WARN" if entry["action"] == "pause" else "INFO")
        for i in decision.resume:
            self._command(i, False)
        for i in decision.pause:
            self._command(i, True)
        if (stuck := guard.stuck(now - self.start_s)) is not None:
            raise AbortError(stuck)

    def _initial_state(self) -> _State:
        self.set_phase("mission")
        self.recorder.start_maneuver(self.start_s)
        state = _State(stale=StalePolicy(self.timing), phase="maneuver",
                       controller=self.controller.initial_state())
        self.event(None, "missions started: the vehicles fly their waypoint plans")
        return state

    def _tick(self, state: _State, snapshot: dict[int, VehicleState], now: float, *,
              xy: np.ndarray, vel: np.ndarray) -> Commands:
        maneuver, timing = self.controller.maneuver, self.timing
        stamps = np.array([snapshot[i].time_s for i in sorted(snapshot)])
        ages = now - (stamps - self._offsets_s)
        fresh = ages <= timing.hold_after_s
        for i, s in snapshot.items():
            self._finished[i] |= self.fleet.link(i).mission_progress().reached >= self._last[i]
            paused = i in self._supervised and s.mode is FlightMode.HOLD
            if not s.armed or (s.mode is not FlightMode.MISSION and not self._finished[i] and not paused):
                what = "disarmed" if not s.armed else f"mode {s.mode.name}"
                raise AbortError(f"failsafe: sysid {s.sysid} left MISSION ({what})")
        if not np.all(ages <= timing.abort_after_s):
            worst = int(np.argmax(np.nan_to_num(ages, nan=math.inf)))
            raise AbortError(f"sysid {snapshot[worst].sysid} silent for {ages[worst]:.1f} s in mission mode "
                             f"(> {timing.abort_after_s:g} s stale window; {timing.limited_by})")
        self._supervise(now, xy, vel)
        tau = min((now - self.start_s) * self.time_scale, maneuver.duration_s)
        reference = maneuver.reference_at_time(tau)
        gap = np.hypot(*(xy - reference.position_m).T)
        self._deviation = np.where(fresh, np.maximum(self._deviation, gap), self._deviation)
        if tau >= maneuver.duration_s:  # on its last waypoint after the plan's end: done (lost REACHED)
            still = np.hypot(*vel.T) < 0.3
            self._finished |= fresh & still & (gap <= ON_LAST_ITEM_M)
        assert state.controller is not None
        state.controller = dataclasses.replace(state.controller, progress=maneuver.progress(tau))
        if state.phase == "maneuver" and self._finished.all():
            self._finish_s = now
            state.phase = "end_of_tape" if self.plan_failed else "goal"
            self.set_phase(state.phase)
            state.goal_since_s = now
            self.event(None, "every vehicle finished its mission: holding")
        return Commands(position_m=reference.position_m, velocity_m_s=reference.velocity_m_s,
                        acceleration_m_s2=reference.acceleration_m_s2)

    def _send(self, commands: Commands) -> None:
        """Nothing: in mission mode the vehicles fly their own plans."""
