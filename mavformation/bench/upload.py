"""upload: how long giving a fleet its waypoint plans takes over the mission protocol, per link loss.

For each `--loss` (default 0 and 0.3, each direction of every link), the built-in simulator (real time,
free-running: upload time is ground time) with the mission's vehicles; every vehicle gets its mission,
geofence and rally point (`mavformation upload`'s path, each plan read back and compared), all vehicles
concurrently. Prints per row the items per vehicle and the slowest and the mean vehicle's seconds.
Never asserted in tests.
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import time
from pathlib import Path

from mavformation.bridge import Fleet
from mavformation.mission import load_mission
from mavformation.runtime.simproc import SimOptions, SimProcess
from mavformation.runtime.waypoint_plans import mission_plans
from mavformation.runtime.waypoint_transfer import upload_fleet
from mavformation.waypoints.items import PlanType, VehiclePlan

DEFAULT_MISSION = Path(__file__).resolve().parents[2] / "missions" / "u_trap.toml"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mission", type=Path, default=DEFAULT_MISSION, help="mission file (default u_trap)")
    parser.add_argument("--loss", type=float, action="append", default=None,
                        help="link loss each way (repeatable; default 0 and 0.3)")
    parser.add_argument("--flavour", choices=("px4", "ardupilot"), default="px4")


async def _row(mission_path: Path, plans: tuple[VehiclePlan, ...], loss: float, flavour: str) -> str:
    options = SimOptions(flavour="ardupilot" if flavour == "ardupilot" else "px4", loss=loss, lockstep=False)
    sim = await SimProcess.start(mission_path, len(plans), options)
    try:
        fleet = await Fleet.open(sim.endpoints, [p.sysid for p in plans], discovery_timeout_s=20.0)
        async with fleet:
            await fleet.wait_healthy(20.0)
            t0 = time.perf_counter()
            reports = await upload_fleet(fleet, plans)
            wall = time.perf_counter() - t0
    finally:
        await sim.stop()
    items = [sum(r.counts[k] for k in PlanType) for r in reports]
    return (f"{loss:5.0%}  {len(plans):8d}  {statistics.mean(items):10.0f}  {wall:9.2f}  "
            f"{statistics.mean(r.elapsed_s for r in reports):6.2f}")


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission)
    plans = mission_plans(mission)
    print(f"mission {mission.name}: mission + fence + rally to every vehicle, uploaded and read back "
          f"({args.flavour}, real time)")
    print(" loss  vehicles  items/veh  slowest s  mean s")
    for loss in args.loss or [0.0, 0.3]:
        print(asyncio.run(_row(args.mission, plans, loss, args.flavour)), flush=True)
    return 0
