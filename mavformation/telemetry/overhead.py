"""How much a telemetry sink costs the control loop, in a real flight and on a synthetic one.

`TimedSink` wraps the sink a flight really uses and times every call the control loop makes
(`on_tick`, `on_event`) and the final `close`, on the wall and the thread-CPU clock; the runtime puts
`as_dict()` into summary.json and `mavformation bench flights` prints it. `measure_sink_overhead`
feeds a synthetic N-vehicle flight through any sink (`mavformation bench telemetry`). Numbers are
printed, never asserted in a test (a wall-clock threshold flakes under load).
"""

from __future__ import annotations

import math
import time
from array import array
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mavformation.state import FlightMode, LandedState, Setpoint, VehicleState
from mavformation.tape import PathTape
from mavformation.telemetry.sink import SIGNAL_NAMES, TelemetrySink


@dataclass(frozen=True, slots=True)
class Overhead:
    """Per-tick cost of `on_tick` in milliseconds, plus the final `close`."""

    ticks: int
    vehicles: int
    mean_ms: float
    median_ms: float
    p99_ms: float
    max_ms: float
    close_ms: float

    def line(self) -> str:
        return (f"{self.vehicles} vehicles x {self.ticks} ticks: mean {self.mean_ms:.3f} ms, "
                f"median {self.median_ms:.3f} ms, p99 {self.p99_ms:.3f} ms, max {self.max_ms:.3f} ms; "
                f"close {self.close_ms:.1f} ms")

    def as_dict(self) -> dict[str, float | int]:
        """For summary.json: milliseconds rounded to the microsecond."""
        return {"ticks": self.ticks, "vehicles": self.vehicles, "mean_ms": round(self.mean_ms, 3),
                "median_ms": round(self.median_ms, 3), "p99_ms": round(self.p99_ms, 3),
                "max_ms": round(self.max_ms, 3), "close_ms": round(self.close_ms, 1)}


def _overhead(tick_s: Sequence[float], vehicles: int, close_s: float) -> Overhead:
    ms = np.asarray(tick_s, dtype=np.float64) * 1e3
    if ms.size == 0:
        ms = np.zeros(1)
    return Overhead(ticks=len(tick_s), vehicles=vehicles, mean_ms=float(ms.mean()),
                    median_ms=float(np.median(ms)), p99_ms=float(np.percentile(ms, 99)),
                    max_ms=float(ms.max()), close_ms=close_s * 1e3)


class TimedSink:
    """A `TelemetrySink` that forwards to `inner` and times what the control loop pays for it.

    Two clocks per call: wall time (what the loop waits; on a loaded box it includes preemption by
    other processes) and the calling thread's CPU time (the sink's own work). Per tick it keeps two
    floats in `array`s (16 bytes: about 1 MB for an hour at 20 Hz), so the timing stays cheap and
    bounded. Events are added to the tick they happen in; the one-off scene calls (world, formation,
    plan, maneuver) happen before take-off and are not counted.
    """

    def __init__(self, inner: TelemetrySink, *, wall_clock: Callable[[], float] = time.perf_counter,
                 cpu_clock: Callable[[], float] = time.thread_time) -> None:
        self.inner = inner
        self._clocks = (wall_clock, cpu_clock)
        self._ticks = (array("d"), array("d"))
        self._pending = [0.0, 0.0]  # event time since the last tick
        self._close = [0.0, 0.0]
        self._vehicles = 0
        self._control_ticks = 0  # on_tick + on_signals calls: one per control tick

    def _timed(self, call: Callable[[], None], into: list[float]) -> None:
        wall, cpu = self._clocks
        w0, c0 = wall(), cpu()
        try:
            call()
        finally:
            into[0] += wall() - w0
            into[1] += cpu() - c0

    def on_world(self, world: Any, start_xy_m: ArrayLike, goal_xy_m: ArrayLike, *,
                 inflation_m: float = 0.0) -> None:
        self.inner.on_world(world, start_xy_m, goal_xy_m, inflation_m=inflation_m)

    def on_formation(self, sysids: Sequence[int], leader_sysids: Sequence[int],
                     edges: Sequence[tuple[int, int]]) -> None:
        self.inner.on_formation(sysids, leader_sysids, edges)

    def on_plan(self, plan: Any, tape: PathTape | None, *, pruned_xy_m: ArrayLike | None = None,
                footprint_xy_m: Sequence[ArrayLike] | None = None) -> None:
        self.inner.on_plan(plan, tape, pruned_xy_m=pruned_xy_m, footprint_xy_m=footprint_xy_m)

    def on_maneuver(self, maneuver: Any) -> None:
        self.inner.on_maneuver(maneuver)

    def on_tick(self, vehicle_time_s: float, snapshot: Mapping[int, VehicleState],
                setpoints: Mapping[int, Setpoint], signals: Mapping[str, float], *,
                targets_xy_m: Mapping[int, ArrayLike] | None = None) -> None:
        self._control_ticks += 1
        spent = self._pending
        self._pending = [0.0, 0.0]
        self._timed(lambda: self.inner.on_tick(vehicle_time_s, snapshot, setpoints, signals,
                                               targets_xy_m=targets_xy_m), spent)
        self._ticks[0].append(spent[0])
        self._ticks[1].append(spent[1])
        self._vehicles = max(self._vehicles, len(snapshot))

    def on_signals(self, vehicle_time_s: float, signals: Mapping[str, float]) -> None:
        self._control_ticks += 1
        self._timed(lambda: self.inner.on_signals(vehicle_time_s, signals), self._pending)

    def on_event(self, time_s: float, sysid: int | None, text: str, *, level: str = "INFO") -> None:
        self._timed(lambda: self.inner.on_event(time_s, sysid, text, level=level), self._pending)

    def on_frames(self, origins_ned_m: Mapping[int, ArrayLike]) -> None:
        self._timed(lambda: self.inner.on_frames(origins_ned_m), self._pending)

    def on_assembly(self, tracks_xy_m: Mapping[int, ArrayLike]) -> None:
        self._timed(lambda: self.inner.on_assembly(tracks_xy_m), self._pending)

    def timed_tap(self, tap: Callable[[int, Any, bytes], None]) -> Callable[[int, Any, bytes], None]:
        """`tap` (a sink's bridge frame tap), its time added to the sink call that follows it."""
        def timed(timestamp_us: int, direction: Any, frame: bytes) -> None:
            self._timed(lambda: tap(timestamp_us, direction, frame), self._pending)

        return timed

    def close(self) -> None:
        self._timed(self.inner.close, self._close)

    def overhead(self, clock: str = "wall") -> Overhead:
        """The per-tick cost so far (ticks = on_tick calls) and the time `close` took, on the `wall`
        or the thread's `cpu` clock."""
        k = ("wall", "cpu").index(clock)
        return _overhead(self._ticks[k], self._vehicles, self._close[k])

    def per_control_tick_ms(self, clock: str = "wall") -> float:
        """Everything the sinks cost (sink calls, the ticks in between, events, taps) divided by the
        control ticks: what the loop pays per tick, whatever the sink cadence."""
        k = ("wall", "cpu").index(clock)
        total = sum(self._ticks[k]) + self._pending[k]
        return 1e3 * total / max(self._control_ticks, 1)

    def as_dict(self) -> dict[str, Any]:
        """Both clocks, for summary.json: per sink call (`on_tick`) and per control tick."""
        return {"wall": self.overhead("wall").as_dict(), "cpu": self.overhead("cpu").as_dict(),
                "control_ticks": self._control_ticks,
                "per_control_tick_ms": {"wall": round(self.per_control_tick_ms("wall"), 4),
                                        "cpu": round(self.per_control_tick_ms("cpu"), 4)}}


def synthetic_flight(vehicles: int, ticks: int, rate_hz: float = 20.0
                     ) -> list[tuple[float, dict[int, VehicleState], dict[int, Setpoint], dict[str, float]]]:
    """A formation circling at 1.5 m/s with every signal present: the inputs of `ticks` on_tick calls."""
    out = []
    sysids = range(1, vehicles + 1)
    for k in range(ticks):
        t = k / rate_hz
        phase = 0.03 * t
        snapshot, setpoints = {}, {}
        for s in sysids:
            north = 50.0 + 40.0 * math.sin(phase) + 2.0 * math.cos(s)
            east = 50.0 + 40.0 * math.cos(phase) + 2.0 * math.sin(s)
            velocity = np.array([1.2, -0.9, 0.0])
            snapshot[s] = VehicleState(s, t, np.array([north, east, -10.0]), velocity, True,
                                       FlightMode.OFFBOARD, LandedState.IN_AIR, True, 0.02)
            setpoints[s] = Setpoint(s, np.array([north + 0.1, east, -10.0]), velocity, np.zeros(3))
        signals = {name: 0.5 + 0.1 * math.sin(t + j) for j, name in enumerate(SIGNAL_NAMES)}
        out.append((t, snapshot, setpoints, signals))
    return out


FrameTap = Callable[[int, str, bytes], None]


@dataclass(frozen=True, slots=True)
class FlightCost:
    """What a sink cost a synthetic flight: per sink call (`on_tick`, wall and CPU), per control
    tick (everything, taps included, over every control tick; CPU), and the CPU share of one core at
    the speed-up the flight was fed at."""

    call_wall: Overhead
    call_cpu: Overhead
    per_tick_cpu_ms: float
    per_tick_wall_ms: float
    control_ticks: int
    speedup: float
    rate_hz: float

    @property
    def core_share(self) -> float:
        """CPU seconds per ground second: control ticks arrive at rate_hz x speedup per ground second."""
        return self.per_tick_cpu_ms * 1e-3 * self.rate_hz * self.speedup


def measure_sink_overhead(make_sink: Callable[[], TelemetrySink], *, vehicles: int = 7, ticks: int = 1200,
                          rate_hz: float = 20.0, speedup: float = 1.0, tap: FrameTap | None = None,
                          frames: Sequence[Sequence[tuple[int, bytes]]] = ()) -> FlightCost:
    """Feed `ticks` synthetic control ticks (inputs built before timing) as the runtime does at
    `speedup`: `on_tick` every ceil(speedup) ticks, `on_signals` (δpf) on the others, and before
    each tick its received `frames[k]` ((timestamp_us, frame) pairs) through `tap`."""
    flight = synthetic_flight(vehicles, ticks, rate_hz)
    every = max(1, math.ceil(speedup))
    sink = TimedSink(make_sink())
    timed_tap = sink.timed_tap(tap) if tap is not None else None
    sysids = list(range(1, vehicles + 1))
    edges = [(a, b) for a in sysids for b in sysids if a < b and b - a <= 2]
    sink.on_formation(sysids, sysids[:3], edges)
    for k, (t, snapshot, setpoints, signals) in enumerate(flight):
        if timed_tap is not None and k < len(frames):
            for stamp, frame in frames[k]:
                timed_tap(stamp, "in", frame)
        if k % every == 0:
            targets = {s: (st.position_ned_m[1], st.position_ned_m[0]) for s, st in snapshot.items()}
            sink.on_tick(t, snapshot, setpoints, signals, targets_xy_m=targets)
        else:
            sink.on_signals(t, {"dpf_actual": signals["dpf_actual"]})
    sink.close()
    return FlightCost(call_wall=sink.overhead("wall"), call_cpu=sink.overhead("cpu"),
                      per_tick_cpu_ms=sink.per_control_tick_ms("cpu"),
                      per_tick_wall_ms=sink.per_control_tick_ms("wall"), control_ticks=ticks,
                      speedup=speedup, rate_hz=rate_hz)
