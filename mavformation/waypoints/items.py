"""Waypoint-plan items as values: MAV_CMD numbers, frames, and one vehicle's mission, fence and rally.

Numbers are those of MAVLink common.xml (this package must not import pymavlink: only the bridge does).
Positions are geodetic (degrees, metres); altitudes are relative to home in the relative frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum


class PlanType(IntEnum):
    """MAV_MISSION_TYPE: which of a vehicle's three stored plans a transfer is about."""

    MISSION = 0
    FENCE = 1
    RALLY = 2


# MAV_CMD
NAV_WAYPOINT = 16
NAV_LOITER_TIME = 19
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_DELAY = 93
DO_CHANGE_SPEED = 178
FENCE_POLYGON_VERTEX_INCLUSION = 5001
FENCE_POLYGON_VERTEX_EXCLUSION = 5002
FENCE_CIRCLE_INCLUSION = 5003
FENCE_CIRCLE_EXCLUSION = 5004
RALLY_POINT = 5100
# MAV_FRAME
FRAME_GLOBAL = 0
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6

SPEED_TYPE_GROUND = 1.0  # DO_CHANGE_SPEED param1


@dataclass(frozen=True, slots=True)
class WaypointItem:
    """One item of a waypoint plan (MISSION_ITEM_INT semantics with the position in float degrees).

    Fence and rally items are not flown: autocontinue False, as QGroundControl and MAVSDK send them.
    """

    command: int
    frame: int
    params: tuple[float, float, float, float]
    lat_deg: float
    lon_deg: float
    alt_m: float
    autocontinue: bool = True

    def same_as(self, other: WaypointItem, *, position_tol_deg: float = 2e-7, tol: float = 1e-3) -> bool:
        """Equal up to the wire's rounding (1e-7 degrees, float32 params and altitude); NaN equals NaN."""
        if (self.command, self.frame, self.autocontinue) != (other.command, other.frame, other.autocontinue):
            return False
        pairs = [*zip(self.params, other.params, strict=True), (self.alt_m, other.alt_m)]
        close = all((math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-6, abs_tol=tol)
                    for a, b in pairs)
        return close and abs(self.lat_deg - other.lat_deg) <= position_tol_deg \
            and abs(self.lon_deg - other.lon_deg) <= position_tol_deg


@dataclass(frozen=True, slots=True)
class VehiclePlan:
    """Everything one vehicle is given: its mission, geofence and rally points, and what they mean.

    home: (lat deg, lon deg, alt m AMSL) the plan's planned home (the mission's geodetic origin).
    arrival_s: nominal time of arrival at each mission item, from the start of the mission (NaN for
        items without a position), so a reader can check the timing without re-deriving it.
    """

    sysid: int
    home: tuple[float, float, float]
    cruise_speed_m_s: float
    mission: tuple[WaypointItem, ...]
    fence: tuple[WaypointItem, ...] = ()
    rally: tuple[WaypointItem, ...] = ()
    arrival_s: tuple[float, ...] = ()

    def items(self, kind: PlanType) -> tuple[WaypointItem, ...]:
        return {PlanType.MISSION: self.mission, PlanType.FENCE: self.fence, PlanType.RALLY: self.rally}[kind]


def items_match(first: tuple[WaypointItem, ...], second: tuple[WaypointItem, ...]) -> bool:
    """Same items in the same order, up to wire rounding."""
    return len(first) == len(second) and all(a.same_as(b) for a, b in zip(first, second, strict=True))
