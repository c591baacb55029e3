"""Centroid path planning (docs/algorithms.md §2–§3): BI-APF-RRT, its baselines, smoothing into a path tape.

`plan()` is the one entry point for the three planners; `postprocess()` (smoothing.py) turns a planned
path into the certified `PathTape`. Everything here is pure: the free space, the random generator and the
clock are injected.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from mavformation.config import PlannerConfig
from mavformation.planning.apf import ApfGains, GriddedRepulsion, RepulsionField
from mavformation.planning.apf_planner import plan_apf
from mavformation.planning.bi_apf_rrt import plan_bi_apf_rrt
from mavformation.planning.bi_rrt import plan_bi_rrt
from mavformation.planning.problem import PlanResult, PlanStatus, TreeTrace
from mavformation.planning.rrt import Search, UniformStream
from mavformation.world import FreeSpace

__all__ = ["PlanResult", "PlanStatus", "RepulsionField", "TreeTrace", "plan", "repulsion_field"]


def _point(value: ArrayLike, name: str) -> complex:
    p = np.asarray(value, dtype=np.float64).reshape(-1)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name}: expected a finite [x, y] (got {value!r})")
    return complex(float(p[0]), float(p[1]))


def plan(  # noqa: PLR0917 - the documented call shape plan(space, start, goal, config, rng, clock)
        free_space: FreeSpace, start: ArrayLike, goal: ArrayLike, config: PlannerConfig,
        rng: np.random.Generator, clock: Callable[[], float], *, trace: bool = False,
        field: RepulsionField | None = None) -> PlanResult:
    """Plan a centroid path from start to goal in `free_space` with `config.algorithm`.

    The same generator state gives the same path. `trace=True` keeps both RRT trees for visualization.
    An invalid start or goal is a result (INVALID_START / INVALID_GOAL), not an exception, and so is a goal
    proven unreachable before sampling (UNREACHABLE). BI-APF-RRT uses `field` (see `repulsion_field`) or
    builds one; that cost and the free space's one-off connectivity labelling are reported as `setup_s`.
    """
    q_start, q_goal = _point(start, "start"), _point(goal, "goal")
    name = config.algorithm
    for status, q in ((PlanStatus.INVALID_START, q_start), (PlanStatus.INVALID_GOAL, q_goal)):
        if not free_space.point_free_xy(q.real, q.imag):
            return PlanResult(status=status, path_xy_m=np.zeros((0, 2)), iterations=0, nodes=0,
                              collision_checks=2, connect_steps=0, elapsed_s=0.0, planner=name)
    # a walled-off goal is proven unreachable up front instead of spending the whole sampling budget
    t0 = clock()
    unreachable = free_space.proven_disconnected((q_start.real, q_start.imag), (q_goal.real, q_goal.imag))
    setup_s = clock() - t0  # the first call per free space labels its grid (cached afterwards)
    if unreachable:
        return PlanResult(status=PlanStatus.UNREACHABLE, path_xy_m=np.zeros((0, 2)), iterations=0, nodes=0,
                          collision_checks=2, connect_steps=0, elapsed_s=0.0, planner=name, setup_s=setup_s)
    if name == "apf":
        return _with_setup(plan_apf(free_space, q_start, q_goal, config, clock), setup_s)
    b = free_space.bounds
    bounds = (b.xmin, b.xmax, b.ymin, b.ymax)
    connect_distance = config.step_m if config.connect_distance_m is None else config.connect_distance_m
    search = Search(free_space, UniformStream(rng), config.step_m, config.connect_mode, connect_distance)
    if name == "bi-rrt":
        return _with_setup(plan_bi_rrt(search, q_start, q_goal, bounds=bounds, config=config, clock=clock,
                                       trace=trace), setup_s)
    if field is None:
        t0 = clock()
        field = repulsion_field(free_space, config)
        setup_s += clock() - t0
    result = plan_bi_apf_rrt(search, q_start, q_goal, bounds=bounds, config=config, repulsion=field,
                             clock=clock, trace=trace)
    return _with_setup(result, setup_s)


def _with_setup(result: PlanResult, setup_s: float) -> PlanResult:
    return dataclasses.replace(result, setup_s=setup_s) if setup_s else result


def repulsion_field(free_space: FreeSpace, config: PlannerConfig) -> RepulsionField:
    """The gridded APF repulsion of `free_space` (build once per free space, reuse across plan calls)."""
    return GriddedRepulsion(free_space, ApfGains.from_config(config))
