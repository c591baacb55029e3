"""`mavformation replay FLIGHT.tlog [--mission MISSION] [--rerun ...]`: a tlog back into Rerun.

Without a mission the recording has the vehicle tracks, setpoints (the formation targets), events,
link age/loss and minimum separation, in a view fitted to the data; with one it adds the world, the
plan re-planned from the mission (both RRT trees, the certified tape and footprint, the planned
profile: deterministic from mission + seed + settings), the formation edges, δpf, the flown
scale/rotation and the obstacle clearances. The default target is `FLIGHT.replay.rrd` next to the
tlog, with its layout in `FLIGHT.replay.rbl` (`rerun FLIGHT.replay.rrd FLIGHT.replay.rbl`).
Exit 1 with one line when the file holds nothing to replay (empty, not a tlog, no position data).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
import time
from pathlib import Path
from typing import Any

from mavformation.errors import MavformationError
from mavformation.telemetry.replay import (
    FormationContext,
    TlogContents,
    in_mission_frame,
    load_tlog,
    replay,
    replay_blueprint,
    safety_figures,
)
from mavformation.telemetry.stream import finish_file
from mavformation.telemetry.targets import (
    RerunTarget,
    add_rerun_argument,
    finish,
    open_rerun,
    parse_target,
    serve_until_interrupted,
)

log = logging.getLogger(__name__)


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("replay", help="rebuild a Rerun recording from a .tlog",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("tlog", type=Path,
                        help="the .tlog (mavformation, MAVProxy, QGroundControl, pymavlink)")
    parser.add_argument("--mission", type=Path, default=None, help="mission TOML: adds world and formation")
    parser.add_argument("--rate", type=float, default=20.0, help="sample rate of the recomputed signals [Hz]")
    add_rerun_argument(parser, "default: save FLIGHT.replay.rrd")
    parser.set_defaults(handler=run)


def context_from_mission(path: Path, *, plan: bool = True) -> FormationContext:
    """The world, start/goal and formation of a mission file, in the shape replay needs; with `plan`,
    also the plan and maneuver the flight flew (re-planned: a mission that no longer plans is
    warned about and replayed without them)."""
    from mavformation.config import nominal_reference_point, planner_inflation_m  # noqa: PLC0415
    from mavformation.formation.shape import build_shape  # noqa: PLC0415
    from mavformation.formation.stress import build_graph  # noqa: PLC0415
    from mavformation.mission import load_mission  # noqa: PLC0415

    mission = load_mission(path)
    formation, vehicles = mission.formation, mission.vehicles
    sysids = tuple(vehicles.sysid_of(i) for i in range(formation.count))
    graph = build_graph(build_shape(formation), formation.laplacian)
    context = FormationContext(
        world=mission.world, start_xy_m=mission.start_xy_m, goal_xy_m=mission.goal_xy_m,
        inflation_m=planner_inflation_m(formation), sysids=sysids,
        leader_sysids=tuple(sysids[i] for i in formation.leaders),
        edges=tuple((sysids[a], sysids[b]) for a, b in formation.edges), graph=graph,
        offsets_m=formation.positions_m - nominal_reference_point(formation),
        vehicle_radius_m=formation.vehicle_radius_m, anchor=vehicles.home)
    if not plan:
        return context
    from mavformation.runtime.prepare import prepare_flight  # noqa: PLC0415 - the planner, on use

    try:
        prepared = prepare_flight(mission, clock=time.perf_counter)
    except MavformationError as exc:
        log.warning("%s: the plan could not be rebuilt (%s); replaying without it", path, exc)
        return context
    planned = prepared.planned
    return dataclasses.replace(context, plan=planned.result, tape=planned.tape,
                               pruned_xy_m=planned.pruned_xy_m if planned.pruned_xy_m.shape[0] else None,
                               maneuver=prepared.maneuver)


def nothing_to_replay(tlog: Path, contents: TlogContents) -> str | None:
    """Why `tlog` cannot be replayed (None if it can)."""
    size = tlog.stat().st_size
    if size == 0:
        return f"replay: {tlog} is empty"
    if contents.records == 0:
        return f"replay: {tlog}: no MAVLink records in {size} bytes (not a tlog?)"
    if not contents.positions:
        return (f"replay: {tlog}: no LOCAL_POSITION_NED in {contents.records} records: "
                "no vehicle positions to replay")
    return None


def run(args: argparse.Namespace) -> int:
    tlog: Path = args.tlog
    if not tlog.is_file():
        raise MavformationError(f"replay: no such tlog: {tlog}")
    target = parse_target(args.rerun, RerunTarget("save", str(tlog.with_suffix(".replay.rrd"))))
    contents = load_tlog(tlog)
    problem = nothing_to_replay(tlog, contents)
    if problem is not None:
        print(problem, file=sys.stderr)
        return 1
    context = context_from_mission(args.mission) if args.mission is not None else None
    contents = in_mission_frame(contents, None if context is None else context.anchor)
    blueprint = replay_blueprint(contents, context)
    rec = open_rerun(target, recording_id=f"replay-{tlog.stem}")
    if rec is None:
        return 0
    try:
        counts = replay(contents, rec, context, rate_hz=args.rate, blueprint=blueprint)
        print(f"replayed {contents.records} records of {len(contents.sysids)} vehicles from {tlog}: "
              + ", ".join(f"{k} {v}" for k, v in counts.items())
              + (f" -> {target.arg}" if target.mode == "save" else f" -> {target.mode}"))
        figures = safety_figures(contents, context or FormationContext(), args.rate)
        if figures is not None:
            print(figures)
        if target.mode == "serve":
            serve_until_interrupted()
    finally:
        finish(rec)
    if target.mode == "save":
        finish_file(str(target.arg), blueprint)
    return 0
