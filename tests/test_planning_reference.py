"""The optimal-length reference (lazy A* over the bitangent graph) and the up-front unreachability proof."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from mavformation.bench.planners import clutter_mission
from mavformation.config import PlannerConfig, PlannerName
from mavformation.geometry import rectangle
from mavformation.planning import PlanStatus, plan
from mavformation.planning.optimal import _Graph, optimal_path
from mavformation.world import Bounds, FreeSpace, World
from tests.strategies import planning_problems

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
PLANNERS: tuple[PlannerName, ...] = ("bi-apf-rrt", "bi-rrt", "apf")


def _still() -> float:
    return 0.0


def _full_graph_length(space: FreeSpace, start: np.ndarray, goal: np.ndarray) -> float:
    """Dijkstra over EVERY bitangent edge of the same nodes, each checked: what the lazy search replaces."""
    if space.segment_free(start, goal):
        return float(np.hypot(*(goal - start)))
    graph = _Graph(space, start, goal)
    n = graph.points.shape[0]
    rows, cols, weights = [], [], []
    for u in range(n):
        for v in graph.tangent_neighbours(u).tolist():
            if v > u and space.segment_free(graph.points[u], graph.points[v]):
                rows.append(u)
                cols.append(v)
                weights.append(float(np.hypot(*(graph.points[v] - graph.points[u]))))
    matrix = coo_matrix((weights + weights, (rows + cols, cols + rows)), shape=(n, n)).tocsr()
    return float(dijkstra(matrix, indices=0)[1])


@settings(max_examples=40, deadline=None)
@given(planning_problems())
def test_lazy_a_star_finds_the_full_graph_shortest_path(problem: tuple[World, float, np.ndarray, np.ndarray]
                                                        ) -> None:
    world, rho, start, goal = problem
    space = world.free_space(rho, resolution_m=0.5)
    assume(bool(space.point_free(start)[0]) and bool(space.point_free(goal)[0]))
    ref = optimal_path(space, start, goal)
    expected = _full_graph_length(space, start, goal)
    if math.isinf(expected):
        assert math.isinf(ref.length_m) and ref.path_xy_m.shape == (0, 2)
        return
    assert ref.length_m == pytest.approx(expected, rel=1e-12)
    np.testing.assert_array_equal(ref.path_xy_m[[0, -1]], [start, goal])
    assert all(space.segment_free(a, b) for a, b in itertools.pairwise(ref.path_xy_m))


def test_the_reference_scales_to_a_generated_clutter_map() -> None:
    mission = clutter_mission(MISSIONS, 150)
    assert len(mission.world.obstacles) == 150
    space = mission.free_space()
    ref = optimal_path(space, mission.start_xy_m, mission.goal_xy_m)
    assert all(space.segment_free(a, b) for a, b in itertools.pairwise(ref.path_xy_m))
    straight = float(np.hypot(*(mission.goal_xy_m - mission.start_xy_m)))
    assert straight < ref.length_m < 1.2 * straight
    # lazy: a few checked edges per expanded node, nowhere near the graph's ~n²/1000 bitangent pairs
    assert ref.expanded < ref.nodes / 4 and ref.edges_checked < 10 * ref.expanded
    rng = np.random.default_rng(0)
    out = plan(space, mission.start_xy_m, mission.goal_xy_m, mission.planner, rng, _still)
    assert out.succeeded and out.length_m >= ref.length_m * 0.999


def test_a_spent_time_budget_reports_the_reference_as_skipped() -> None:
    mission = clutter_mission(MISSIONS, 40)
    ticks = itertools.count()
    ref = optimal_path(mission.free_space(), mission.start_xy_m, mission.goal_xy_m,
                       clock=lambda: float(next(ticks)), time_limit_s=0.5)
    assert ref.skipped and math.isnan(ref.length_m) and ref.path_xy_m.shape == (0, 2)


def _room(door_m: float | None) -> World:
    """A 14 x 14 m room with 1 m walls around (37, 37); `door_m` opens the east wall in its middle."""
    walls = [rectangle((37.0, 30.5), (14.0, 1.0)), rectangle((37.0, 43.5), (14.0, 1.0)),
             rectangle((30.5, 37.0), (1.0, 14.0))]
    if door_m is None:
        walls.append(rectangle((43.5, 37.0), (1.0, 14.0)))
    else:
        side = (14.0 - door_m) / 2.0
        walls += [rectangle((43.5, 30.0 + side / 2.0), (1.0, side)),
                  rectangle((43.5, 44.0 - side / 2.0), (1.0, side))]
    return World(Bounds(0.0, 50.0, 0.0, 50.0), tuple(walls))


@pytest.mark.parametrize("algorithm", PLANNERS)
def test_a_walled_off_goal_is_unreachable_before_any_sampling(algorithm: PlannerName) -> None:
    space = _room(None).free_space(1.6)
    config = dataclasses.replace(PlannerConfig(), algorithm=algorithm)
    result = plan(space, (5.0, 5.0), (37.0, 37.0), config, np.random.default_rng(0), _still)
    assert result.status is PlanStatus.UNREACHABLE
    assert result.iterations == 0 and result.path_xy_m.shape == (0, 2) and not result.succeeded


def test_unreachable_is_only_said_when_proven() -> None:
    # door 3.3 m > 2 ρ: passable, and found; door 3.1 m < 2 ρ but > 2 (ρ - h/√2): impassable yet within
    # the grid's undecided band, so the planner samples (and times out) instead of claiming a proof
    start, goal = (5.0, 5.0), (37.0, 37.0)
    config = dataclasses.replace(PlannerConfig(), max_iterations=400)
    wide = _room(3.3).free_space(1.6, resolution_m=0.25)
    assert not wide.proven_disconnected(start, goal)
    rng = np.random.default_rng(0)
    found = plan(wide, start, goal, dataclasses.replace(config, max_iterations=5000), rng, _still)
    assert found.succeeded
    narrow = _room(3.1).free_space(1.6, resolution_m=0.25)
    assert not narrow.proven_disconnected(start, goal)
    assert plan(narrow, start, goal, config, np.random.default_rng(0), _still).status is PlanStatus.TIMEOUT
    shut = _room(2.5).free_space(1.6, resolution_m=0.25)
    assert shut.proven_disconnected(start, goal)


@settings(max_examples=60, deadline=None)
@given(planning_problems())
def test_the_unreachability_proof_never_contradicts_a_found_path(
        problem: tuple[World, float, np.ndarray, np.ndarray]) -> None:
    world, rho, start, goal = problem
    space = world.free_space(rho, resolution_m=0.5)
    assume(bool(space.point_free(start)[0]) and bool(space.point_free(goal)[0]))
    if not space.proven_disconnected(start, goal):
        return
    # a proof of disconnection: the exact reference graph cannot join them either
    assert math.isinf(optimal_path(space, start, goal).length_m)
