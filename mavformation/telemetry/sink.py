"""The telemetry sink seam: what a flight tells its recorders, and a fan-out to several of them.

The flight runtime is the only caller. Algorithms never log; they return values that the runtime hands
to a sink (docs/architecture.md §1). A sink must never block the control loop: `on_tick` is called at the loop
rate (20 Hz) and implementations buffer and write in batches.

Frames: vehicle states and setpoints are MAVLink LOCAL_NED (as in `state.py`); world, plan, tape and
formation targets are in the planar core frame (x east, y north, metres). Times are vehicle seconds.

Signals passed to `on_tick` (all optional; unknown names are recorded under their own name):
    dpf_actual, dpf_cmd        formation error δpf with actual / commanded leader positions (m)
    s_perp, s_par, sc          lateral, longitudinal and combined (sqrt(s∥ s⊥)) scale
    theta_rad                  formation rotation θ
    sigma_m                    progress along the tape
    clearance_centroid_m       nearest-obstacle distance of the leader centroid
    clearance_closest_m        nearest-obstacle distance of the closest vehicle (disk edge excluded)
    min_separation_m           smallest distance between any two vehicles
    link_loss/<sysid>          fraction of messages lost on that vehicle's link
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mavformation.state import Setpoint, VehicleState
from mavformation.tape import PathTape

FloatArray = NDArray[np.float64]

SIGNAL_NAMES: tuple[str, ...] = (
    "dpf_actual", "dpf_cmd", "s_perp", "s_par", "sc", "theta_rad", "sigma_m",
    "clearance_centroid_m", "clearance_closest_m", "min_separation_m",
)


@runtime_checkable
class TelemetrySink(Protocol):
    """Receives a flight's values. Call order: on_world, on_formation, on_plan, on_maneuver (each at
    most once, or again after a re-plan), then on_tick / on_signals / on_event any number of times,
    then close."""

    def on_world(self, world: Any, start_xy_m: ArrayLike, goal_xy_m: ArrayLike, *,
                 inflation_m: float = 0.0) -> None:
        """The workspace: `world.bounds` (xmin, xmax, ymin, ymax) and `world.obstacles` (circles with
        `center_xy_m`/`radius_m`, polygons with `vertices_xy_m`); obstacles grown by `inflation_m`
        (the planner's ρ_infl) are drawn faintly."""

    def on_formation(self, sysids: Sequence[int], leader_sysids: Sequence[int],
                     edges: Sequence[tuple[int, int]]) -> None:
        """Who is who: vehicle sysids in formation order, which are leaders, and the graph edges as
        sysid pairs. Sets colours, labels and leader/follower styling."""

    def on_plan(self, plan: Any, tape: PathTape | None, *, pruned_xy_m: ArrayLike | None = None,
                footprint_xy_m: Sequence[ArrayLike] | None = None) -> None:
        """A planner result (`plan.path_xy_m` (K, 2) raw waypoints, `plan.trees` the two RRT trees if
        traced), the certified tape (the smoothed path), the pruned waypoints, and optionally the
        certified footprint envelope as polygons (each (M, 2))."""

    def on_maneuver(self, maneuver: Any) -> None:
        """The offline shape profile along the tape: `maneuver.sigma_m` and, if present, `s_perp`,
        `s_par`, `theta_rad` arrays of the same length (logged against arc length)."""

    def on_tick(self, vehicle_time_s: float, snapshot: Mapping[int, VehicleState],
                setpoints: Mapping[int, Setpoint], signals: Mapping[str, float], *,
                targets_xy_m: Mapping[int, ArrayLike] | None = None) -> None:
        """One control tick: the states the controller used, the setpoints it sent, the scalar signals
        (names in the module docstring) and optionally the affine formation targets p_i* (core frame)."""

    def on_signals(self, vehicle_time_s: float, signals: Mapping[str, float]) -> None:
        """A control tick the runtime did not give in full (it calls `on_tick` every few ticks at a
        high sim speed-up): only that tick's signals, so a recorder can keep every tick's values
        (every peak of the summary) at a fraction of `on_tick`'s cost."""

    def on_event(self, time_s: float, sysid: int | None, text: str, *, level: str = "INFO") -> None:
        """A discrete event (mode or arming change, failsafe, re-plan); sysid None = the whole fleet."""

    def on_frames(self, origins_ned_m: Mapping[int, ArrayLike]) -> None:
        """Each vehicle's (by sysid) LOCAL_NED zero in the mission frame, NED metres: what turns a raw
        LOCAL_POSITION_NED (a frame tap) into a mission-frame position. Snapshots are already mapped."""

    def on_assembly(self, tracks_xy_m: Mapping[int, ArrayLike]) -> None:
        """The planned assembly: per sysid its (K, 2) core-frame track, one sample per 0.1 s of plan."""

    def close(self) -> None:
        """Write everything still buffered and release files and connections. Idempotent."""


class FanoutSink:
    """Forwards every call to several sinks, in order. Closing closes all of them even if one fails."""

    def __init__(self, sinks: Iterable[TelemetrySink]) -> None:
        self.sinks: tuple[TelemetrySink, ...] = tuple(sinks)

    def on_world(self, world: Any, start_xy_m: ArrayLike, goal_xy_m: ArrayLike, *,
                 inflation_m: float = 0.0) -> None:
        for sink in self.sinks:
            sink.on_world(world, start_xy_m, goal_xy_m, inflation_m=inflation_m)

    def on_formation(self, sysids: Sequence[int], leader_sysids: Sequence[int],
                     edges: Sequence[tuple[int, int]]) -> None:
        for sink in self.sinks:
            sink.on_formation(sysids, leader_sysids, edges)

    def on_plan(self, plan: Any, tape: PathTape | None, *, pruned_xy_m: ArrayLike | None = None,
                footprint_xy_m: Sequence[ArrayLike] | None = None) -> None:
        for sink in self.sinks:
            sink.on_plan(plan, tape, pruned_xy_m=pruned_xy_m, footprint_xy_m=footprint_xy_m)

    def on_maneuver(self, maneuver: Any) -> None:
        for sink in self.sinks:
            sink.on_maneuver(maneuver)

    def on_tick(self, vehicle_time_s: float, snapshot: Mapping[int, VehicleState],
                setpoints: Mapping[int, Setpoint], signals: Mapping[str, float], *,
                targets_xy_m: Mapping[int, ArrayLike] | None = None) -> None:
        for sink in self.sinks:
            sink.on_tick(vehicle_time_s, snapshot, setpoints, signals, targets_xy_m=targets_xy_m)

    def on_signals(self, vehicle_time_s: float, signals: Mapping[str, float]) -> None:
        for sink in self.sinks:
            sink.on_signals(vehicle_time_s, signals)

    def on_event(self, time_s: float, sysid: int | None, text: str, *, level: str = "INFO") -> None:
        for sink in self.sinks:
            sink.on_event(time_s, sysid, text, level=level)

    def on_frames(self, origins_ned_m: Mapping[int, ArrayLike]) -> None:
        for sink in self.sinks:
            sink.on_frames(origins_ned_m)

    def on_assembly(self, tracks_xy_m: Mapping[int, ArrayLike]) -> None:
        for sink in self.sinks:
            sink.on_assembly(tracks_xy_m)

    def close(self) -> None:
        errors: list[Exception] = []
        for sink in self.sinks:
            try:
                sink.close()
            except Exception as exc:  # close the rest before reporting the first failure
                errors.append(exc)
        if errors:
            raise errors[0]
