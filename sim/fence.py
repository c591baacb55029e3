"""The uploaded geofence, enforced: a vehicle in the air outside every inclusion zone or inside an
exclusion zone triggers the flavour's fence action once, until it is back inside.

Zones come from the stored FENCE plan (polygon vertex items counted by param1, circles with the radius
in param1), projected to local north/east once per upload. Actions (`Tuning.fence_action`, a role):
PX4 GF_ACTION 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land; ArduPilot FENCE_ACTION 0 report
only, 1 RTL, 2 land, 3 / 5 SmartRTL (here RTL), 4 brake (here hold), only with FENCE_ENABLE = 1. The
check runs at `CHECK_HZ` of sim time, the rate of a navigator loop, not at every physics step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .arming import disarm
from .geo import GeoOrigin
from .mission import FENCE, Item
from .modes import switch_to
from .vehicle import VehicleState
from .wire import mavlink

M = mavlink
FloatArray = npt.NDArray[np.float64]
CHECK_HZ = 20.0


@dataclass(frozen=True, slots=True)
class Zones:
    """Fence zones in local metres (north, east)."""

    include_polygons: tuple[FloatArray, ...]
    exclude_polygons: tuple[FloatArray, ...]
    include_circles: tuple[tuple[float, float, float], ...]  # north, east, radius
    exclude_circles: tuple[tuple[float, float, float], ...]

    @property
    def empty(self) -> bool:
        return not (self.include_polygons or self.exclude_polygons or self.include_circles
                    or self.exclude_circles)

    def breach(self, north: float, east: float) -> str | None:
        """Why (north, east) is outside the fence, or None."""
        for k, (n, e, r) in enumerate(self.exclude_circles):
            if (north - n) ** 2 + (east - e) ** 2 < r * r:
                return f"inside exclusion circle {k}"
        for k, ring in enumerate(self.exclude_polygons):
            if _inside(ring, north, east):
                return f"inside exclusion polygon {k}"
        inclusions = [_inside(ring, north, east) for ring in self.include_polygons]
        inclusions += [(north - n) ** 2 + (east - e) ** 2 <= r * r for n, e, r in self.include_circles]
        if inclusions and not any(inclusions):
            return "outside the inclusion zone"
        return None


def _inside(ring: FloatArray, north: float, east: float) -> bool:
    """Even-odd ray test (the vertices' order does not matter)."""
    a, b = ring, np.roll(ring, -1, axis=0)
    crosses = (a[:, 1] > east) != (b[:, 1] > east)
    with np.errstate(divide="ignore", invalid="ignore"):
        at = a[:, 0] + (east - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return bool(np.count_nonzero(crosses & (north < at)) % 2)


def zones_of(items: list[Item], origin: GeoOrigin) -> Zones:
    """The zones of a FENCE plan (items it cannot read — a short polygon — are left out)."""
    inc_p: list[FloatArray] = []
    exc_p: list[FloatArray] = []
    inc_c: list[tuple[float, float, float]] = []
    exc_c: list[tuple[float, float, float]] = []
    k = 0
    while k < len(items):
        item = items[k]
        if item.command in (M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION):
            n, e = origin.to_local(np.array(item.x / 1e7), np.array(item.y / 1e7))
            circle = (float(n), float(e), float(item.params[0]))
            (inc_c if item.command == M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION else exc_c).append(circle)
            k += 1
            continue
        count = max(int(item.params[0]), 1)
        ring_items = items[k:k + count]
        polygon = item.command in (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                                   M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
        if polygon and count >= 3 and len(ring_items) == count:
            lat = np.array([i.x / 1e7 for i in ring_items])
            lon = np.array([i.y / 1e7 for i in ring_items])
            n, e = origin.to_local(lat, lon)
            ring = np.stack([n, e], axis=1)
            (inc_p if item.command == M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION else exc_p).append(ring)
        k += count
    return Zones(tuple(inc_p), tuple(exc_p), tuple(inc_c), tuple(exc_c))


class FenceMonitor:
    """One vehicle's fence state: the zones of its current FENCE plan and whether it is in breach."""

    def __init__(self) -> None:
        self._items: list[Item] | None = None
        self._zones = Zones((), (), (), ())
        self._next_s = 0.0
        self.in_breach = False

    def check(self, v: VehicleState, now_s: float) -> None:
        if now_s < self._next_s:
            return
        self._next_s = now_s + 1.0 / CHECK_HZ
        stored = v.missions.plans[FENCE]
        if stored is not self._items:  # a new upload or clear replaces the list
            self._items, self._zones, self.in_breach = stored, zones_of(stored, v.origin), False
        if self._zones.empty or not (v.armed and v.in_air()):
            self.in_breach = False
            return
        pos = v.fleet.position_ned_m[v.index]
        reason = self._zones.breach(float(pos[0]), float(pos[1]))
        if reason is None:
            self.in_breach = False
            return
        if self.in_breach:
            return
        self.in_breach = True
        action = v.tuning.fence_action
        if action is None:
            return  # fence disabled (ArduPilot FENCE_ENABLE 0, PX4 GF_ACTION 0)
        v.counters["fence_breach"] += 1
        v.statustext(M.MAV_SEVERITY_CRITICAL, f"Geofence breached: {reason}")
        if action == "terminate":
            disarm(v, True)
        elif action != "warning":
            switch_to(v, v.role(action), now_s)
