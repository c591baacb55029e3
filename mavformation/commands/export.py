"""`mavformation export MISSION --format plan|wpl --out DIR`: the planned formation as one waypoint plan
per vehicle, for QGroundControl, MAVSDK, Mission Planner or MAVProxy.

`plan`: DIR/uav<sysid>.plan (QGroundControl JSON: mission, geofence, rally point, planned home, cruise
speed, each item's nominal arrival time). `wpl`: DIR/uav<sysid>.waypoints (`QGC WPL 110`, home as line 0)
with the fence and the rally point in DIR/uav<sysid>.fence.waypoints / .rally.waypoints and the arrival
times in DIR/timing.json (WPL has no field for them). Each vehicle's waypoints are its own planned track,
cut so that flying every leg at its DO_CHANGE_SPEED arrives where and when the formation expects it.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from mavformation.errors import MavformationError
from mavformation.mission import load_mission
from mavformation.runtime.waypoint_plans import mission_plans, plan_extras
from mavformation.waypoints.items import NAV_WAYPOINT, PlanType
from mavformation.waypoints.qgc_plan import FIRMWARE, write_plan
from mavformation.waypoints.wpl import write_wpl


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("export", help="write every vehicle's waypoint plan (.plan or WPL)",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("mission", type=Path, help="mission file (TOML)")
    parser.add_argument("--format", choices=("plan", "wpl"), default="plan", dest="file_format",
                        help="QGroundControl .plan JSON (default) or QGC WPL 110 text")
    parser.add_argument("--out", type=Path, required=True, help="folder to write into (created)")
    parser.add_argument("--firmware", choices=tuple(FIRMWARE), default="px4",
                        help=".plan firmwareType (default px4)")
    parser.add_argument("--map", type=int, dest="map_index", help="map index of a random-map mission")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    if args.out.exists() and not args.out.is_dir():
        raise MavformationError(f"--out {args.out}: exists and is not a folder")
    mission = load_mission(args.mission, map_index=args.map_index)
    plans = mission_plans(mission)
    args.out.mkdir(parents=True, exist_ok=True)
    extras = plan_extras(mission)
    timing: dict[str, list[float | None]] = {}
    for plan in plans:
        stem = args.out / f"uav{plan.sysid}"
        if args.file_format == "plan":
            path = stem.with_suffix(".plan")
            write_plan(path, plan, args.firmware, extras)
        else:
            path = stem.with_suffix(".waypoints")
            write_wpl(path, plan.mission, plan.home)
            write_wpl(stem.with_suffix(".fence.waypoints"), plan.fence, None)
            write_wpl(stem.with_suffix(".rally.waypoints"), plan.rally, None)
            timing[f"uav{plan.sysid}"] = [None if math.isnan(t) else t for t in plan.arrival_s]
        waypoints = sum(item.command == NAV_WAYPOINT for item in plan.mission)
        finish = max((t for t in plan.arrival_s if not math.isnan(t)), default=0.0)
        print(f"{path}: {len(plan.mission)} mission items ({waypoints} waypoints, {finish:.1f} s), "
              f"{len(plan.items(PlanType.FENCE))} fence items, {len(plan.rally)} rally point")
    if timing:
        (args.out / "timing.json").write_text(json.dumps({"arrival_s": timing}, indent=1) + "\n",
                                              encoding="utf-8")
    return 0
