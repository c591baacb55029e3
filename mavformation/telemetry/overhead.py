"""How much a telemetry sink costs the control loop: a synthetic N-vehicle flight timed per `on_tick`.

The flight bench calls `measure_sink_overhead` with the sink it really uses; `mavformation bench
telemetry` prints the numbers for the default Rerun + run-directory sinks. Numbers are printed, never
asserted (RULES.md).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mavformation.state import FlightMode, LandedState, Setpoint, VehicleState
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


def measure_sink_overhead(make_sink: Callable[[], TelemetrySink], *, vehicles: int = 7, ticks: int = 1200,
                          rate_hz: float = 20.0) -> Overhead:
    """Feed `ticks` synthetic ticks (inputs built before timing) and time each `on_tick`."""
    flight = synthetic_flight(vehicles, ticks, rate_hz)
    sink = make_sink()
    sysids = list(range(1, vehicles + 1))
    edges = [(a, b) for a in sysids for b in sysids if a < b and b - a <= 2]
    sink.on_formation(sysids, sysids[:3], edges)
    durations = np.empty(ticks)
    for k, (t, snapshot, setpoints, signals) in enumerate(flight):
        targets = {s: (st.position_ned_m[1], st.position_ned_m[0]) for s, st in snapshot.items()}
        start = time.perf_counter()
        sink.on_tick(t, snapshot, setpoints, signals, targets_xy_m=targets)
        durations[k] = time.perf_counter() - start
    start = time.perf_counter()
    sink.close()
    close_s = time.perf_counter() - start
    ms = durations * 1e3
    return Overhead(ticks=ticks, vehicles=vehicles, mean_ms=float(ms.mean()), median_ms=float(np.median(ms)),
                    p99_ms=float(np.percentile(ms, 99)), max_ms=float(ms.max()), close_ms=close_s * 1e3)
