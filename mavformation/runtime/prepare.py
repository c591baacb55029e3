"""Everything a flight computes before any socket opens: plan, smooth, deform, check the control loop.

`prepare_flight` runs the centroid planner, post-processes the path into a certified tape, builds the
formation maneuver along it and the `FormationController` (whose construction checks discrete
stability). A `ReplanRequest` from the maneuver builder adds its extra obstacles to the planner's world
and plans again, at most `MAX_REPLANS` times. A planner that stalls (pure APF in a local minimum) still
yields a flyable maneuver along the truncated path when one exists, so the flight can show the stall;
`Prepared.failure` then says why the flight cannot succeed. Pure apart from the injected clock and
generator (it is called by the runtime, which owns both).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mavformation.config import ControlConfig, FormationConfig, MotionConfig, PlannerConfig
from mavformation.errors import FormationError
from mavformation.formation.control import FormationController
from mavformation.formation.maneuver import ReplanRequest, build_maneuver
from mavformation.formation.shape import build_shape
from mavformation.formation.stress import FormationGraph, build_graph
from mavformation.formation.trajectory import Maneuver
from mavformation.geometry import Obstacle
from mavformation.planning import PlanResult, PlanStatus
from mavformation.planning.pipeline import PlannedTape, plan_tape
from mavformation.planning.smoothing import raw_tape
from mavformation.world import FreeSpace, World

FloatArray = NDArray[np.float64]

MAX_REPLANS = 3
_MIN_TAPE_M = 0.5  # a truncated path shorter than this is not worth flying


@dataclass(frozen=True, slots=True)
class PlannerStats:
    """What the planning stage cost and produced (for summary.json)."""

    planner: str
    status: str
    attempts: int
    plan_s: float
    prepare_s: float
    path_length_m: float
    tape_length_m: float
    iterations: int
    nodes: int
    extra_obstacles: int

    def as_dict(self) -> dict[str, object]:
        return {"planner": self.planner, "status": self.status, "attempts": self.attempts,
                "plan_s": round(self.plan_s, 4), "prepare_s": round(self.prepare_s, 4),
                "path_length_m": round(self.path_length_m, 3), "tape_length_m": round(self.tape_length_m, 3),
                "iterations": self.iterations, "nodes": self.nodes, "extra_obstacles": self.extra_obstacles}


@dataclass(frozen=True, slots=True)
class Prepared:
    """The offline half of a flight.

    controller/maneuver: None when there is nothing to fly (the planner found no path at all).
    failure: None when the plan reaches the goal; otherwise why the flight cannot succeed (e.g. a
        stalled APF, with `stall_xy_m`); the runtime still flies `maneuver` if there is one, then holds.
    planned: the last planner result with its tape (None without a path) and pruned polyline.
    planning_world: the world the planner used (the mission's plus any re-plan obstacles).
    """

    graph: FormationGraph
    controller: FormationController | None
    planned: PlannedTape
    planning_world: World
    stats: PlannerStats
    failure: str | None = None
    stall_xy_m: FloatArray | None = None

    @property
    def maneuver(self) -> Maneuver | None:
        return None if self.controller is None else self.controller.maneuver

    @property
    def plan(self) -> PlanResult:
        return self.planned.result


def prepare_flight(world: World, start_xy_m: FloatArray, goal_xy_m: FloatArray, *, planner: PlannerConfig,
                   formation: FormationConfig, motion: MotionConfig, control: ControlConfig,
                   inflation_m: float, rng: np.random.Generator, clock: Callable[[], float]) -> Prepared:
    """Plan and deform (re-planning on a ReplanRequest); FormationError/StabilityError if unusable."""
    t0 = clock()
    shape = build_shape(formation)
    graph = build_graph(shape, formation.laplacian)
    extra: list[Obstacle] = []
    plan_s = 0.0
    planning_world = world
    reasons: list[str] = []
    for attempt in range(1, MAX_REPLANS + 2):
        planning_world = world.with_obstacles(extra) if extra else world
        space = planning_world.free_space(inflation_m)
        planned = _until_stall(plan_tape(space, start_xy_m, goal_xy_m, planner, rng, clock), space, planner)
        result = planned.result
        plan_s += result.elapsed_s + result.setup_s + planned.postproc_s

        def done(controller: FormationController | None, failure: str | None, *,
                 planned: PlannedTape = planned, attempt: int = attempt, plan_s: float = plan_s,
                 planning_world: World = planning_world) -> Prepared:
            tape_m = 0.0 if planned.tape is None else planned.tape.length_m
            stats = PlannerStats(planner=planner.algorithm, status=planned.result.status.value,
                                 attempts=attempt, plan_s=plan_s, prepare_s=clock() - t0,
                                 path_length_m=planned.result.length_m, tape_length_m=tape_m,
                                 iterations=planned.result.iterations, nodes=planned.result.nodes,
                                 extra_obstacles=len(extra))
            return Prepared(graph=graph, controller=controller, planned=planned,
                            planning_world=planning_world, stats=stats, failure=failure,
                            stall_xy_m=planned.result.stall_xy_m)

        failure = None if result.succeeded else _plan_failure(result)
        if planned.tape is None or planned.tape.length_m < _MIN_TAPE_M:
            return done(None, failure or "planner returned no path")
        maneuver = build_maneuver(world, planned.tape, shape, formation, motion)
        if isinstance(maneuver, ReplanRequest):
            stations = ", ".join(f"{s:.1f}" for s in maneuver.stations_m)
            reasons.append(f"formation does not fit at s = {stations} m")
            if attempt > MAX_REPLANS:
                break
            extra.extend(maneuver.extra_obstacles)
            continue
        return done(FormationController(graph, maneuver, control), failure)
    raise FormationError(f"no certified formation maneuver after {MAX_REPLANS} re-plans: "
                         + "; ".join(reasons))


def _until_stall(planned: PlannedTape, space: FreeSpace, config: PlannerConfig) -> PlannedTape:
    """A stalled APF trajectory ends in its local-minimum oscillation (a window of steps going back and
    forth); flying that would spin the formation in place. Keep it only up to its first arrival within
    `apf_stall_m` of the stall point."""
    result = planned.result
    if result.status is not PlanStatus.STALLED or result.stall_xy_m is None or planned.tape is None:
        return planned
    path = result.path_xy_m
    near = np.flatnonzero(np.hypot(*(path - result.stall_xy_m).T) <= config.apf_stall_m)
    cut = int(near[0]) + 1 if near.size else path.shape[0]
    if cut >= path.shape[0] or cut < 2:
        return planned
    return dataclasses.replace(planned, tape=raw_tape(path[:cut], space, config))


def _plan_failure(result: PlanResult) -> str:
    if result.status in (PlanStatus.STALLED, PlanStatus.BLOCKED) and result.stall_xy_m is not None:
        x, y = (float(v) for v in result.stall_xy_m)
        return f"planner {result.planner} {result.status.value} at ({x:.2f}, {y:.2f})"
    return f"planner {result.planner} failed: {result.status.value}"
