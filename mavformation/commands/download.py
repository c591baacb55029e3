"""`mavformation download --connect ENDPOINTS --out DIR`: every vehicle's stored mission, geofence and
rally points as DIR/uav<sysid>.plan (QGroundControl JSON), e.g. to check what a fleet will fly."""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path
from typing import Any

from mavformation.bridge import Fleet
from mavformation.commands.upload import DISCOVERY_S, add_connect_arguments, vehicles_of
from mavformation.config import VehiclesConfig
from mavformation.errors import MavformationError
from mavformation.runtime.waypoint_transfer import download_fleet
from mavformation.waypoints.items import VehiclePlan
from mavformation.waypoints.qgc_plan import PlanExtras, write_plan


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("download", help="download every vehicle's mission, fence and rally",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_connect_arguments(parser)
    parser.add_argument("--sysids", type=_sysids, default=None, metavar="LIST",
                        help="comma-separated system ids (default: 1..N, one per endpoint; needed with one "
                             "shared endpoint)")
    parser.add_argument("--count", type=int, default=None,
                        help="number of vehicles of a template (default: one per listed endpoint)")
    parser.add_argument("--out", type=Path, required=True, help="folder to write into (created)")
    parser.set_defaults(handler=run)


def _sysids(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if any(not 1 <= v <= 254 for v in values):
        raise argparse.ArgumentTypeError(f"system ids are 1..254, got {text!r}")
    return values


async def download(endpoints: str, sysids: list[int], flavour: str) -> list[VehiclePlan]:
    fleet = await Fleet.open(endpoints, sysids, flavour=flavour, discovery_timeout_s=DISCOVERY_S)
    async with fleet:
        await fleet.wait_healthy(DISCOVERY_S)
        d = VehiclesConfig()
        return await download_fleet(fleet, (d.home_lat_deg, d.home_lon_deg, d.home_alt_m))


def run(args: argparse.Namespace) -> int:
    if args.out.exists() and not args.out.is_dir():
        raise MavformationError(f"--out {args.out}: exists and is not a folder")
    endpoints, fleet_sysids, flavour = vehicles_of(args)
    count = args.count if args.count is not None else \
        (len(args.sysids) if args.sysids else len(endpoints.split(",")))
    sysids = args.sysids or fleet_sysids or list(range(1, count + 1))
    plans = asyncio.run(download(endpoints, sysids, flavour))
    args.out.mkdir(parents=True, exist_ok=True)
    for plan in plans:
        path = args.out / f"uav{plan.sysid}.plan"
        firmware = "px4"  # the plan's firmwareType only steers QGC's editor
        write_plan(path, plan, firmware, PlanExtras())
        print(f"{path}: {len(plan.mission)} mission, {len(plan.fence)} fence, {len(plan.rally)} rally items")
    return 0
