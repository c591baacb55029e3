"""QGroundControl `.plan` files (JSON) <-> `VehiclePlan`.

Layout (QGC's plan format, versions as QGC and MAVSDK's importer accept them): top level fileType
"Plan", version 1, groundStation; `mission` version 2 with cruiseSpeed, hoverSpeed, firmwareType
(MAV_AUTOPILOT), vehicleType (MAV_TYPE), plannedHomePosition [lat, lon, alt AMSL] and `items` of type
SimpleItem (command, frame, params [p1..p4, lat, lon, alt] with NaN as null, Altitude, AltitudeMode,
AMSLAltAboveTerrain, autoContinue, doJumpId); `geoFence` version 2 with `polygons` [{inclusion, polygon
[[lat, lon]...], version 1}] and `circles` [{circle {center, radius}, inclusion, version 1}];
`rallyPoints` version 2 with `points` [[lat, lon, alt]].

What the format has no field for goes into a top-level "mavformation" object that QGroundControl and
MAVSDK ignore: the vehicle's sysid, each item's nominal arrival time (the timing of the legs), the
fence margin (the vehicle radius the obstacles were grown by) and the formation's start and goal.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mavformation.errors import MissionError
from mavformation.waypoints.items import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_VERTEX_EXCLUSION,
    FENCE_POLYGON_VERTEX_INCLUSION,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    RALLY_POINT,
    VehiclePlan,
    WaypointItem,
)

FIRMWARE = {"px4": 12, "ardupilot": 3}  # MAV_AUTOPILOT
MAV_TYPE_QUADROTOR = 2
ALTITUDE_MODE_RELATIVE = 1  # QGC: altitudes relative to the launch point
_RELATIVE_FRAMES = (FRAME_GLOBAL_RELATIVE_ALT, 6)


@dataclass(frozen=True, slots=True)
class PlanExtras:
    """The "mavformation" block: what a plan we exported says beyond QGC's own fields."""

    fence_margin_m: float | None = None
    start_lat_lon: tuple[float, float] | None = None
    goal_lat_lon: tuple[float, float] | None = None


def _json_float(value: float) -> float | None:
    return None if math.isnan(value) else value


def _simple_item(item: WaypointItem, jump_id: int) -> dict[str, Any]:
    relative = item.frame in _RELATIVE_FRAMES
    return {
        "AMSLAltAboveTerrain": None,
        "Altitude": item.alt_m,
        "AltitudeMode": ALTITUDE_MODE_RELATIVE if relative else 2,  # 2: AMSL
        "autoContinue": item.autocontinue,
        "command": item.command,
        "doJumpId": jump_id,
        "frame": item.frame,
        "params": [*(_json_float(p) for p in item.params), item.lat_deg, item.lon_deg, item.alt_m],
        "type": "SimpleItem",
    }


def _fence_json(fence: Sequence[WaypointItem]) -> dict[str, Any]:
    polygons: list[dict[str, Any]] = []
    circles: list[dict[str, Any]] = []
    k = 0
    while k < len(fence):
        item = fence[k]
        if item.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
            circles.append({"circle": {"center": [item.lat_deg, item.lon_deg], "radius": item.params[0]},
                            "inclusion": item.command == FENCE_CIRCLE_INCLUSION, "version": 1})
            k += 1
            continue
        count = int(item.params[0])
        polygons.append({"inclusion": item.command == FENCE_POLYGON_VERTEX_INCLUSION,
                         "polygon": [[i.lat_deg, i.lon_deg] for i in fence[k:k + count]], "version": 1})
        k += count
    return {"circles": circles, "polygons": polygons, "version": 2}


def plan_json(plan: VehiclePlan, firmware: str, extras: PlanExtras) -> dict[str, Any]:
    """The `.plan` document of one vehicle (firmware: "px4" or "ardupilot")."""
    meta: dict[str, Any] = {"sysid": plan.sysid, "arrival_s": [_json_float(t) for t in plan.arrival_s]}
    if extras.fence_margin_m is not None:
        meta["fence_margin_m"] = extras.fence_margin_m
    if extras.start_lat_lon is not None and extras.goal_lat_lon is not None:
        meta["formation_start"] = list(extras.start_lat_lon)
        meta["formation_goal"] = list(extras.goal_lat_lon)
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "mavformation",
        "mission": {
            "version": 2,
            "cruiseSpeed": plan.cruise_speed_m_s,
            "hoverSpeed": plan.cruise_speed_m_s,
            "firmwareType": FIRMWARE[firmware],
            "vehicleType": MAV_TYPE_QUADROTOR,
            "globalPlanAltitudeMode": ALTITUDE_MODE_RELATIVE,
            "plannedHomePosition": list(plan.home),
            "items": [_simple_item(item, k + 1) for k, item in enumerate(plan.mission)],
        },
        "geoFence": _fence_json(plan.fence),
        "rallyPoints": {"points": [[r.lat_deg, r.lon_deg, r.alt_m] for r in plan.rally], "version": 2},
        "mavformation": meta,
    }


def write_plan(path: Path, plan: VehiclePlan, firmware: str, extras: PlanExtras) -> None:
    path.write_text(json.dumps(plan_json(plan, firmware, extras), indent=2) + "\n", encoding="utf-8")


# ---------------------------------------------------------------------------------------------- reading
class _Doc:
    """Typed access to the JSON with errors naming the file and the key path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, problem: str, value: object = None) -> MissionError:
        return MissionError(self.source, path, problem, value)

    def table(self, parent: Mapping[str, Any], key: str, path: str) -> Mapping[str, Any]:
        value = parent.get(key)
        if not isinstance(value, Mapping):
            raise self.fail(path, "missing or not an object", value)
        return value

    def array(self, value: object, path: str) -> list[Any]:
        if not isinstance(value, list):
            raise self.fail(path, "missing or not an array", value)
        return value

    def number(self, value: object, path: str, *, nullable: bool = False) -> float:
        if value is None and nullable:
            return math.nan
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.fail(path, "must be a finite number", value)
        return float(value)

    def numbers(self, value: object, path: str, length: int) -> list[float]:
        items = self.array(value, path)
        if len(items) != length:
            raise self.fail(path, f"must have {length} numbers", value)
        return [self.number(v, f"{path}[{k}]") for k, v in enumerate(items)]

    def version(self, table: Mapping[str, Any], path: str, wanted: int) -> None:
        if table.get("version") != wanted:
            raise self.fail(f"{path}.version", f"unsupported (this reader knows version {wanted})",
                            table.get("version"))


def _read_item(doc: _Doc, raw: object, path: str) -> WaypointItem:
    if not isinstance(raw, Mapping):
        raise doc.fail(path, "must be an object", raw)
    if raw.get("type") != "SimpleItem":
        raise doc.fail(f"{path}.type", "only SimpleItem is supported", raw.get("type"))
    params = doc.array(raw.get("params"), f"{path}.params")
    if len(params) != 7:
        raise doc.fail(f"{path}.params", "must have 7 entries", params)
    p = [doc.number(v, f"{path}.params[{k}]", nullable=True) for k, v in enumerate(params)]
    lat, lon, alt = (0.0 if math.isnan(v) else v for v in p[4:])
    auto = raw.get("autoContinue", True)
    if not isinstance(auto, bool):
        raise doc.fail(f"{path}.autoContinue", "must be true or false", auto)
    return WaypointItem(int(doc.number(raw.get("command"), f"{path}.command")),
                        int(doc.number(raw.get("frame"), f"{path}.frame")),
                        (p[0], p[1], p[2], p[3]), lat, lon, alt, auto)


def _read_fence(doc: _Doc, fence: Mapping[str, Any]) -> list[WaypointItem]:
    items: list[WaypointItem] = []
    for k, raw in enumerate(doc.array(fence.get("polygons", []), "geoFence.polygons")):
        path = f"geoFence.polygons[{k}]"
        if not isinstance(raw, Mapping):
            raise doc.fail(path, "must be an object", raw)
        ring = [doc.numbers(v, f"{path}.polygon[{j}]", 2)
                for j, v in enumerate(doc.array(raw.get("polygon"), f"{path}.polygon"))]
        if len(ring) < 3:
            raise doc.fail(f"{path}.polygon", "needs at least 3 vertices", len(ring))
        inclusion = raw.get("inclusion", True)
        command = FENCE_POLYGON_VERTEX_INCLUSION if inclusion else FENCE_POLYGON_VERTEX_EXCLUSION
        items += [WaypointItem(command, FRAME_GLOBAL, (float(len(ring)), 0.0, 0.0, 0.0), lat, lon, 0.0,
                               autocontinue=False) for lat, lon in ring]
    for k, raw in enumerate(doc.array(fence.get("circles", []), "geoFence.circles")):
        path = f"geoFence.circles[{k}]"
        circle = doc.table(raw if isinstance(raw, Mapping) else {}, "circle", f"{path}.circle")
        lat, lon = doc.numbers(circle.get("center"), f"{path}.circle.center", 2)
        radius = doc.number(circle.get("radius"), f"{path}.circle.radius")
        command = FENCE_CIRCLE_INCLUSION if raw.get("inclusion", False) else FENCE_CIRCLE_EXCLUSION
        items.append(WaypointItem(command, FRAME_GLOBAL, (radius, 0.0, 0.0, 0.0), lat, lon, 0.0,
                                  autocontinue=False))
    return items


def _lat_lon(doc: _Doc, value: object, path: str) -> tuple[float, float] | None:
    if value is None:
        return None
    lat, lon = doc.numbers(value, path, 2)
    return lat, lon


def read_plan(path: Path) -> tuple[VehiclePlan, PlanExtras]:
    """A `.plan` file as a VehiclePlan (sysid 1 unless our own block names it) and its extras;
    MissionError naming the file and key for anything else."""
    doc = _Doc(str(path))
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise doc.fail("", f"cannot read the file ({exc.strerror})") from exc
    except json.JSONDecodeError as exc:
        raise doc.fail("", f"not valid JSON: {exc}") from exc
    if not isinstance(data, Mapping) or data.get("fileType") != "Plan":
        shown = data.get("fileType") if isinstance(data, Mapping) else data
        raise doc.fail("fileType", 'must be "Plan"', shown)
    doc.version(data, "", 1)
    mission = doc.table(data, "mission", "mission")
    doc.version(mission, "mission", 2)
    home_raw = doc.numbers(mission.get("plannedHomePosition"), "mission.plannedHomePosition", 3)
    items = tuple(_read_item(doc, raw, f"mission.items[{k}]")
                  for k, raw in enumerate(doc.array(mission.get("items"), "mission.items")))
    fence_table = data.get("geoFence", {"version": 2})
    if not isinstance(fence_table, Mapping):
        raise doc.fail("geoFence", "must be an object", fence_table)
    doc.version(fence_table, "geoFence", 2)
    rally_table = data.get("rallyPoints", {"version": 2})
    if not isinstance(rally_table, Mapping):
        raise doc.fail("rallyPoints", "must be an object", rally_table)
    doc.version(rally_table, "rallyPoints", 2)
    points = [doc.numbers(raw, f"rallyPoints.points[{k}]", 3)
              for k, raw in enumerate(doc.array(rally_table.get("points", []), "rallyPoints.points"))]
    rally = tuple(WaypointItem(RALLY_POINT, FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.0, 0.0, 0.0), lat, lon, alt,
                               autocontinue=False) for lat, lon, alt in points)
    meta = data.get("mavformation", {})
    meta = meta if isinstance(meta, Mapping) else {}
    arrival = tuple(doc.number(t, f"mavformation.arrival_s[{k}]", nullable=True)
                    for k, t in enumerate(meta.get("arrival_s", [])))
    cruise = mission.get("cruiseSpeed", 0.0)
    plan = VehiclePlan(sysid=int(meta.get("sysid", 1)), home=(home_raw[0], home_raw[1], home_raw[2]),
                       cruise_speed_m_s=doc.number(cruise, "mission.cruiseSpeed"), mission=items,
                       fence=tuple(_read_fence(doc, fence_table)), rally=rally, arrival_s=arrival)
    margin = meta.get("fence_margin_m")
    extras = PlanExtras(None if margin is None else doc.number(margin, "mavformation.fence_margin_m"),
                        _lat_lon(doc, meta.get("formation_start"), "mavformation.formation_start"),
                        _lat_lon(doc, meta.get("formation_goal"), "mavformation.formation_goal"))
    return plan, extras
