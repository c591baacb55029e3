"""Baseline B: BI-RRT, i.e. RRT-Connect without a potential field (docs/algorithms.md §2.5).

No goal bias ("blind global random sampling"), the plain step toward the sample (or the sample itself
when it is closer than s), no fallback; CONNECT, alternation, direction correction, budget and counters
come from the shared core in `rrt.py`.
"""

from __future__ import annotations

from collections.abc import Callable

from mavformation.config import PlannerConfig
from mavformation.planning.problem import PlanResult
from mavformation.planning.rrt import (
    Extender,
    Sampler,
    Search,
    Tree,
    bidirectional_search,
    nearest_distinct,
    uniform_sampler,
)

NAME = "bi-rrt"


def plain_extender(search: Search, sample: Sampler) -> Extender:
    """q_new = q_near + s·u_r (or q_rand if closer than s); TRAPPED (None) if the segment is blocked."""
    step = search.step_m

    def extend(tree: Tree, q_rand: complex) -> complex | None:
        i, q_near, q_rand, d = nearest_distinct(tree, q_rand, sample)
        q_new = q_rand if d <= step else q_near + (q_rand - q_near) * (step / d)
        if not search.free(q_near, q_new):
            return None
        tree.add(q_new, i)
        return q_new

    return extend


def plan_bi_rrt(search: Search, start: complex, goal: complex, *, bounds: tuple[float, float, float, float],
                config: PlannerConfig, clock: Callable[[], float], trace: bool) -> PlanResult:
    sample = uniform_sampler(search, bounds, goal_bias=0.0)
    return bidirectional_search(search, start, goal, sample=sample, extend=plain_extender(search, sample),
                                max_iterations=config.max_iterations, time_limit_s=config.time_limit_s,
                                clock=clock, planner=NAME, trace=trace)
