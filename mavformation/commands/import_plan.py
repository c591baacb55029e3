"""`mavformation import PLAN.plan --out MISSION.toml [--formation FILE]`: a QGroundControl plan as a
mission file. The geofence's exclusion polygons and circles become the obstacles, its inclusion polygon
the workspace, the first and last waypoints start and goal (the formation's own start and goal for a
plan `mavformation export` wrote). The formation is the `[formation]` table of FILE (a mission file or
one holding only that table; default: the shipped seven-vehicle shape). The written file is read back
with the mission reader, so what it writes is a mission `plan` and `fly` accept.
"""

from __future__ import annotations

import argparse
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from mavformation.errors import GeometryError, MavformationError, MissionError
from mavformation.mission import load_mission
from mavformation.waypoints.import_plan import mission_data, toml_text
from mavformation.waypoints.qgc_plan import read_plan


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("import", help="turn a QGroundControl .plan into a mission file",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("plan", type=Path, help="QGroundControl plan (.plan JSON)")
    parser.add_argument("--out", type=Path, required=True, help="mission file to write (TOML)")
    parser.add_argument("--formation", type=Path, metavar="FILE",
                        help="TOML file with the [formation] table (default: the seven-vehicle shape)")
    parser.set_defaults(handler=run)


def formation_table(path: Path | None) -> dict[str, Any]:
    try:
        if path is None:
            text = resources.files("mavformation.waypoints").joinpath("seven_vehicles.toml").read_text()
            source = "the default formation"
        else:
            text, source = path.read_text(encoding="utf-8"), str(path)
        data = tomllib.loads(text)
    except OSError as exc:
        raise MissionError(str(path), "", f"cannot read the file ({exc.strerror})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(str(path), "", f"not valid TOML: {exc}") from exc
    table = data.get("formation")
    if not isinstance(table, dict):
        raise MissionError(source, "formation", "no [formation] table")
    return table


def run(args: argparse.Namespace) -> int:
    if not args.out.parent.is_dir():
        raise MavformationError(f"--out {args.out}: the folder {args.out.parent} does not exist")
    plan, extras = read_plan(args.plan)
    formation = formation_table(args.formation)
    try:
        data = mission_data(plan, extras, formation, args.out.stem, str(args.plan))
    except (GeometryError, ValueError) as exc:
        raise MavformationError(str(exc)) from exc
    args.out.write_text(toml_text(data), encoding="utf-8")
    mission = load_mission(args.out)  # the reader's checks (start in an obstacle, ...) name the key
    start, goal = mission.start_xy_m.round(2).tolist(), mission.goal_xy_m.round(2).tolist()
    print(f"{args.out}: {len(mission.world.obstacles)} obstacles, start {start}, goal {goal}, "
          f"{mission.formation.count} vehicles")
    return 0
