"""The planners as values: determinism by seed, the APF stall in the U-trap, RRT success, statuses."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from mavformation.config import PlannerConfig, PlannerName
from mavformation.geometry import Circle
from mavformation.mission import Mission, load_mission
from mavformation.planning import PlanResult, PlanStatus, plan, repulsion_field
from mavformation.planning.optimal import optimal_path
from mavformation.world import Bounds, FreeSpace, World
from tests.support import MISSIONS


def manual_clock() -> float:
    """A clock that never advances: results must not depend on wall time."""
    return 0.0


@pytest.fixture(scope="module")
def u_trap() -> tuple[Mission, FreeSpace]:
    mission = load_mission(MISSIONS / "u_trap.toml")
    return mission, mission.free_space()


def _plan(mission: Mission, space: FreeSpace, algorithm: PlannerName, seed: int, **changes: object
          ) -> PlanResult:
    config = dataclasses.replace(mission.planner, algorithm=algorithm, **changes)  # type: ignore[arg-type]
    return plan(space, mission.start_xy_m, mission.goal_xy_m, config, np.random.default_rng(seed),
                manual_clock)


def _assert_valid_path(result: PlanResult, space: FreeSpace, start: np.ndarray, goal: np.ndarray) -> None:
    assert result.status is PlanStatus.EXACT
    p = result.path_xy_m
    np.testing.assert_array_equal(p[0], start)
    np.testing.assert_array_equal(p[-1], goal)
    for a, b in itertools.pairwise(p):
        assert space.segment_free(a, b)


def test_pure_apf_stalls_in_the_first_u_trap_and_says_where(u_trap: tuple[Mission, FreeSpace]) -> None:
    mission, space = u_trap
    result = _plan(mission, space, "apf", 0)
    assert result.status is PlanStatus.STALLED
    assert result.stall_xy_m is not None
    # docs/algorithms.md §8.2: stalls at ≈ (34.6, 50), 1.85 m from the inflated back wall, after ≈ 230 steps
    assert np.hypot(*(result.stall_xy_m - [34.6, 50.0])) < 0.3
    assert 200 <= result.iterations <= 260
    np.testing.assert_array_equal(result.path_xy_m[-1], result.stall_xy_m)
    assert not result.succeeded


@pytest.mark.parametrize("algorithm", ["bi-rrt", "bi-apf-rrt"])
def test_rrt_planners_escape_the_u_traps(u_trap: tuple[Mission, FreeSpace], algorithm: PlannerName) -> None:
    mission, space = u_trap
    for seed in range(3):
        result = _plan(mission, space, algorithm, seed)
        _assert_valid_path(result, space, mission.start_xy_m, mission.goal_xy_m)
        assert result.iterations > 0 and result.nodes >= 2 and result.collision_checks > 0
        # the straight line is blocked by trap 1: a detour of at least the optimal length
        assert result.length_m >= optimal_path(space, mission.start_xy_m, mission.goal_xy_m).length_m * 0.999


@pytest.mark.parametrize("algorithm", ["bi-rrt", "bi-apf-rrt"])
def test_same_seed_same_path_other_seed_other_path(u_trap: tuple[Mission, FreeSpace],
                                                    algorithm: PlannerName) -> None:
    mission, space = u_trap
    a, b = _plan(mission, space, algorithm, 7), _plan(mission, space, algorithm, 7)
    np.testing.assert_array_equal(a.path_xy_m, b.path_xy_m)
    assert (a.iterations, a.nodes, a.collision_checks) == (b.iterations, b.nodes, b.collision_checks)
    c = _plan(mission, space, algorithm, 8)
    assert c.path_xy_m.shape != a.path_xy_m.shape or not np.array_equal(c.path_xy_m, a.path_xy_m)


def test_bi_apf_rrt_is_deterministic_with_a_shared_field(u_trap: tuple[Mission, FreeSpace]) -> None:
    mission, space = u_trap
    field = repulsion_field(space, mission.planner)
    runs = [plan(space, mission.start_xy_m, mission.goal_xy_m, mission.planner, np.random.default_rng(3),
                 manual_clock, field=field) for _ in range(2)]
    np.testing.assert_array_equal(runs[0].path_xy_m, runs[1].path_xy_m)
    assert runs[0].setup_s == 0.0


def test_invalid_start_and_goal_are_statuses_not_exceptions(u_trap: tuple[Mission, FreeSpace]) -> None:
    mission, space = u_trap
    config = mission.planner
    inside_wall = np.array([39.0, 50.0])  # the back wall of trap 1
    outside = np.array([-5.0, 50.0])
    for bad in (inside_wall, outside):
        r = plan(space, bad, mission.goal_xy_m, config, np.random.default_rng(0), manual_clock)
        assert r.status is PlanStatus.INVALID_START and r.path_xy_m.shape == (0, 2)
        r = plan(space, mission.start_xy_m, bad, config, np.random.default_rng(0), manual_clock)
        assert r.status is PlanStatus.INVALID_GOAL and not r.succeeded


def test_iteration_cap_gives_timeout(u_trap: tuple[Mission, FreeSpace]) -> None:
    mission, space = u_trap
    r = _plan(mission, space, "bi-rrt", 0, max_iterations=2)
    assert r.status is PlanStatus.TIMEOUT
    assert r.iterations == 2 and r.path_xy_m.shape == (0, 2)


def test_time_limit_on_the_injected_clock_gives_timeout(u_trap: tuple[Mission, FreeSpace]) -> None:
    mission, space = u_trap
    ticks = itertools.count()
    config = dataclasses.replace(mission.planner, algorithm="bi-apf-rrt", time_limit_s=1.5)
    r = plan(space, mission.start_xy_m, mission.goal_xy_m, config, np.random.default_rng(0),
             lambda: float(next(ticks)))  # one second per clock read
    assert r.status is PlanStatus.TIMEOUT
    assert r.iterations < mission.planner.max_iterations


def test_direct_connection_counts_zero_iterations() -> None:
    world = World(Bounds(0.0, 50.0, 0.0, 50.0), (Circle(np.array([25.0, 45.0]), 2.0),))
    space = world.free_space(1.0)
    for algorithm in ("bi-rrt", "bi-apf-rrt"):
        config = PlannerConfig(algorithm=algorithm)  # type: ignore[arg-type]
        r = plan(space, (5.0, 5.0), (45.0, 5.0), config, np.random.default_rng(0), manual_clock)
        assert r.status is PlanStatus.EXACT and r.iterations == 0
        assert r.path_xy_m.shape == (2, 2)


@pytest.mark.parametrize("mode", ["single", "threshold"])
def test_connect_modes_still_find_paths(u_trap: tuple[Mission, FreeSpace], mode: str) -> None:
    mission, space = u_trap
    r = _plan(mission, space, "bi-apf-rrt", 1, connect_mode=mode)
    _assert_valid_path(r, space, mission.start_xy_m, mission.goal_xy_m)
    greedy = _plan(mission, space, "bi-apf-rrt", 1)
    assert r.iterations >= greedy.iterations or r.connect_steps <= greedy.connect_steps


def test_trace_holds_both_trees_with_the_path_on_them(u_trap: tuple[Mission, FreeSpace]) -> None:
    mission, space = u_trap
    config = dataclasses.replace(mission.planner, algorithm="bi-rrt")
    r = plan(space, mission.start_xy_m, mission.goal_xy_m, config, np.random.default_rng(2), manual_clock,
             trace=True)
    start_tree, goal_tree = r.trees
    np.testing.assert_array_equal(start_tree.nodes_xy_m[0], mission.start_xy_m)
    np.testing.assert_array_equal(goal_tree.nodes_xy_m[0], mission.goal_xy_m)
    assert start_tree.nodes_xy_m.shape[0] + goal_tree.nodes_xy_m.shape[0] == r.nodes
    nodes = np.vstack([start_tree.nodes_xy_m, goal_tree.nodes_xy_m])
    for q in r.path_xy_m:  # every waypoint is a tree node
        assert np.min(np.hypot(*(nodes - q).T)) == 0.0
    edges = start_tree.edges_xy_m()
    assert edges.shape == (start_tree.nodes_xy_m.shape[0] - 1, 2, 2)
    assert all(space.segment_free(a, b) for a, b in edges)


@pytest.mark.parametrize("algorithm", ["apf", "bi-rrt", "bi-apf-rrt"])
def test_start_equal_goal_is_exact_with_nothing_to_fly(u_trap: tuple[Mission, FreeSpace],
                                                      algorithm: PlannerName) -> None:
    from mavformation.planning.pipeline import plan_tape

    mission, space = u_trap
    config = dataclasses.replace(mission.planner, algorithm=algorithm)
    out = plan_tape(space, mission.start_xy_m, mission.start_xy_m, config, np.random.default_rng(0),
                    manual_clock)
    assert out.result.status is PlanStatus.EXACT and out.result.length_m == 0.0
    assert out.tape is None
