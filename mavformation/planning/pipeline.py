"""Plan and post-process in one call: the planner result, the path tape and the timings of both stages.

The timing split of docs/algorithms.md §2.4 is kept: `result.elapsed_s` is the planner alone,
`postproc_s` is pruning, smoothing and resampling. Pure APF's truncated trajectory becomes a
resampled-only tape (§2.6), so a stalled formation can still be flown up to the trap; `raw=True` is the
paper-faithful baseline-B variant (§3.4).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mavformation.config import PlannerConfig
from mavformation.planning import RepulsionField, plan
from mavformation.planning.problem import PlanResult, PlanStatus
from mavformation.planning.smoothing import postprocess, raw_tape
from mavformation.tape import PathTape
from mavformation.world import FreeSpace

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class PlannedTape:
    """result: the planner's value; tape: None when there is nothing to fly; pruned_xy_m: the pruned
    polyline ((0, 2) when not pruned); postproc_s: all post-processing, split into prune_s (shortcut +
    tightening), smooth_s (spline + certificate) and tape_s (resampling + clearance); repair_rounds."""

    result: PlanResult
    tape: PathTape | None
    pruned_xy_m: FloatArray
    postproc_s: float
    repair_rounds: int
    prune_s: float = 0.0
    smooth_s: float = 0.0
    tape_s: float = 0.0


def plan_tape(  # noqa: PLR0917 - mirrors plan(space, start, goal, config, rng, clock)
        free_space: FreeSpace, start: ArrayLike, goal: ArrayLike, config: PlannerConfig,
        rng: np.random.Generator, clock: Callable[[], float], *, field: RepulsionField | None = None,
        raw: bool = False, trace: bool = False) -> PlannedTape:
    result = plan(free_space, start, goal, config, rng, clock, trace=trace, field=field)
    return tape_of(result, free_space, config, clock, raw=raw)


def tape_of(result: PlanResult, free_space: FreeSpace, config: PlannerConfig, clock: Callable[[], float], *,
            raw: bool = False) -> PlannedTape:
    """Post-process a planner result (ours, or an outside planner's on the same free space) into a tape."""
    empty = np.zeros((0, 2))
    t0 = clock()
    if result.length_m <= 0.0:  # start == goal, or nothing found: nothing to fly
        return PlannedTape(result, None, empty, 0.0, 0)
    if result.status is PlanStatus.EXACT and not raw and config.algorithm != "apf":
        sm = postprocess(result.path_xy_m, free_space, config, clock)
        return PlannedTape(result, sm.tape, sm.pruned_xy_m, clock() - t0, sm.repair_rounds,
                           prune_s=sm.prune_s, smooth_s=sm.smooth_s, tape_s=sm.tape_s)
    if result.status is PlanStatus.EXACT or config.algorithm == "apf":
        tape = raw_tape(result.path_xy_m, free_space, config)
        elapsed = clock() - t0
        return PlannedTape(result, tape, empty, elapsed, 0, tape_s=elapsed)
    return PlannedTape(result, None, empty, 0.0, 0)
