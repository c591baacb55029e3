"""The options `fly` and `preflight` share beyond `--connect`: a fleet file, the built-in simulator's
radio port and start parameters, the home tolerance of the preflight checks, and mission settings."""

from __future__ import annotations

import argparse
from pathlib import Path

from mavformation.errors import MavformationError
from mavformation.fleetfile import FleetFile, load_fleet
from mavformation.preflight import HOME_TOLERANCE_M


def add_vehicle_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", type=Path, metavar="FILE",
                        help="fleet file (TOML: sysid -> endpoint, flavour, start slot) instead of --connect")
    parser.add_argument("--sim-radio", action="store_true",
                        help="built-in sim: the whole fleet on ONE UDP port, routed by sysid, as a telemetry "
                             "radio or mavlink-router would carry it")
    parser.add_argument("--sim-param", action="append", default=[], metavar="[I:]NAME=VALUE",
                        help="built-in sim: vehicle I (every vehicle without I) starts with this parameter "
                             "(repeatable), e.g. to rehearse a misconfigured vehicle")
    parser.add_argument("--set", action="append", default=[], dest="settings", metavar="KEY=VALUE",
                        help="replace a mission setting (repeatable, VALUE in TOML syntax), e.g. "
                             "--set formation.separation_m=1.0 --set formation.separation_margin_m=0.6")
    parser.add_argument("--home-tolerance", type=float, default=HOME_TOLERANCE_M, metavar="M",
                        help=f"preflight: largest distance of a vehicle's home from its start slot "
                             f"(default {HOME_TOLERANCE_M:g} m)")


def fleet_from_args(args: argparse.Namespace) -> FleetFile | None:
    """The fleet file named by `--fleet` (None without one); a usage error next to `--connect`."""
    if args.fleet is None:
        return None
    if args.connect is not None:
        raise MavformationError("--fleet and --connect both name the vehicles; give one")
    return load_fleet(args.fleet)


def connect_of(fleet: FleetFile | None, connect: str | None) -> str | None:
    """The endpoints to fly: the fleet file's by slot (a repeated one is shared), else `--connect`."""
    return ",".join(fleet.endpoints) if fleet is not None else connect
