"""Everything a flight computes before any socket opens: plan, smooth, deform, check the control loop.

`prepare_flight` runs `scenario.plan_maneuver` (plan the tape, build the formation maneuver, re-plan
around the stations a `ReplanRequest` names, at most 3 times) and builds the `FormationController`
(whose construction checks discrete stability). A planner that stalls (pure APF in a local minimum)
still yields a flyable maneuver along its trajectory up to the stall point, so the flight can show the
stall; `Prepared.failure` then says why the flight cannot succeed. Deterministic given the mission
(its planner seed); only the clock is injected.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mavformation.errors import FormationError
from mavformation.formation.control import FormationController
from mavformation.formation.stress import FormationGraph
from mavformation.formation.trajectory import Maneuver
from mavformation.geometry import Circle
from mavformation.maneuver_pipeline import plan_maneuver, tape_maneuver
from mavformation.mission import Mission
from mavformation.planning import PlanResult, PlanStatus
from mavformation.planning.pipeline import PlannedTape
from mavformation.planning.smoothing import raw_tape

FloatArray = NDArray[np.float64]

MAX_REPLANS = 3


@dataclass(frozen=True, slots=True)
class PlannerStats:
    """What the planning stage cost and produced (for summary.json); times of the last attempt."""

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

    controller: None when there is nothing to fly (no path at all).
    failure: None when the plan reaches the goal; otherwise why the flight cannot succeed (e.g. a
        stalled APF, with `stall_xy_m`); the runtime still flies the maneuver if there is one, then holds.
    planned: the last planner result with its tape (None without a path) and pruned polyline.
    """

    graph: FormationGraph
    controller: FormationController | None
    planned: PlannedTape
    stats: PlannerStats
    failure: str | None = None
    stall_xy_m: FloatArray | None = None

    @property
    def maneuver(self) -> Maneuver | None:
        return None if self.controller is None else self.controller.maneuver

    @property
    def plan(self) -> PlanResult:
        return self.planned.result


def prepare_flight(mission: Mission, clock: Callable[[], float]) -> Prepared:
    """Plan and deform `mission`; FormationError if no certified maneuver exists after the re-plans,
    StabilityError if the configured control loop is unstable."""
    t0 = clock()
    # traced: flight.rrd shows both RRT trees; tracing draws the same samples, so the path is the same
    planned_maneuver = plan_maneuver(mission, clock, max_replans=MAX_REPLANS, trace=True)
    planned, maneuver = planned_maneuver.planned, planned_maneuver.maneuver
    failure: str | None = None
    if planned_maneuver.reason == "planner_fail":
        failure = _plan_failure(planned.result)
        planned, maneuver = _until_stall(mission, planned, planned_maneuver.extra_obstacles)
    elif planned_maneuver.reason != "ok":
        raise FormationError(f"{mission.name}: no certified formation maneuver after "
                             f"{planned_maneuver.replans} re-plans ({planned_maneuver.reason})")
    result = planned.result
    stats = PlannerStats(planner=mission.planner.algorithm, status=result.status.value,
                         attempts=planned_maneuver.replans + 1,
                         plan_s=result.elapsed_s + result.setup_s + planned.postproc_s,
                         prepare_s=clock() - t0, path_length_m=result.length_m,
                         tape_length_m=0.0 if planned.tape is None else planned.tape.length_m,
                         iterations=result.iterations, nodes=result.nodes,
                         extra_obstacles=len(planned_maneuver.extra_obstacles))
    controller = None if maneuver is None else FormationController(planned_maneuver.graph, maneuver,
                                                                   mission.control)
    return Prepared(graph=planned_maneuver.graph, controller=controller, planned=planned, stats=stats,
                    failure=failure, stall_xy_m=result.stall_xy_m)


def _until_stall(mission: Mission, planned: PlannedTape, extra: tuple[Circle, ...]
                 ) -> tuple[PlannedTape, Maneuver | None]:
    """A stalled APF trajectory ends in its local-minimum oscillation (a window of steps going back and
    forth); flying that would spin the formation in place. Keep it only up to its first arrival within
    `apf_stall_m` of the stall point, and build the maneuver along that (None if it does not fit)."""
    result = planned.result
    if result.status is not PlanStatus.STALLED or result.stall_xy_m is None or planned.tape is None:
        return planned, None
    config = mission.planner
    path = result.path_xy_m
    near = np.flatnonzero(np.hypot(*(path - result.stall_xy_m).T) <= config.apf_stall_m)
    cut = int(near[0]) + 1 if near.size else path.shape[0]
    if cut >= 2:
        space = mission.world.with_obstacles(extra).free_space(mission.planner_inflation_m)
        planned = dataclasses.replace(planned, tape=raw_tape(path[:cut], space, config))
    assert planned.tape is not None
    maneuver = tape_maneuver(mission, planned.tape)
    return planned, maneuver if isinstance(maneuver, Maneuver) else None


def _plan_failure(result: PlanResult) -> str:
    if result.status in (PlanStatus.STALLED, PlanStatus.BLOCKED) and result.stall_xy_m is not None:
        x, y = (float(v) for v in result.stall_xy_m)
        return f"planner {result.planner} {result.status.value} at ({x:.2f}, {y:.2f})"
    return f"planner {result.planner} failed: {result.status.value}"
