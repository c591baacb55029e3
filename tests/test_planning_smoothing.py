"""Post-processing properties: tapes stay free, arc length is uniform, certificates are honest."""

from __future__ import annotations

import itertools
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavformation.config import PlannerConfig
from mavformation.geometry import Circle, rectangle
from mavformation.planning import plan
from mavformation.planning.optimal import optimal_path
from mavformation.planning.smoothing import (
    _capsule_clear,
    certified_bspline,
    filleted_polyline,
    polyline_length,
    postprocess,
    raw_distance,
    raw_tape,
    shortcut,
    window_free,
)
from mavformation.tape import PathTape
from mavformation.world import Bounds, FreeSpace, World
from tests.strategies import connected_planning_problems, planning_problems

PLANNER = PlannerConfig(algorithm="bi-rrt", step_m=2.0, max_iterations=3000)


def _clock() -> float:
    return 0.0


def _dense_free(tape: PathTape, space: FreeSpace, tol_m: float = 1e-3) -> bool:
    s = np.append(np.arange(0.0, tape.length_m, 0.05), tape.length_m)
    return bool(space.world.distance(tape.position_at(s)).min() >= space.rho_m - tol_m)


def _solved(problem: tuple[World, float, np.ndarray, np.ndarray], seed: int
            ) -> tuple[FreeSpace, np.ndarray, np.ndarray, np.ndarray]:
    world, rho, start, goal = problem
    space = world.free_space(rho, resolution_m=0.5)
    assert bool(space.point_free(start)[0]) and bool(space.point_free(goal)[0])
    result = plan(space, start, goal, PLANNER, np.random.default_rng(seed), _clock)
    assert result.succeeded, result.status  # a free path exists (the strategy's ring)
    return space, start, goal, result.path_xy_m


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(connected_planning_problems(), st.integers(0, 2**16), st.sampled_from(["approx", "interp", "none"]))
def test_tapes_stay_free_with_uniform_arc_length(problem: tuple[World, float, np.ndarray, np.ndarray],
                                                 seed: int, mode: str) -> None:
    space, start, goal, path = _solved(problem, seed)
    config = PlannerConfig(algorithm="bi-rrt", smoothing=mode)  # type: ignore[arg-type]
    out = postprocess(path, space, config)
    tape = out.tape
    assert _dense_free(tape, space)
    ds = np.diff(tape.s_m)
    assert ds.max() <= config.tape_spacing_m + 1e-12
    np.testing.assert_allclose(ds, ds[0], rtol=1e-9)  # exactly uniform: spacing L / ceil(L / Δs)
    np.testing.assert_allclose(tape.xy_m[0], start, atol=1e-9)
    np.testing.assert_allclose(tape.xy_m[-1], goal, atol=1e-9)
    # the tape's arc length matches the distance along its own samples (spline arc, not parameter)
    assert abs(polyline_length(tape.xy_m) - tape.length_m) <= 1e-3 * tape.length_m + 1e-6
    # smoothing never lengthens the pruned polyline by more than the corner-rounding slack
    assert tape.length_m <= polyline_length(path) + 1e-6
    assert tape.certificate in {"hull", "sampled", "polyline"}
    if mode == "approx" and tape.certificate == "hull":
        curve, _, certified = certified_bspline(out.pruned_xy_m, space, config.control_spacing_m)
        assert certified
        # honest: every window the certificate relied on is free by the world's own exact hull test
        c = curve.c
        assert all(space.hull_free(c[i:i + 4]) for i in range(c.shape[0] - 3))


@settings(max_examples=60, deadline=None)
@given(planning_problems(), st.lists(st.tuples(st.floats(-24, 24), st.floats(-24, 24)), min_size=4,
                                     max_size=4))
def test_fast_window_test_agrees_with_the_exact_hull_test(
        problem: tuple[World, float, np.ndarray, np.ndarray], pts: list[tuple[float, float]]) -> None:
    world, rho, _, _ = problem
    space = world.free_space(rho, resolution_m=0.5)
    c = np.array(pts)
    center = c.mean(axis=0)
    for scale in (1.0, 0.2, 0.05):  # big and small windows, near and far from obstacles
        w = center + scale * (c - center)
        assert window_free(w, space) == space.hull_free(w)
        assert window_free(w[:3], space) == space.hull_free(w[:3])


def test_corner_fillets_are_certified_and_round_the_corner() -> None:
    world = World(Bounds(0.0, 40.0, 0.0, 40.0), (rectangle((20.0, 10.0), (10.0, 10.0)),))
    space = world.free_space(1.0)
    corner = np.array([[5.0, 20.0], [26.5, 16.5], [35.0, 5.0]])
    assert space.segment_free(corner[0], corner[1]) and space.segment_free(corner[1], corner[2])
    rounded = filleted_polyline(corner, space)
    assert rounded.shape[0] > 3  # an arc replaced the corner
    assert polyline_length(rounded) < polyline_length(corner)
    assert all(space.segment_free(a, b) for a, b in itertools.pairwise(rounded))


def test_shortcut_removes_detours_and_keeps_validity() -> None:
    world = World(Bounds(0.0, 50.0, 0.0, 50.0), (Circle(np.array([25.0, 25.0]), 5.0),))
    space = world.free_space(1.0)
    zigzag = np.array([[5.0, 5.0], [10.0, 20.0], [12.0, 8.0], [20.0, 40.0], [40.0, 45.0], [45.0, 45.0]])
    pruned = shortcut(zigzag, space)
    assert pruned.shape[0] < zigzag.shape[0]
    np.testing.assert_array_equal(pruned[0], zigzag[0])
    np.testing.assert_array_equal(pruned[-1], zigzag[-1])
    assert all(space.segment_free(a, b) for a, b in itertools.pairwise(pruned))


def test_raw_tape_is_the_polyline_resampled() -> None:
    world = World(Bounds(0.0, 50.0, 0.0, 50.0), ())
    space = world.free_space(1.0)
    path = np.array([[2.0, 2.0], [2.0, 12.0], [12.0, 12.0]])
    tape = raw_tape(path, space, PlannerConfig())
    assert tape.certificate == "polyline"
    assert math.isclose(tape.length_m, 20.0)
    np.testing.assert_allclose(tape.position_at(10.0), [2.0, 12.0], atol=1e-9)
    np.testing.assert_allclose(tape.clearance_m, math.hypot(50.0, 50.0))  # no obstacles: the diagonal


@settings(max_examples=25, deadline=None)
@given(planning_problems())
def test_raw_distance_matches_the_world(problem: tuple[World, float, np.ndarray, np.ndarray]) -> None:
    world, rho, _, _ = problem
    space = world.free_space(rho, resolution_m=0.5)
    pts = np.random.default_rng(0).uniform(-25.0, 25.0, size=(300, 2))
    expected = np.minimum(world.distance(pts), math.hypot(*world.bounds.size_m))  # finite when no obstacle
    np.testing.assert_array_equal(raw_distance(space, pts), expected)


def test_optimal_reference_is_feasible_and_tight_around_one_circle() -> None:
    # around a single circle the true optimum is known in closed form: tangents + arc
    r, c = 5.0, np.array([25.0, 25.0])
    world = World(Bounds(0.0, 50.0, 0.0, 50.0), (Circle(c, r - 1.0),))
    space = world.free_space(1.0)
    start, goal = np.array([5.0, 25.0]), np.array([45.0, 25.0])
    ref = optimal_path(space, start, goal)
    d = 20.0
    tangent = math.sqrt(d * d - r * r)
    arc = r * (math.pi - 2.0 * math.acos(r / d))
    exact = 2.0 * tangent + arc
    assert exact <= ref.length_m <= exact * 1.001
    assert all(space.segment_free(a, b) for a, b in itertools.pairwise(ref.path_xy_m))


@settings(max_examples=60, deadline=None)
@given(planning_problems(), st.tuples(st.floats(-24, 24), st.floats(-24, 24), st.floats(-24, 24),
                                      st.floats(-24, 24)), st.floats(0.0, 4.0))
def test_traced_capsule_test_agrees_with_the_exact_one(problem: tuple[World, float, np.ndarray, np.ndarray],
                                                       seg: tuple[float, float, float, float],
                                                       r: float) -> None:
    world, rho, _, _ = problem
    space = world.free_space(rho, resolution_m=0.5)
    assert _capsule_clear(space, seg, r) == space.scalar.segment_clear(*seg, rho + r)
