"""A QGroundControl plan as a mission (the TOML data `mission.parse_mission` reads).

Geofence exclusion polygons and circles become obstacles (shrunk back by the fence margin: the vehicle
radius our exports grew them by, else the formation's), the inclusion polygon's bounding box the
workspace, the plan's planned home the geodetic origin and its first positioned item's altitude the
flight altitude. Start and goal: the formation's start and goal when the plan is one of our exports
(its "mavformation" block; a vehicle's own first and last waypoints are offset from the formation
centre by its place in the shape), else the first and last positioned mission items.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from mavformation.geometry import Circle
from mavformation.waypoints.fence import to_core, world_from_fence
from mavformation.waypoints.items import FRAME_MISSION, NAV_LAND, NAV_TAKEOFF, NAV_WAYPOINT, VehiclePlan
from mavformation.waypoints.qgc_plan import PlanExtras

_POSITIONED = (NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND)


def mission_data(plan: VehiclePlan, extras: PlanExtras, formation: Mapping[str, Any], name: str,
                 source: str) -> dict[str, Any]:
    """Mission TOML data (schema 1) for `plan`, flown by the `formation` table given."""
    margin = extras.fence_margin_m if extras.fence_margin_m is not None else \
        float(formation.get("vehicle_radius_m", 0.30))
    world = world_from_fence(plan.fence, margin, plan.home, source)
    points = [item for item in plan.mission
              if item.command in _POSITIONED and item.frame != FRAME_MISSION
              and (item.lat_deg, item.lon_deg) != (0.0, 0.0)]
    if extras.start_lat_lon is not None and extras.goal_lat_lon is not None:
        ends = np.array([extras.start_lat_lon, extras.goal_lat_lon])
    elif len(points) >= 2:
        ends = np.array([[points[0].lat_deg, points[0].lon_deg], [points[-1].lat_deg, points[-1].lon_deg]])
    else:
        raise ValueError(f"{source}: the mission needs at least two positioned items (start and goal)")
    start, goal = to_core(ends, plan.home)
    altitude = points[0].alt_m if points and math.isfinite(points[0].alt_m) and points[0].alt_m > 0 else 10.0
    obstacles: list[dict[str, Any]] = []
    for obstacle in world.obstacles:
        if isinstance(obstacle, Circle):
            obstacles.append({"kind": "circle", "center": obstacle.center_xy_m.tolist(),
                              "radius_m": obstacle.radius_m})
        else:
            obstacles.append({"kind": "polygon", "vertices": obstacle.vertices_xy_m.tolist()})
    b = world.bounds
    return {
        "schema_version": 1,
        "name": name,
        "description": f"imported from {source}",
        "start": start.tolist(),
        "goal": goal.tolist(),
        "world": {"bounds": [b.xmin, b.xmax, b.ymin, b.ymax], "obstacles": obstacles},
        "formation": dict(formation),
        "vehicles": {"altitude_m": altitude, "home_lat_deg": plan.home[0], "home_lon_deg": plan.home[1],
                     "home_alt_m": plan.home[2]},
    }


def toml_text(data: Mapping[str, Any]) -> str:
    """TOML for mission data: scalars and arrays first, then tables, then arrays of tables."""
    return "\n".join(_table(data, ())) + "\n"


def _table(data: Mapping[str, Any], path: tuple[str, ...]) -> list[str]:
    lines = [f"{key} = {_value(v)}" for key, v in data.items() if not _is_table(v) and not _is_tables(v)]
    for key, v in data.items():
        if _is_table(v):
            lines += ["", f"[{'.'.join((*path, key))}]", *_table(v, (*path, key))]
    for key, v in data.items():
        if _is_tables(v):
            for entry in v:
                lines += ["", f"[[{'.'.join((*path, key))}]]", *_table(entry, (*path, key))]
    return lines


def _is_table(value: object) -> bool:
    return isinstance(value, Mapping)


def _is_tables(value: object) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, Mapping) for v in value)


def _value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"toml_text: cannot write {type(value).__name__}")
