"""The fixed-rate formation loop: snapshot -> stale policy -> pure control step -> setpoints -> sinks.

Ticks follow the vehicles' clock through a `Pacing` (pacing.py): with the built-in simulator in
lockstep they fall exactly on `t0 + k / rate_hz` vehicle seconds; with external vehicles the loop
sleeps on the telemetry clock. Phases: `assemble` (the planned collision-free moves from where the
vehicles are to the maneuver's first station, `assembly.py`), `maneuver`, `goal` (hold at the last station for
`goal_hold_s`; `end_of_tape` when the plan did not reach the goal).

Reference time. The maneuver's progress clock advances by the tick's period — but a tick that starts
more than `overrun_tolerance` periods late (external vehicles are real time: a late ground cannot stop
them) advances it by one nominal period only, so the targets slow down instead of jumping ahead; every
such overrun is counted and its lateness summed (`reference_lag_s`). In lockstep no tick is ever late.

Stale-vehicle policy (`stale.StalePolicy`, thresholds from `failsafe.FailsafeTiming`, in vehicle seconds
of position age `now - stamp`, the stamp on the fleet's clock): a vehicle whose latest position is older
than `hold_after_s` makes the whole formation HOLD — progress pauses, every vehicle gets the targets of
the station where the silent vehicle's autopilot comes to rest on its last setpoint (`_coast_sigma`) with
zero velocity, setpoints keep streaming; if it comes back still in OFFBOARD the maneuver resumes from that
station, ramping up from rest (the guard's rate); once it is older than `abort_after_s` the flight aborts.
A vehicle seen out of OFFBOARD or disarmed (a failsafe, a pilot) aborts at once. The positions of a stale
tick do not count toward δpf.

Telemetry age. Every report's age is known from its stamp; positions are brought to the age the control
law assumes (`control.measurement_delay_ticks`) along their reported velocities before the control step,
so link delay and loss do not add phase lag the stability check did not account for.

Progress rate. The maneuver's progress runs at r = k · g_guard: k from the vehicles' limits (limits.py,
fixed at connect), g_guard from the separation guard (guard.py, each tick); both scale the references'
speed by r and their acceleration by r², never the shape. The assembly's clock runs at g_guard alone:
its legs are already planned within each vehicle's limits.

Feed-forward limit. An autopilot holds a setpoint's acceleration feed-forward until the next setpoint
arrives; on a lossy link (30 % loss: three ticks in a row lost ~3 % of the time) a large one acts for
several ticks and drives the vehicle off. So the acceleration sent is capped (`max_feedforward_m_s2`,
twice the mission's planned acceleration limit); the position and velocity targets are not touched.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mavformation.bridge import Fleet
from mavformation.errors import FlightAbortedError
from mavformation.formation.control import Commands, ControllerState, FormationController
from mavformation.formation.metrics import formation_error_m, shape_signals
from mavformation.formation.trajectory import ProgressStep
from mavformation.frames import enu_to_ned, ned_to_enu, planar_to_ned
from mavformation.runtime.assembly import AssemblyPlan
from mavformation.runtime.estimator_watch import EstimatorWatch
from mavformation.runtime.failsafe import FailsafeTiming
from mavformation.runtime.guard import SeparationGuard, guard_margin_m, horizon_s
from mavformation.runtime.pacing import Pacing
from mavformation.runtime.stale import StalePolicy
from mavformation.runtime.summary import FlightRecorder
from mavformation.state import FlightMode, Setpoint, VehicleState
from mavformation.telemetry.sink import TelemetrySink

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)
_MAX_UPLINK_S = 0.5
_LOG_TICKS = 200  # the progress of the last ticks (10 s at 20 Hz): where a silent vehicle was


class AbortError(FlightAbortedError):
    """Raised inside the flight; caught by `run_flight`, which makes the fleet safe."""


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


@dataclass(slots=True)
class LoopSettings:
    """What the loop needs of the flight options."""

    altitude_m: float
    rate_hz: float
    cruise_speed_m_s: float
    goal_hold_s: float
    timeout_s: float  # vehicle seconds
    sink_every_ticks: int
    overrun_tolerance: float
    max_feedforward_m_s2: float = math.inf  # acceleration feed-forward limit of every setpoint
    assemble_only: bool = False  # return once assembled (mission mode: the vehicles fly the rest)
    progress_factor: float = 1.0  # time scale of the maneuver from the vehicles' limits (limits.py)


@dataclass(slots=True)
class _State:
    """Mutable state of the control loop between ticks."""

    stale: StalePolicy
    phase: str = "assemble"
    controller: ControllerState | None = None
    assembly: AssemblyPlan | None = None
    assembly_elapsed_s: float = 0.0
    reference_s: float = 0.0  # the progress clock's time: vehicle time minus pauses and overruns
    previous_tick_s: float | None = None
    accelerations_m_s2: FloatArray | None = None
    holding: bool = False
    goal_since_s: float | None = None
    rate: float = 1.0  # the progress rate of the previous tick (its change feeds σ̈)
    hold_sigma_m: float = 0.0  # the station a stale hold holds the formation at (`_coast_sigma`)
    hold_xy: FloatArray | None = None  # a doubted vehicle's hold: everyone where it was when it began
    progress_log: deque[tuple[float, ProgressStep]] = field(default_factory=lambda: deque(maxlen=_LOG_TICKS))


class ControlLoop:
    """One run of the formation loop over an OFFBOARD fleet; `run()` -> True at the goal."""

    def __init__(self, fleet: Fleet, controller: FormationController, pacing: Pacing, *,
                 settings: LoopSettings, timing: FailsafeTiming, recorder: FlightRecorder,
                 sink: TelemetrySink, shared_clock: bool, plan_failed: bool, assembly: AssemblyPlan,
                 event: Callable[..., None], set_phase: Callable[[str], None],
                 progress: Callable[[Progress], None] | None = None,
                 wall_clock: Callable[[], float] = time.monotonic,
                 position_accuracy_m: FloatArray | None = None) -> None:
        """`position_accuracy_m` (N,): what each vehicle states its position is good to (the guard's
        allowance, `guard.predicted_min_distance`); None: exact positions."""
        self.fleet = fleet
        self.controller = controller
        self.pacing = pacing
        self.settings = settings
        self.timing = timing
        self.recorder = recorder
        self.sink = sink
        self.plan_failed = plan_failed
        self.assembly = assembly
        self.event = event
        self.set_phase = set_phase
        self.progress = progress
        self.wall_clock = wall_clock
        self.last_snapshot: dict[int, VehicleState] = {}
        self.reference_lag_s = 0.0
        self._offsets_s = np.zeros(len(fleet))
        self._shared_clock = shared_clock
        self._youngest: deque[float] = deque(maxlen=max(1, round(settings.rate_hz)))  # ~1 s of ticks
        if not shared_clock:  # each vehicle's clock against the fleet's, for the positions' ages
            now = fleet.vehicle_time_s()
            own = [fleet.link(i).vehicle_time_s() for i in range(len(fleet))]
            self._offsets_s = np.array([0.0 if t is None else t - now for t in own])
        self._last_targets_ned: tuple[FloatArray, FloatArray, FloatArray] | None = None
        self._live_clearance_m = math.nan
        self._live_separation_m = math.nan
        self._rate = 1.0
        planned = float(np.min(controller.maneuver.separation_m))
        self.guard = SeparationGuard(recorder.separation_m, guard_margin_m(recorder.separation_m, planned),
                                     fleet.sysids, event, accuracy_m=position_accuracy_m)
        self._horizon = horizon_s()
        self.estimators = EstimatorWatch(len(fleet))

    # ------------------------------------------------------------------ the loop
    async def run(self) -> bool:
        """Run until the goal hold is over (True) or the tape ended short of the goal (False)."""
        s = self.settings
        fleet, maneuver, period = self.fleet, self.controller.maneuver, 1.0 / s.rate_hz
        with self.pacing.ticking():
            t0 = self.pacing.now()
            deadline = t0 + s.timeout_s
            state = self._initial_state()
            next_t = t0
            while True:
                await self.pacing.until(next_t)
                now = self.pacing.now()
                if now >= next_t:  # FreePacing: else the vehicles' clock stalled; tick anyway, keep streaming
                    if now - next_t > period:
                        next_t = now
                    next_t += period
                snapshot = fleet.snapshot()
                self.last_snapshot = snapshot
                xy, vel = positions(snapshot)
                commands = self._tick(state, snapshot, now, xy=xy, vel=vel)
                if now > deadline:
                    raise AbortError(f"timeout: control loop exceeded {deadline - t0:.0f} s "
                                     f"(σ = {_sigma(state):.1f} of {maneuver.length_m:.1f} m)")
                self._send(commands)
                self.pacing.done(now)
                self._record(state, snapshot=snapshot, xy=xy, commands=commands, now=now)
                state.previous_tick_s = now
                if state.phase == "assembled":
                    return True
                held = now - state.goal_since_s if state.goal_since_s is not None else -math.inf
                if held >= s.goal_hold_s:
                    return not self.plan_failed

    def _initial_state(self) -> _State:
        """The loop's state before its first tick: the planned assembly from where the vehicles hold."""
        state = _State(stale=StalePolicy(self.timing), controller=self.controller.initial_state(),
                       accelerations_m_s2=np.zeros((len(self.fleet), 2)), assembly=self.assembly)
        self.set_phase("assemble")
        return state

    def _reference_step(self, state: _State, now: float) -> float:
        """How far the progress clock moves this tick (one period at most after an overrun)."""
        if state.previous_tick_s is None:
            return 0.0
        step, lateness = reference_step(now - state.previous_tick_s, 1.0 / self.settings.rate_hz,
                                        self.settings.overrun_tolerance)
        if lateness > 0.0:
            self.recorder.note_overrun(lateness)
            self.reference_lag_s += lateness
        return step

    def _tick(self, state: _State, snapshot: dict[int, VehicleState], now: float, *,
              xy: FloatArray, vel: FloatArray) -> Commands:
        """One control decision from the snapshot; AbortError on a failsafe or a lost vehicle."""
        controller, timing = self.controller, self.timing
        self._rate = self.fleet.vehicle_clock_rate()
        step = self._reference_step(state, now)
        stamps = np.array([snapshot[i].time_s for i in sorted(snapshot)])
        ages = now - (stamps - self._offsets_s)  # NaN (no position yet) is stale: it is not a position
        if (fault := self.estimators.observe(stamps, xy, vel)) is not None:
            i, mismatch, span = fault
            raise AbortError(f"estimator fault: sysid {snapshot[i].sysid}'s reported velocities disagree "
                             f"with its own positions by {mismatch:.1f} m over {span:.1f} s")
        verdict = state.stale.update(ages.tolist(), now)
        doubted = []  # one HEARTBEAT says it left OFFBOARD (a forged one?): hold until the next decides
        for i, s in snapshot.items():
            if i not in verdict.stale and (not s.armed or s.mode is not FlightMode.OFFBOARD):
                if not self.fleet.link(i).heartbeat_repeated:
                    doubted.append(i)
                    continue
                what = "disarmed" if not s.armed else f"mode {s.mode.name}"
                raise AbortError(f"failsafe: sysid {s.sysid} left OFFBOARD ({what})")
        for i in verdict.went_stale:
            self.event(snapshot[i].sysid, "link stale: the formation holds", level="WARN")
        for i in verdict.came_back:
            self.event(snapshot[i].sysid, "link back: the formation resumes")
        if verdict.abort is not None:
            worst = verdict.abort
            silent = ages[worst]
            age = "never reported a position" if math.isnan(silent) else f"silent for {silent:.1f} s"
            raise AbortError(f"sysid {snapshot[worst].sysid} {age} (> {timing.abort_after_s:g} s stale "
                             f"window; {timing.limited_by})")
        if verdict.holding or doubted:
            if not state.holding:
                if verdict.holding:  # rest where the silent ones' held setpoints take them
                    ages_held = [float(np.nan_to_num(ages[i], nan=0.0)) for i in verdict.stale]
                    state.hold_sigma_m = self._coast_sigma(state, now - max(ages_held, default=0.0))
                else:  # a vehicle that may have left OFFBOARD follows no target: everyone stops where it is
                    state.hold_xy = xy.copy()
                self.guard.hold()
            state.holding = True
            return self._hold_commands(state)
        if state.holding and state.phase != "assemble" and state.hold_xy is None:
            self._resume_from(state, state.hold_sigma_m)  # (a doubt's hold resumes where progress paused)
        state.holding = False
        state.hold_xy = None
        state.reference_s += step
        # The control law assumes telemetry `measurement_delay_ticks` old; the real age of each report is
        # known (its stamp), so bring every report to that assumed age along its reported velocity: a
        # delayed or lossy link then looks to the law like the one its stability was checked for. (Not
        # with the last commanded accelerations too: where the reference asks more than a vehicle can
        # do, that over-predicts - measured worse at 30 % loss + 50 ms.)
        assumed = controller.control.measurement_delay_ticks / self.settings.rate_hz
        shift = np.clip(ages - assumed + self._uplink_s(ages), -assumed, timing.hold_after_s)[:, None]
        # the guard judges every vehicle where it is now: a report older than the others moved on too
        guard_rate = self.guard.rate(xy + vel * (shift + assumed), vel, self._planned(state), self._horizon,
                                     now_s=now, dt_s=step)
        rate = self.settings.progress_factor * guard_rate
        if (stuck := self.guard.stuck(now)) is not None:
            raise AbortError(stuck)
        rate_dot = (rate - state.rate) / step if step > 0.0 else 0.0
        state.rate = rate
        if state.phase == "assemble":
            assert state.assembly is not None
            state.assembly_elapsed_s += step * guard_rate
            if not state.assembly.done(state.assembly_elapsed_s):
                return state.assembly.commands(state.assembly_elapsed_s, guard_rate)
            if self.settings.assemble_only:
                state.phase = "assembled"
                return state.assembly.commands(state.assembly_elapsed_s, guard_rate)
            state.phase = "maneuver"
            self.set_phase("maneuver")
            self.recorder.start_maneuver(now)
            self.event(None, "assembled: maneuver starts")
        assert state.controller is not None and state.accelerations_m_s2 is not None
        if state.controller.last_t_s is None:  # the first maneuver tick: progress starts from here
            state.controller = dataclasses.replace(state.controller, last_t_s=state.reference_s)
        state.progress_log.append((now, state.controller.progress))
        state.controller, commands = controller.step(state.controller, state.reference_s, xy + vel * shift,
                                                     vel, state.accelerations_m_s2, rate=rate,
                                                     rate_dot_1_s=rate_dot)
        state.accelerations_m_s2 = np.array(commands.acceleration_m_s2)
        if state.phase == "maneuver" and controller.finished(state.controller):
            state.phase = "end_of_tape" if self.plan_failed else "goal"
            self.set_phase(state.phase)
            state.goal_since_s = now
            self.event(None, "end of the tape: holding" if self.plan_failed else "goal reached: holding")
        return commands

    def _planned(self, state: _State) -> FloatArray:
        """(K, N, 2) targets over the guard's horizon from the current progress, at its prediction rate."""
        advance = self._horizon * self.guard.predict_rate
        if state.phase == "assemble":
            assert state.assembly is not None
            return np.stack([state.assembly.targets_at(state.assembly_elapsed_s + h) for h in advance])
        advance = advance * self.settings.progress_factor
        maneuver = self.controller.maneuver
        assert state.controller is not None
        tau = state.controller.progress.time_s
        return maneuver.targets_at_times(tau + advance)

    def _uplink_s(self, ages: FloatArray) -> float:
        """The link's one-way delay, estimated as the youngest report's age over the last second (a
        report cannot be younger than the trip), and assumed for the way back too: setpoints land that
        much later, so the law is fed positions that much further ahead. 0 for vehicles on their own
        clocks, whose ages cannot see the trip (their clocks are fitted to arrival times)."""
        if not self._shared_clock:
            return 0.0
        self._youngest.append(float(np.nanmin(ages)))
        return float(np.clip(min(self._youngest), 0.0, _MAX_UPLINK_S))

    def _coast_sigma(self, state: _State, silent_since_s: float) -> float:
        """Where along the tape the formation holds when a vehicle goes silent. The silent vehicle's
        autopilot keeps the last setpoint it received — the one of the tick when it went silent
        (`silent_since_s`), its link is likely lost both ways — and comes to rest where its position
        loop balances the held feed-forward, p* + (v* + a*/k_v)/k_p ahead; holding the others on the
        targets of that station puts the whole formation at rest in shape around it, instead of the
        others stopping wherever they are while the silent one coasts on into them."""
        if state.controller is None:
            return 0.0
        earlier = [p for t, p in state.progress_log if t <= silent_since_s]
        step = earlier[-1] if earlier else state.controller.progress
        control = self.controller.control
        ahead = (step.sigma_dot_m_s + step.sigma_ddot_m_s2 / control.leader_kv) / control.leader_kp
        return float(min(step.sigma_m + max(ahead, 0.0), self.controller.maneuver.length_m))

    def _resume_from(self, state: _State, sigma_m: float) -> None:
        """After a hold the progress continues from the station the formation held at."""
        assert state.controller is not None
        maneuver = self.controller.maneuver
        tau = float(np.interp(sigma_m, maneuver.sigma_m, maneuver.time_s))
        state.controller = dataclasses.replace(state.controller, progress=maneuver.progress(tau, 0.0))

    def _hold_commands(self, state: _State) -> Commands:
        if state.hold_xy is not None:
            pos = state.hold_xy
        elif state.phase == "assemble":
            assert state.assembly is not None
            pos = state.assembly.targets_at(state.assembly_elapsed_s)
        else:
            pos = self.controller.maneuver.targets_at(state.hold_sigma_m)
        zeros = np.zeros_like(pos)
        state.accelerations_m_s2 = zeros
        return Commands(position_m=pos, velocity_m_s=zeros, acceleration_m_s2=zeros)

    # ------------------------------------------------------------------ out
    def _send(self, commands: Commands) -> None:
        # arrays straight to the wire: Setpoint objects are built only for the (decimated) sinks
        acc = commands.acceleration_m_s2
        norm = np.hypot(acc[:, 0], acc[:, 1])[:, None]
        acc = acc * np.minimum(1.0, self.settings.max_feedforward_m_s2 / np.maximum(norm, 1e-9))
        targets = (enu_to_ned(commands.position_m, self.settings.altitude_m),
                   planar_to_ned(commands.velocity_m_s), planar_to_ned(acc))
        self.fleet.send_targets(*targets)
        self._last_targets_ned = targets

    def _last_setpoints(self) -> dict[int, Setpoint]:
        if self._last_targets_ned is None:
            return {}
        pos, vel, acc = self._last_targets_ned
        return {sysid: Setpoint(sysid, pos[i], vel[i], acc[i]) for i, sysid in enumerate(self.fleet.sysids)}

    def _record(self, state: _State, *, snapshot: dict[int, VehicleState], xy: FloatArray,
                commands: Commands, now: float) -> None:
        signals = self.recorder.record(now, self.wall_clock(), xy, fresh=not state.holding)
        self._live_clearance_m = signals.get("clearance_closest_m", self._live_clearance_m)
        self._live_separation_m = signals.get("min_separation_m", self._live_separation_m)
        maneuver, graph = self.controller.maneuver, self.controller.graph
        sigma = _sigma(state) if state.phase != "assemble" else 0.0
        if (self.recorder.ticks - 1) % self.settings.sink_every_ticks == 0:
            shape = shape_signals(maneuver, sigma)
            leaders = list(graph.shape.leaders)
            signals.update(sigma_m=sigma, s_par=shape.s_par, s_perp=shape.s_perp, sc=shape.sc,
                           theta_rad=shape.theta_rad,
                           dpf_cmd=formation_error_m(graph, xy, commands.position_m[leaders]))
            self.sink.on_tick(now, {s.sysid: s for s in snapshot.values()}, self._last_setpoints(), signals,
                              targets_xy_m=dict(zip(self.fleet.sysids, commands.position_m, strict=True)))
        else:  # the ticks in between: their signals only, so every tick's δpf is recorded
            self.sink.on_signals(now, signals)
        if self.progress is not None:
            stale = tuple(snapshot[i].sysid for i in state.stale.since_s)
            self.progress(Progress(phase="hold" if state.holding else state.phase, vehicle_time_s=now,
                                   sigma_m=sigma, length_m=maneuver.length_m, dpf_m=signals["dpf_actual"],
                                   clearance_m=self._live_clearance_m, separation_m=self._live_separation_m,
                                   stale_sysids=stale, clock_rate=self._rate))


def reference_step(elapsed_s: float, period_s: float, tolerance: float) -> tuple[float, float]:
    """(progress step, lateness dropped) of a tick `elapsed_s` after the previous one: the elapsed time,
    or one period when the tick is more than `tolerance` periods late (an overrun, whose lateness the
    reference does not make up: the targets slow down instead of jumping ahead)."""
    if elapsed_s > period_s * (1.0 + tolerance):
        return period_s, elapsed_s - period_s
    return elapsed_s, 0.0


def _sigma(state: _State) -> float:
    return 0.0 if state.controller is None else state.controller.progress.sigma_m


def positions(snapshot: dict[int, VehicleState]) -> tuple[FloatArray, FloatArray]:
    """(N, 2) core-frame positions and velocities of a snapshot, in formation order."""
    order = sorted(snapshot)
    xy, _ = ned_to_enu(np.stack([snapshot[i].position_ned_m for i in order]))
    vel, _ = ned_to_enu(np.stack([snapshot[i].velocity_ned_m_s for i in order]))
    return xy, vel

