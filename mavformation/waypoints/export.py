"""One waypoint plan per vehicle from a planned formation maneuver.

Vehicle i's mission is its own reference track p_i*(t) (the formation's affine map applied to its body
offset, `Maneuver.reference_at_time`, its times divided by the vehicles' progress factor) cut into
straight legs by `track.timed_waypoints`, with waypoints added where two vehicles' legs would come
closer than the plan's closest pair allows (`track.separate_chords`): take off, go to its place in the
first station's shape, then per leg a DO_CHANGE_SPEED to the leg's speed (only when it changes) and the
NAV_WAYPOINT beyond the leg's end, with an acceptance radius that turns the vehicle one velocity-loop
lag early (`track.leg_schedule`). Flown from a common start, every vehicle reaches each switch point at
the time the formation expects it there (`VehiclePlan.arrival_s`).
Geofence: `fence.fence_items` (workspace, obstacles grown by the vehicle radius); rally: the start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavformation.formation.trajectory import Maneuver
from mavformation.mission import Mission
from mavformation.waypoints.fence import Home, fence_items, to_geodetic
from mavformation.waypoints.items import (
    DO_CHANGE_SPEED,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_MISSION,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    RALLY_POINT,
    SPEED_TYPE_GROUND,
    VehiclePlan,
    WaypointItem,
)
from mavformation.waypoints.track import (
    FloatArray,
    LegSchedule,
    TimedTrack,
    leg_schedule,
    separate_chords,
    timed_waypoints,
)

ACCEPT_S = 1.15  # > 1 / the position loop's gain (PX4 MPC_XY_P 0.95, ArduPilot PSC_POSXY_P 1)
ACCEPT_MIN_M = 1.0
FINAL_ACCEPT_M = 0.3  # the start and the last waypoint are flown onto
MIN_SPEED_M_S = 0.1  # a DO_CHANGE_SPEED of 0 means "no change" to some autopilots
SPEED_STEP_M_S = 0.02  # a new DO_CHANGE_SPEED only when the leg speed changes more than this
CHORD_SLACK_M = 0.02  # the legs keep every pair within this of the plan's closest pair ...
CHORD_MARGIN_M = 0.1  # ... but need not keep more than this above d_sep
MANEUVER_START_INDEX = 2  # items 0, 1: take-off and the vehicle's place in the first station's shape


@dataclass(frozen=True, slots=True)
class ExportSettings:
    """How finely the reference tracks are cut into legs."""

    tolerance_m: float = 0.25  # largest time-aligned distance between a leg and the reference
    max_leg_s: float = 10.0
    sample_dt_s: float = 0.1
    # the time constant of the autopilot's velocity loop, which the acceptance radii lead by
    # (PX4: 1 / MPC_XY_VEL_P_ACC = 1 / 1.8 s; ArduPilot: 1 / PSC_VELXY_P = 1 / 2 s)
    velocity_lag_s: float = 0.55
    # the progress factor k of the vehicles' limits (runtime/limits.py): the maneuver is flown k times
    # as fast as planned, every time divided by k (as the offboard flight time-scales its reference)
    time_scale: float = 1.0

    def __post_init__(self) -> None:
        for name in ("tolerance_m", "max_leg_s", "sample_dt_s", "velocity_lag_s", "time_scale"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"ExportSettings.{name}: must be > 0 (got {getattr(self, name)!r})")


def home_of(mission: Mission) -> Home:
    v = mission.vehicles
    return (v.home_lat_deg, v.home_lon_deg, v.home_alt_m)


def reference_samples(maneuver: Maneuver, settings: ExportSettings) -> tuple[FloatArray, FloatArray]:
    """(T,) nominal times and (T, N, 2) every vehicle's reference position at them (core frame)."""
    times = np.append(np.arange(0.0, maneuver.duration_s, settings.sample_dt_s), maneuver.duration_s)
    return times, np.stack([maneuver.reference_at_time(float(t)).position_m for t in times])


def schedules(maneuver: Maneuver, settings: ExportSettings, separation_m: float) -> list[LegSchedule]:
    """Every vehicle's legs (`track.leg_schedule`), with waypoints added where two vehicles' legs
    would come closer than the plan's own closest pair less `CHORD_SLACK_M` (at least `separation_m`
    plus `CHORD_MARGIN_M`; `track.separate_chords`)."""
    nominal, positions = reference_samples(maneuver, settings)
    times = nominal / settings.time_scale
    keeps = [timed_waypoints(times, positions[:, i], settings.tolerance_m, settings.max_leg_s)
             for i in range(maneuver.count)]
    planned = float(np.min(maneuver.separation_m))
    keeps = separate_chords(times, positions, keeps,
                            max(min(planned - CHORD_SLACK_M, separation_m + CHORD_MARGIN_M), separation_m))
    return [leg_schedule(TimedTrack(positions[keep, i], times[keep]), accept_s=ACCEPT_S,
                         min_radius_m=ACCEPT_MIN_M, lag_s=settings.velocity_lag_s)
            for i, keep in enumerate(keeps)]


def _waypoint(lat: float, lon: float, altitude_m: float, accept_m: float) -> WaypointItem:
    return WaypointItem(NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT, (0.0, accept_m, 0.0, math.nan),
                        lat, lon, altitude_m)


def mission_items(legs: LegSchedule, altitude_m: float, home: Home
                  ) -> tuple[list[WaypointItem], list[float]]:
    """(items, nominal time the formation is at each item) for one vehicle's legs."""
    ll = to_geodetic(legs.waypoints_m, home)
    nan = math.nan
    items = [WaypointItem(NAV_TAKEOFF, FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.0, 0.0, nan),
                          float(ll[0, 0]), float(ll[0, 1]), altitude_m),
             _waypoint(float(ll[0, 0]), float(ll[0, 1]), altitude_m, FINAL_ACCEPT_M)]
    arrival = [nan, 0.0]
    current = nan
    last = len(legs.speeds_m_s)
    for k, leg_speed in enumerate(legs.speeds_m_s, start=1):
        speed = max(float(leg_speed), MIN_SPEED_M_S)
        if not abs(speed - current) <= SPEED_STEP_M_S:
            items.append(WaypointItem(DO_CHANGE_SPEED, FRAME_MISSION, (SPEED_TYPE_GROUND, speed, -1.0, 0.0),
                                      0.0, 0.0, 0.0))
            arrival.append(nan)
            current = speed
        accept = FINAL_ACCEPT_M if k == last else float(legs.accept_m[k])
        items.append(_waypoint(float(ll[k, 0]), float(ll[k, 1]), altitude_m, accept))
        arrival.append(float(legs.times_s[k]))
    return items, arrival


def vehicle_plans(mission: Mission, maneuver: Maneuver, settings: ExportSettings | None = None
                  ) -> tuple[VehiclePlan, ...]:
    """Mission, geofence and rally point of every vehicle, in formation order."""
    settings = settings or ExportSettings()
    home = home_of(mission)
    altitude = mission.vehicles.altitude_m
    fence = fence_items(mission.world, mission.formation.vehicle_radius_m, home)
    plans = []
    for i, schedule in enumerate(schedules(maneuver, settings, mission.formation.separation_m)):
        items, arrival = mission_items(schedule, altitude, home)
        start = items[1]
        rally = WaypointItem(RALLY_POINT, FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.0, 0.0, 0.0),
                             start.lat_deg, start.lon_deg, altitude, autocontinue=False)
        plans.append(VehiclePlan(sysid=mission.vehicles.sysid_of(i), home=home,
                                 cruise_speed_m_s=mission.motion.cruise_speed_m_s, mission=tuple(items),
                                 fence=fence, rally=(rally,), arrival_s=tuple(arrival)))
    return tuple(plans)
