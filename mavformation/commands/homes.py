"""`mavformation homes MISSION`: where every vehicle of the fleet starts, as geodetic coordinates.

Slot i of the formation starts at `formation.positions[i]` centred on the mission's start, and the
mission's `vehicles.home_*` anchor ties that frame to the Earth. A field crew puts each vehicle on its
slot; a SITL fleet is launched with one home per instance, which `--format px4` (PX4_HOME_* variables)
and `--format ardupilot` (the `--home` option of the SITL binary) print ready to paste. Preflight's home
check measures each vehicle against exactly these points.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from mavformation.commands.vehicles import fleet_from_args
from mavformation.frames import enu_to_ned, ned_to_geodetic
from mavformation.mission import load_mission
from mavformation.preflight import start_slots_xy

FORMATS = ("table", "px4", "ardupilot", "json")


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("homes", help="every start slot as latitude, longitude, altitude",
                                   description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("mission", help="mission file (TOML)")
    parser.add_argument("--map", type=int, dest="map_index", help="map index of a random-map mission")
    parser.add_argument("--fleet", type=Path, metavar="FILE",
                        help="fleet file: take the system ids from it (slot order) instead of the mission's")
    parser.add_argument("--format", choices=FORMATS, default="table",
                        help="table (default); px4: PX4_HOME_LAT/LON/ALT per instance; ardupilot: the SITL "
                             "binary's --home LAT,LON,ALT,YAW per instance; json")
    parser.set_defaults(handler=run, connect=None)


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission, map_index=args.map_index)
    fleet = fleet_from_args(args)
    count = mission.formation.count
    sysids = fleet.sysids if fleet is not None else [mission.vehicles.sysid_of(i) for i in range(count)]
    slots = start_slots_xy(mission)
    homes = ned_to_geodetic(enu_to_ned(slots, 0.0), mission.vehicles.home)  # on the ground at each slot
    for line in _lines(args.format, sysids, homes, slots):
        print(line)
    return 0


def _lines(fmt: str, sysids: list[int], homes: np.ndarray, slots: np.ndarray) -> list[str]:
    rows = list(zip(range(len(sysids)), sysids, homes.tolist(), slots.tolist(), strict=True))
    if fmt == "json":
        return [json.dumps([{"slot": i, "sysid": s, "lat_deg": round(h[0], 8), "lon_deg": round(h[1], 8),
                             "alt_m": round(h[2], 3), "x_east_m": round(xy[0], 3),
                             "y_north_m": round(xy[1], 3)} for i, s, h, xy in rows], indent=2)]
    if fmt == "px4":  # `px4 -i I` is system id I + 1
        return [f"PX4_HOME_LAT={h[0]:.8f} PX4_HOME_LON={h[1]:.8f} PX4_HOME_ALT={h[2]:.2f}"
                f"  # slot {i}, sysid {s}" for i, s, h, _ in rows]
    if fmt == "ardupilot":
        return [f"--home {h[0]:.8f},{h[1]:.8f},{h[2]:.2f},0 --sysid {s}  # slot {i}" for i, s, h, _ in rows]
    head = ["| slot | sysid | latitude | longitude | altitude m | x east m | y north m |",
            "|---|---|---|---|---|---|---|"]
    return head + [f"| {i} | {s} | {h[0]:.8f} | {h[1]:.8f} | {h[2]:.2f} | {xy[0]:.2f} | {xy[1]:.2f} |"
                   for i, s, h, xy in rows]
