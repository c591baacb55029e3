"""The optional `ompl-rrtconnect` row of `mavformation bench planners`: OMPL's RRTConnect (C++, through
the `ompl` Python bindings, `pip install 'mavformation[bench]'`) on the same maps.

Point and motion validity are our `FreeSpace.point_free_xy` / `segment_free_xy`, the exact checker
every other planner uses, so only the search differs (and each check costs a Python call from C++,
which is most of OMPL's time here). Range = `planner.step_m`; the time cap is `planner.time_limit_s`.
OMPL's random generator is process-global and can be seeded only once per process, so the row is
reproducible per benchmark run, not per record (the record's `seed` is then informative only), and
OMPL does not report an iteration count (`iterations` is None in the records).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from typing import Any

import numpy as np

from mavformation.planning.problem import PlanResult, PlanStatus
from mavformation.world import FreeSpace

NAME = "ompl-rrtconnect"


def available() -> bool:
    return importlib.util.find_spec("ompl") is not None


class OmplRrtConnect:
    """One OMPL set-up per benchmark run; `plan` builds the space information for each free space."""

    def __init__(self, seed: int) -> None:
        from ompl import util as ou  # noqa: PLC0415 - optional dependency, loaded only for this row

        ou.setLogLevel(ou.LOG_WARN)  # RRTConnect logs two INFO lines per solve
        ou.RNG.setSeed(seed)

    def plan(self, space: FreeSpace, start: np.ndarray, goal: np.ndarray, *, step_m: float,
             time_limit_s: float, clock: Callable[[], float]) -> PlanResult:
        from ompl import base as ob  # noqa: PLC0415 - optional dependency
        from ompl import geometric as og  # noqa: PLC0415

        b = space.bounds
        state_space = ob.RealVectorStateSpace(2)
        bounds = ob.RealVectorBounds(2)
        for axis, (lo, hi) in enumerate(((b.xmin, b.xmax), (b.ymin, b.ymax))):
            bounds.setLow(axis, lo)
            bounds.setHigh(axis, hi)
        state_space.setBounds(bounds)
        si = ob.SpaceInformation(state_space)
        si.setStateValidityChecker(lambda s: space.point_free_xy(s[0], s[1]))
        si.setMotionValidator(_motion_validator(ob, si, space))
        si.setup()
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(_state(state_space, start), _state(state_space, goal))
        planner = og.RRTConnect(si)
        planner.setRange(step_m)
        planner.setProblemDefinition(pdef)
        planner.setup()
        checks0 = space.stats.checks
        t0 = clock()
        planner.solve(time_limit_s)
        elapsed = clock() - t0
        data = ob.PlannerData(si)
        planner.getPlannerData(data)
        exact = bool(pdef.hasExactSolution())
        path = ([[s[0], s[1]] for s in pdef.getSolutionPath().getStates()] if exact else np.zeros((0, 2)))
        return PlanResult(PlanStatus.EXACT if exact else PlanStatus.TIMEOUT, np.asarray(path, dtype=float),
                          iterations=0, nodes=int(data.numVertices()),
                          collision_checks=space.stats.checks - checks0, connect_steps=0, elapsed_s=elapsed,
                          planner=NAME)


def _state(state_space: Any, xy: np.ndarray) -> Any:
    s = state_space.allocState()
    s[0], s[1] = float(xy[0]), float(xy[1])
    return s


def _motion_validator(ob: Any, si: Any, space: FreeSpace) -> Any:
    """An OMPL MotionValidator whose check is our exact segment test (no resolution)."""

    class ExactMotion(ob.MotionValidator):  # type: ignore[misc]
        def checkMotion(self, s1: Any, s2: Any, *_: Any) -> bool:  # noqa: N802 - OMPL's method name
            return space.segment_free_xy(s1[0], s1[1], s2[0], s2[1])

    return ExactMotion(si)
