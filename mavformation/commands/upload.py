"""`mavformation upload MISSION --connect ENDPOINTS`: give every vehicle its waypoint plan — mission,
geofence and rally point, exactly as `mavformation export` writes them — over the MAVLink mission
protocol, and check each by downloading it again. For SITL and hardware alike; nothing is armed or
flown. Exit 0 when every vehicle stores what was sent, 2 for bad input or a vehicle that refused.
"""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path
from typing import Any

from mavformation.bridge import Fleet
from mavformation.mission import load_mission
from mavformation.runtime.waypoint_plans import mission_plans
from mavformation.runtime.waypoint_transfer import UploadReport, upload_fleet
from mavformation.waypoints.items import PlanType, VehiclePlan

DISCOVERY_S = 15.0


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("upload", help="upload every vehicle's mission, fence and rally points",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("mission", type=Path, help="mission file (TOML)")
    add_connect_arguments(parser)
    parser.add_argument("--map", type=int, dest="map_index", help="map index of a random-map mission")
    parser.set_defaults(handler=run)


def add_connect_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--connect", metavar="ENDPOINTS", required=True,
                        help="a template such as 'udpin://0.0.0.0:{14540+i}' or a comma-separated list")
    parser.add_argument("--flavour", choices=("auto", "px4", "ardupilot"), default="auto",
                        help="autopilot flavour (auto: from HEARTBEAT)")


async def upload(endpoints: str, plans: tuple[VehiclePlan, ...], flavour: str) -> list[UploadReport]:
    fleet = await Fleet.open(endpoints, [p.sysid for p in plans], flavour=flavour,
                             discovery_timeout_s=DISCOVERY_S)
    async with fleet:
        await fleet.wait_healthy(DISCOVERY_S)
        return await upload_fleet(fleet, plans)


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission, map_index=args.map_index)
    plans = mission_plans(mission)
    for report in asyncio.run(upload(args.connect, plans, args.flavour)):
        counts = ", ".join(f"{report.counts[k]} {k.name.lower()}" for k in PlanType)
        print(f"sysid {report.sysid}: {counts} items uploaded and verified in {report.elapsed_s:.2f} s")
    return 0
