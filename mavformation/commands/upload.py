"""`mavformation upload MISSION --connect ENDPOINTS | --fleet FILE`: give every vehicle its waypoint
plan — mission, geofence and rally point, exactly as `mavformation export` writes them — over the MAVLink
mission protocol, and check each by downloading it again. For SITL and hardware alike; nothing is armed or
flown. Exit 0 when every vehicle stores what was sent, 2 for bad input or a vehicle that refused.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
from pathlib import Path
from typing import Any

from mavformation.bridge import Fleet
from mavformation.commands.vehicles import connect_of
from mavformation.errors import MavformationError
from mavformation.fleetfile import load_fleet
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
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--connect", metavar="ENDPOINTS",
                       help="a template such as 'udpin://0.0.0.0:{14540+i}' or a comma-separated list")
    where.add_argument("--fleet", type=Path, metavar="FILE",
                       help="fleet file (TOML: sysid -> endpoint, flavour, start slot), as fly and "
                            "preflight take")
    parser.add_argument("--flavour", choices=("auto", "px4", "ardupilot"), default="auto",
                        help="autopilot flavour (auto: from HEARTBEAT; a fleet file's own otherwise)")


def vehicles_of(args: argparse.Namespace) -> tuple[str, list[int] | None, str]:
    """(endpoints, the fleet file's sysids by slot or None, flavour) from --connect or --fleet."""
    if args.fleet is None:
        return args.connect, None, args.flavour
    fleet = load_fleet(args.fleet)
    flavour = fleet.flavour if args.flavour == "auto" else args.flavour
    return connect_of(fleet, None) or "", fleet.sysids, flavour


async def upload(endpoints: str, plans: tuple[VehiclePlan, ...], flavour: str) -> list[UploadReport]:
    fleet = await Fleet.open(endpoints, [p.sysid for p in plans], flavour=flavour,
                             discovery_timeout_s=DISCOVERY_S)
    async with fleet:
        await fleet.wait_healthy(DISCOVERY_S)
        return await upload_fleet(fleet, plans)


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission, map_index=args.map_index)
    plans = mission_plans(mission)
    endpoints, sysids, flavour = vehicles_of(args)
    if sysids is not None:  # slot i's plan to the vehicle the fleet file puts in slot i
        if len(sysids) != len(plans):
            raise MavformationError(f"--fleet {args.fleet}: {len(sysids)} vehicles for a "
                                    f"{len(plans)}-vehicle mission")
        plans = tuple(dataclasses.replace(plan, sysid=sysid)
                      for plan, sysid in zip(plans, sysids, strict=True))
    for report in asyncio.run(upload(endpoints, plans, flavour)):
        counts = ", ".join(f"{report.counts[k]} {k.name.lower()}" for k in PlanType)
        print(f"sysid {report.sysid}: {counts} items uploaded and verified in {report.elapsed_s:.2f} s")
    return 0
