"""`mavformation plan MISSION`: plan the centroid path of a mission, print a one-screen summary, write
the tape as JSON, and optionally show the map, both RRT trees, the paths and the maneuver in Rerun
(`--rerun save PATH | spawn | connect [URL] | serve [[HOST:]PORT]`; off by default)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from mavformation.config import PLANNER_NAMES
from mavformation.errors import MavformationError
from mavformation.formation.trajectory import Maneuver, maneuver_summary, references_to_json
from mavformation.maneuver_pipeline import maneuver_lines, tape_maneuver
from mavformation.mission import Mission, load_mission
from mavformation.planning.optimal import OptimalPath, optimal_path
from mavformation.planning.pipeline import PlannedTape, plan_tape
from mavformation.planning.problem import PlanStatus
from mavformation.planning.smoothing import polyline_length
from mavformation.progress import StatusLine
from mavformation.tape import PathTape

# the optimal-length reference is a yardstick, never worth more than this on a huge world
OPTIMAL_BUDGET_S = 10.0


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("plan", help="plan a mission's centroid path and write its tape",
                                   description=__doc__)
    parser.add_argument("mission", help="mission file (TOML)")
    parser.add_argument("--planner", choices=PLANNER_NAMES, help="override the mission's planner.algorithm")
    parser.add_argument("--seed", type=_seed, help="planner seed >= 0 (default: the mission's planner.seed)")
    parser.add_argument("--map", type=int, dest="map_index", help="map index of a random-map mission")
    parser.add_argument("--raw", action="store_true",
                        help="paper-faithful baseline B: resample the raw path, no pruning or smoothing")
    parser.add_argument("--out", type=Path, help="write the tape as JSON to this file")
    parser.add_argument("--no-maneuver", dest="maneuver", action="store_false",
                        help="skip building the formation maneuver (planning only, much faster)")
    # the same option as `fly --rerun` (telemetry.targets.add_rerun_argument), declared here because
    # importing telemetry.targets loads rerun (~0.5 s), which a plan without a recording must not pay
    parser.add_argument("--rerun", nargs="+", metavar="MODE", default=None,
                        help="save PATH | spawn | connect [URL] | serve [[HOST:]PORT] | off"
                             " (default: off): record the map, both trees, the paths and the maneuver")
    parser.set_defaults(handler=run)


def _seed(text: str) -> int:
    """argparse type of --seed: numpy's generators take only non-negative integers."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def tape_record(tape: PathTape) -> dict[str, Any]:
    """The tape as a JSON-ready dict (arrays as lists; units in the key names)."""
    return {"certificate": tape.certificate, "length_m": tape.length_m, "s_m": tape.s_m.tolist(),
            "xy_m": tape.xy_m.tolist(), "heading_rad": tape.heading_rad.tolist(),
            "curvature_1_m": tape.curvature_1_m.tolist(), "clearance_m": tape.clearance_m.tolist()}


def run(args: argparse.Namespace) -> int:
    if args.out is not None and not args.out.parent.is_dir():  # fail before planning, not after
        raise MavformationError(f"--out {args.out}: the folder {args.out.parent} does not exist")
    with StatusLine() as status:
        mission = load_mission(args.mission, map_index=args.map_index, progress=status)
    config = mission.planner
    if args.planner is not None:
        config = dataclasses.replace(config, algorithm=args.planner)
    seed = config.seed if args.seed is None else args.seed
    t0 = time.perf_counter()
    space = mission.free_space()
    setup_s = time.perf_counter() - t0
    out = plan_tape(space, mission.start_xy_m, mission.goal_xy_m, config, np.random.default_rng(seed),
                    time.perf_counter, raw=args.raw, trace=bool(args.rerun))
    optimum = optimal_path(space, mission.start_xy_m, mission.goal_xy_m, clock=time.perf_counter,
                           time_limit_s=OPTIMAL_BUDGET_S)
    where = mission.name + ("" if mission.map_index is None else f" (map {mission.map_index})")
    title = (f"mission      {where}\n"
             f"planner      {config.algorithm}  seed {seed}  status {out.result.status.value.upper()}")
    print(_summary(out, title=title, setup_s=setup_s, optimum=optimum, rho_m=space.rho_m))
    t1 = time.perf_counter()
    maneuver = tape_maneuver(mission, out.tape) if out.tape is not None and args.maneuver else None
    if maneuver is not None:
        print("\n".join(maneuver_lines(maneuver, time.perf_counter() - t1)))
    if args.out is not None and out.tape is None:
        print(f"no tape written to {args.out}: {_no_tape_reason(out)}")
    if args.out is not None and out.tape is not None:
        record = {"mission": mission.name, "map": mission.map_index, "planner": config.algorithm,
                  "seed": seed, "status": out.result.status.value, "inflation_m": space.rho_m,
                  "tape": tape_record(out.tape)}
        if isinstance(maneuver, Maneuver):
            record["maneuver"] = maneuver_summary(maneuver)
            record["references"] = references_to_json(maneuver)
        args.out.write_text(json.dumps(record), encoding="utf-8")
        print(f"tape written to {args.out}")
    if args.rerun:
        _record(args.rerun, mission, out, maneuver if isinstance(maneuver, Maneuver) else None,
                recording_id=f"plan-{where}-{config.algorithm}-{seed}")
    return 0 if out.result.succeeded else 1


def _record(tokens: list[str], mission: Mission, out: PlannedTape, maneuver: Maneuver | None, *,
            recording_id: str) -> None:
    """Send the plan to the `--rerun` target through the flight's own sink (same entities, same look)."""
    # imported here: rerun loads only when a recording is asked for
    from mavformation.telemetry.rerun_sink import RerunSink  # noqa: PLC0415
    from mavformation.telemetry.targets import (  # noqa: PLC0415
        RerunTarget,
        open_rerun,
        parse_target,
        serve_then_finish,
    )

    target = parse_target(tokens, RerunTarget("off"))
    rec = open_rerun(target, recording_id=recording_id)
    if rec is None:
        return
    serving = target.mode == "serve"
    # a saved plan is finished like a flight's recording: the recording alone, its layout in .rbl
    sink = RerunSink(rec, keep_open=serving, compact_path=target.arg if target.mode == "save" else None)
    try:
        sink.on_world(mission.world, mission.start_xy_m, mission.goal_xy_m,
                      inflation_m=mission.planner_inflation_m)
        pruned = out.pruned_xy_m if out.pruned_xy_m.shape[0] else None
        sink.on_plan(out.result, out.tape, pruned_xy_m=pruned)
        if maneuver is not None:
            sink.on_maneuver(maneuver)
    finally:
        sink.close()
    print(f"rerun        {target.mode}" + (f" {target.arg}" if target.arg else ""))
    if serving:
        serve_then_finish(rec)


def _metres(value: float) -> str:
    return f"{value:.2f} m" if math.isfinite(value) else "n/a"


def _no_tape_reason(out: PlannedTape) -> str:
    if out.result.succeeded:
        return "start and goal coincide, there is nothing to fly"
    return f"the planner ended {out.result.status.value}"


def _summary(out: PlannedTape, *, title: str, setup_s: float, optimum: OptimalPath, rho_m: float) -> str:
    r = out.result
    optimal_ms = "skipped" if optimum.skipped else f"{1e3 * optimum.elapsed_s:.1f} ms"
    lines = [title,
             f"time         free space {1e3 * setup_s:.1f} ms  setup {1e3 * r.setup_s:.1f} ms"
             f"  plan {1e3 * r.elapsed_s:.2f} ms  post {1e3 * out.postproc_s:.2f} ms  optimal {optimal_ms}",
             f"search       {r.iterations} iterations  {r.nodes} nodes  {r.collision_checks} checks"
             f"  {r.connect_steps} connect steps"]
    if r.stall_xy_m is not None:
        x, y = r.stall_xy_m
        lines.append(f"stalled at   ({x:.2f}, {y:.2f}) after {r.iterations} steps")
    if r.status is PlanStatus.UNREACHABLE:
        lines.append("unreachable  the goal is walled off from the start (proven on the distance grid)")
    pruned = polyline_length(out.pruned_xy_m) if out.pruned_xy_m.shape[0] > 1 else math.nan
    tape_m = out.tape.length_m if out.tape is not None else math.nan
    optimal_m = optimum.length_m
    comparable = out.tape is not None and math.isfinite(optimal_m) and optimal_m > 0.0
    ratio = f"{tape_m / optimal_m:.4f}" if comparable else "n/a"
    optimal = (f"optimal skipped (over {OPTIMAL_BUDGET_S:g} s)" if optimum.skipped
               else f"optimal {optimal_m:.2f} m")
    lines.append(f"length       raw {r.length_m:.2f} m  pruned {_metres(pruned)}  tape {_metres(tape_m)}"
                 f"  {optimal}  ratio {ratio}")
    if out.tape is None and r.succeeded:
        lines.append(f"tape         none: {_no_tape_reason(out)}")
    if out.tape is not None:
        t = out.tape
        kappa = float(np.max(np.abs(t.curvature_1_m)))
        lines.append(f"tape         {t.s_m.shape[0]} samples  certificate {t.certificate}"
                     f"  repair rounds {out.repair_rounds}  max |curvature| {kappa:.3f} 1/m")
        lines.append(f"clearance    min {t.clearance_m.min():.3f} m to raw obstacles"
                     f" (inflation {rho_m:.2f} m, margin {t.clearance_m.min() - rho_m:+.3f} m)")
    return "\n".join(lines)
