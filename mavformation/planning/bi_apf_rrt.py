"""BI-APF-RRT, the proposed planner (docs/algorithms.md §2.2): goal-biased bidirectional RRT whose extension
direction blends the sample direction with the APF force, perturbed randomly near obstacles.

Only sampling and extension (§2.2) live here; the tree core is `rrt.py`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from mavformation.config import PlannerConfig
from mavformation.planning.apf import ApfGains, RepulsionField, attraction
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

NAME = "bi-apf-rrt"


def apf_extender(search: Search, sample: Sampler, repulsion: RepulsionField,
                 config: PlannerConfig) -> Extender:
    """§2.2 steps 1–7: forces at q_near, perturbation when clearance < ε, weighted unit-vector blend,
    fixed step s, one plain-RRT fallback step, else TRAPPED."""
    step = search.step_m
    gains = ApfGains.from_config(config)
    eps = config.perturb_threshold_m
    kappa, floor = config.perturb_gain, config.perturb_floor
    w_r, w_f = config.weight_random, config.weight_force
    u = search.uniform
    two_pi = 2.0 * math.pi

    def extend(tree: Tree, q_rand: complex) -> complex | None:
        i, q_near, q_rand, d = nearest_distinct(tree, q_rand, sample)
        ur = (q_rand - q_near) / d
        x, y = q_near.real, q_near.imag
        target = tree.target
        ax, ay = attraction(x, y, target.real, target.imag, gains)
        rx, ry, rho = repulsion(x, y)
        fx, fy = ax + rx, ay + ry
        if rho < eps:  # corrected eq. (4): perturb near obstacles, where force balances occur
            mag = kappa * max(math.hypot(fx, fy), floor)
            phi = two_pi * u.next()
            fx += mag * math.cos(phi)
            fy += mag * math.sin(phi)
        fn = math.hypot(fx, fy)
        v = w_r * ur + (complex(fx, fy) * (w_f / fn) if fn >= 1e-9 else 0.0)
        vn = abs(v)
        if vn < 1e-6:
            v, vn = ur, 1.0
        q_new = q_near + v * (step / vn)
        if not search.free(q_near, q_new):
            q_new = q_near + ur * step  # fallback: the plain RRT step, once
            if not search.free(q_near, q_new):
                return None
        tree.add(q_new, i)
        return q_new

    return extend


def plan_bi_apf_rrt(search: Search, start: complex, goal: complex, *,
                    bounds: tuple[float, float, float, float], config: PlannerConfig,
                    repulsion: RepulsionField, clock: Callable[[], float], trace: bool) -> PlanResult:
    sample = uniform_sampler(search, bounds, goal_bias=config.goal_bias)
    extend = apf_extender(search, sample, repulsion, config)
    return bidirectional_search(search, start, goal, sample=sample, extend=extend,
                                max_iterations=config.max_iterations, time_limit_s=config.time_limit_s,
                                clock=clock, planner=NAME, trace=trace)
