"""Baseline A: pure APF gradient following of the §2.1 field, with stall detection (docs/algorithms.md §2.6).

p_{k+1} = p_k + η F(p_k)/|F(p_k)| with η = 0.2 m, no perturbation. An invalid step is retried with η
halved (at most 5 times) before the planner reports BLOCKED. It reports STALLED when the net displacement
over the last W steps is below the stall threshold (a local minimum, e.g. inside a U-trap) or after
K_max steps, with the truncated trajectory as its path and the stall point, so the caller can still fly
the formation up to the trap (the paper's Fig. 6/7 behaviour).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol

import numpy as np

from mavformation.config import PlannerConfig
from mavformation.planning.apf import ApfGains, NearObstacles, Repulsion, attraction
from mavformation.planning.problem import PlanResult, PlanStatus

NAME = "apf"
_HALVINGS = 5


class ApfSpace(NearObstacles, Protocol):
    def segment_free_xy(self, ax: float, ay: float, bx: float, by: float) -> bool: ...


def plan_apf(space: ApfSpace, start: complex, goal: complex, config: PlannerConfig,
             clock: Callable[[], float]) -> PlanResult:
    t0 = clock()
    gains = ApfGains.from_config(config)
    repulsion = Repulsion(space, gains)
    gx, gy = goal.real, goal.imag
    x, y = start.real, start.imag
    xs, ys = [x], [y]
    window, stall_m = config.apf_window, config.apf_stall_m
    checks = 0
    status = PlanStatus.STALLED
    k = 0
    while True:
        if math.hypot(gx - x, gy - y) <= config.apf_goal_tolerance_m:
            status = PlanStatus.EXACT
            break
        if k >= config.apf_max_steps or clock() - t0 > config.time_limit_s:
            break
        ax, ay = attraction(x, y, gx, gy, gains)
        rx, ry, _ = repulsion(x, y)
        fx, fy = ax + rx, ay + ry
        fn = math.hypot(fx, fy)
        if fn < 1e-12:  # exact force balance: a local minimum by definition
            break
        eta = config.apf_step_m
        for _ in range(_HALVINGS + 1):
            nx_, ny_ = x + eta * fx / fn, y + eta * fy / fn
            checks += 1
            if space.segment_free_xy(x, y, nx_, ny_):
                break
            eta *= 0.5
        else:
            status = PlanStatus.BLOCKED
            break
        x, y = nx_, ny_
        xs.append(x)
        ys.append(y)
        k += 1
        if k >= window and math.hypot(x - xs[-1 - window], y - ys[-1 - window]) < stall_m:
            break
    path = np.stack([np.asarray(xs), np.asarray(ys)], axis=1)
    if status is PlanStatus.EXACT and (path.shape[0] == 1 or path[-1, 0] != gx or path[-1, 1] != gy):
        checks += 1
        if space.segment_free_xy(x, y, gx, gy):  # finish on the goal itself when the last hop is free
            path = np.vstack([path, [gx, gy]])
        elif path.shape[0] == 1:  # within tolerance of the goal without a single step: stay put
            path = np.vstack([path, path])
    stall = None if status is PlanStatus.EXACT else path[-1]
    return PlanResult(status=status, path_xy_m=path, iterations=k, nodes=path.shape[0],
                      collision_checks=checks, connect_steps=0, elapsed_s=clock() - t0, planner=NAME,
                      stall_xy_m=stall)
