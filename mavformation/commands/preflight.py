"""`mavformation preflight MISSION`: go / no-go of every vehicle for this mission, nothing armed.

Against the built-in simulator by default (a rehearsal, spawned from the mission as `fly` spawns it),
or external vehicles with `--connect` / `--fleet`. Per sysid: heartbeat type and autopilot, firmware,
sysid, disarmed, GPS, estimator, battery, home against its start slot, the lost-link failsafe window
fly would fit under it and its action, geofence, speed limit, TIMESYNC round trip, loss from sequence
gaps, signing. A table on stdout, `--json FILE`; exit 0 = go, 1 = no-go, 2 = bad input.
"""

from __future__ import annotations

import argparse
import asyncio
import tempfile
from pathlib import Path
from typing import Any, Literal

from mavformation.bridge import LinkOptions
from mavformation.bridge.signing import SigningKey
from mavformation.commands.vehicles import add_vehicle_arguments, connect_of, fleet_from_args
from mavformation.errors import MavformationError
from mavformation.mission import load_mission
from mavformation.preflight import PreflightReport, PreflightSettings, expectations, preflight
from mavformation.runtime.failsafe import simulator_offboard_loss_timeout_s
from mavformation.runtime.flight import STALE_ABORT_S
from mavformation.runtime.simproc import SimOptions, SimProcess


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("preflight", help="go / no-go checks of every vehicle, nothing armed",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("mission", type=Path, help="mission file (TOML)")
    parser.add_argument("--connect", metavar="ENDPOINTS",
                        help="external vehicles, as for fly (default: start the built-in simulator)")
    parser.add_argument("--flavour", choices=("auto", "px4", "ardupilot"), default="auto",
                        help="the autopilot the vehicles must run (auto: whatever HEARTBEAT says)")
    parser.add_argument("--sim-flavour", choices=("px4", "ardupilot"), default=None,
                        help="flavour of the built-in simulator (default: --flavour, or px4)")
    parser.add_argument("--map", type=int, dest="map_index", help="map index of a random-map mission")
    parser.add_argument("--speedup", type=float, default=1.0, help="built-in sim speed-up K (default 1)")
    parser.add_argument("--loss", type=float, default=0.0, help="built-in sim: datagram loss each way (0..1)")
    parser.add_argument("--delay-ms", type=float, default=0.0, help="built-in sim: one-way delay (sim ms)")
    parser.add_argument("--offboard-loss-timeout", type=float, metavar="S",
                        help="the PX4 COM_OF_LOSS_T fly will be given (default: what fly sets on the built-in"
                             " sim, the vehicle's own value on external vehicles)")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the report as JSON")
    parser.add_argument("--signing-key", type=Path, metavar="FILE",
                        help="MAVLink 2 signing with this fleet key (the built-in sim signs with it too)")
    add_vehicle_arguments(parser)
    parser.set_defaults(handler=run)


async def _check(args: argparse.Namespace) -> PreflightReport:
    mission = load_mission(args.mission, map_index=args.map_index, settings=args.settings)
    count = mission.formation.count
    fleet = fleet_from_args(args)
    sysids = [mission.vehicles.sysid_of(i) for i in range(count)]
    if fleet is not None:
        fleet.require_count(count)
        sysids = fleet.sysids
    connect = connect_of(fleet, args.connect)
    wanted = args.sim_flavour or args.flavour
    sim_flavour: Literal["px4", "ardupilot"] = "ardupilot" if wanted == "ardupilot" else "px4"
    flavour = (fleet.flavour if fleet is not None else args.flavour) if connect is not None else sim_flavour
    flavours = fleet.flavours if fleet is not None else [flavour] * count
    offboard = args.offboard_loss_timeout
    if offboard is None and connect is None:
        offboard = simulator_offboard_loss_timeout_s(STALE_ABORT_S)
    try:
        settings = PreflightSettings(home_tolerance_m=args.home_tolerance, offboard_loss_timeout_s=offboard)
        expect = expectations(mission, sysids, flavours, settings)
        sim_options = SimOptions(speedup=args.speedup, flavour=sim_flavour, loss=args.loss,
                                 delay_ms=args.delay_ms, radio=args.sim_radio, params=tuple(args.sim_param),
                                 signing_key=args.signing_key)
    except ValueError as exc:
        raise MavformationError(f"preflight: {exc}") from exc
    key = SigningKey.from_file(args.signing_key) if args.signing_key else None  # KeyFileError: exit 2
    link = LinkOptions(signing=key)
    try:
        if connect is not None:
            return await preflight(connect, expect, flavour=flavour, options=link)
        with tempfile.TemporaryDirectory(prefix="mavformation-preflight-") as scratch:  # the sim's stderr
            log_path = Path(scratch) / "sim.log"
            async with await SimProcess.start(args.mission, count, sim_options, log_path=log_path,
                                              period_s=1.0 / mission.control.rate_hz) as sim:
                return await preflight(sim.endpoints, expect, flavour=sim_flavour, options=link)
    finally:
        if key is not None:
            key.save()  # the next run's timestamps start after these


def run(args: argparse.Namespace) -> int:
    report = asyncio.run(_check(args))
    print(report.table())
    if args.json is not None:
        report.write_json(args.json)
    return 0 if report.go else 1
