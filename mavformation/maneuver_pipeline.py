"""From a mission to a flyable maneuver: plan the tape, build the formation maneuver, re-plan if needed.

This is the one place that composes `planning` and `formation` (which never import each other): when
the corridor certificate cannot fit the formation at some stations, the maneuver builder returns a
`ReplanRequest`; its extra obstacles (3 m disks at the bad stations) are added to the planner's world and
the tape is planned again, at most `max_replans` times (docs/algorithms.md §5.4). The certificate itself is
always checked against the mission's real obstacles.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mavformation.config import FormationConfig, ShapeMode, planner_inflation_m
from mavformation.formation.maneuver import ReplanRequest, build_maneuver
from mavformation.formation.stress import FormationGraph
from mavformation.formation.trajectory import Maneuver, maneuver_summary
from mavformation.geometry import Circle
from mavformation.mission import Mission
from mavformation.planning.pipeline import PlannedTape, plan_tape
from mavformation.tape import PathTape


@dataclass(frozen=True, slots=True, eq=False)
class MissionManeuver:
    """planned: the last planner run; maneuver: None unless reason == "ok"; replans: re-plans used."""

    formation: FormationConfig
    graph: FormationGraph
    planned: PlannedTape
    maneuver: Maneuver | None
    replans: int
    extra_obstacles: tuple[Circle, ...]
    reason: str  # "ok" | "planner_fail" | "formation_infeasible"


def plan_maneuver(mission: Mission, clock: Callable[[], float], *, shape_mode: ShapeMode | None = None,
                  seed: int | None = None, max_replans: int = 3, trace: bool = False) -> MissionManeuver:
    """Plan `mission` (its planner seed unless `seed`) and build its maneuver in `shape_mode`; `trace`
    keeps the planner's trees in `planned.result` (for the recording; the RNG draws are the same)."""
    formation = mission.formation if shape_mode is None else dataclasses.replace(mission.formation,
                                                                                 shape_mode=shape_mode)
    graph = dataclasses.replace(mission, formation=formation).formation_graph()
    rho_m = planner_inflation_m(formation)
    extra: tuple[Circle, ...] = ()
    replans = 0
    while True:
        space = mission.world.with_obstacles(extra).free_space(rho_m)
        rng = np.random.default_rng(mission.planner.seed if seed is None else seed)
        planned = plan_tape(space, mission.start_xy_m, mission.goal_xy_m, mission.planner, rng, clock,
                            trace=trace)
        if planned.tape is None or not planned.result.succeeded:
            return MissionManeuver(formation, graph, planned, None, replans, extra, "planner_fail")
        result = build_maneuver(mission.world, planned.tape, graph.shape, formation, mission.motion)
        if not isinstance(result, ReplanRequest):
            return MissionManeuver(formation, graph, planned, result, replans, extra, "ok")
        if replans >= max_replans:
            return MissionManeuver(formation, graph, planned, None, replans, extra, result.reason)
        extra = (*extra, *result.extra_obstacles)
        replans += 1


def tape_maneuver(mission: Mission, tape: PathTape) -> Maneuver | ReplanRequest:
    """The mission's maneuver along an already planned tape (no re-planning)."""
    formation = mission.formation
    return build_maneuver(mission.world, tape, mission.formation_graph().shape, formation, mission.motion)


def maneuver_lines(result: Maneuver | ReplanRequest, build_s: float | None = None) -> list[str]:
    """Summary lines for `mavformation plan` (same column layout as its planner summary); `build_s`, the
    time `build_maneuver` took, is printed when given."""
    built = "" if build_s is None else f"  (built in {1e3 * build_s:.0f} ms)"
    if isinstance(result, ReplanRequest):
        where = ", ".join(f"{s:.1f}" for s in result.stations_m)
        return [f"maneuver     {result.reason}: no certified footprint at σ = {where} m "
                f"(re-plan around {len(result.extra_obstacles)} extra 3 m disks){built}"]
    s = maneuver_summary(result)
    return [
        f"maneuver     {result.shape_mode}  duration {s['duration_s']:.1f} s over {s['length_m']:.1f} m"
        f"{built}",
        f"shape        s⊥ [{s['s_perp_min']:.3f}, {s['s_perp_max']:.3f}]  s∥ [{s['s_par_min']:.3f}, "
        f"{s['s_par_max']:.3f}]  θ [{math.degrees(s['theta_min_rad']):.1f}, "
        f"{math.degrees(s['theta_max_rad']):.1f}] deg",
        f"footprint    {'certified' if result.certified else 'UNCERTIFIED (paper mode, measured only)'}"
        f"  min clearance {s['min_footprint_clearance_m']:.3f} m (r_safe "
        f"{result.safety_radius_m:.2f})  min separation {s['min_separation_m']:.3f} m",
    ]
