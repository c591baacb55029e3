"""world.py: World distances, rays and hulls against brute force; FreeSpace's fast paths against exact."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavformation.errors import GeometryError
from mavformation.geometry import Circle, Polygon, boundary_points, rectangle
from mavformation.world import Bounds, FreeSpace, World
from tests.strategies import points, worlds

RHO = 1.0


def two_obstacle_world() -> World:
    return World(Bounds(-10.0, 10.0, -10.0, 10.0),
                 (Circle([0.0, 0.0], 1.0), rectangle([5.0, 0.0], (2.0, 4.0), 0.3)))


def test_bounds() -> None:
    b = Bounds(0.0, 10.0, -5.0, 5.0)
    s = b.shrink(1.0)
    assert (s.xmin, s.xmax, s.ymin, s.ymax) == (1.0, 9.0, -4.0, 4.0)
    np.testing.assert_array_equal(b.contains([[0.0, 0.0], [10.5, 0.0]]), [True, False])
    np.testing.assert_allclose(b.distance_to_boundary([[1.0, 0.0], [5.0, 4.0], [-1.0, 0.0]]),
                               [1.0, 1.0, -1.0])
    with pytest.raises(GeometryError):
        b.shrink(5.0)
    with pytest.raises(GeometryError):
        Bounds(0.0, float("nan"), 0.0, 1.0)


def test_world_distance_nearest_and_per_obstacle() -> None:
    w = two_obstacle_world()
    p = np.array([[-3.0, 0.0], [0.0, 0.5], [8.0, 0.0]])
    d, near, idx = w.nearest(p)
    np.testing.assert_allclose(d[:2], [2.0, 0.0])
    np.testing.assert_allclose(near[0], [-1.0, 0.0])
    np.testing.assert_array_equal(idx, [0, 0, 1])
    np.testing.assert_allclose(w.distance(p), d)
    assert w.signed_distance(p)[1] == pytest.approx(-0.5)
    dists, nears = w.obstacle_distances([-3.0, 0.0])
    assert dists.shape == (2,) and nears.shape == (2, 2)
    assert dists[0] == pytest.approx(2.0)
    assert dists[1] == pytest.approx(float(w.obstacles[1].signed_distance([[-3.0, 0.0]])[0]))
    empty = World(Bounds(0, 1, 0, 1))
    assert np.isinf(empty.distance([[0.5, 0.5]])[0])
    assert empty.nearest([[0.5, 0.5]])[2][0] == -1
    more = w.with_obstacles([Circle([-5.0, -5.0], 1.0)])
    assert len(more.obstacles) == 3 and len(w.obstacles) == 2


@settings(max_examples=30, deadline=None)
@given(world=worlds(), o=points(), angle=st.floats(min_value=-math.pi, max_value=math.pi))
def test_ray_distance_matches_marching(world: World, o: np.ndarray, angle: float) -> None:
    u = np.array([math.cos(angle), math.sin(angle)])
    got = float(world.ray_distance(o[None], u[None], 20.0)[0])
    # independent check by marching in 1 mm steps: everything before the hit is free ...
    t = np.arange(0.0, max(0.0, got - 2e-3), 1e-3)
    pts = o + t[:, None] * u
    assert np.all(world.distance(pts) > 0.0) and np.all(world.bounds.contains(pts))
    # ... and the hit point lies on an obstacle or bounds boundary (or the cap was reached)
    hit = o + got * u
    on_obstacle = float(world.distance(hit)[0]) <= 1e-6
    on_bounds = abs(float(world.bounds.distance_to_boundary(hit)[0])) <= 1e-6
    assert on_obstacle or on_bounds or got == 20.0


def test_ray_distance_cases() -> None:
    w = two_obstacle_world()
    o = np.array([[-5.0, 0.0], [0.0, 5.0], [0.0, 0.0], [-5.0, 0.0]])
    u = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, -1.0]])
    np.testing.assert_allclose(w.ray_distance(o, u, 20.0), [4.0, 5.0, 0.0, 10.0])
    np.testing.assert_allclose(w.ray_distance(o, u, 3.0), [3.0, 3.0, 0.0, 3.0])
    # a ray along a rectangle edge counts it as a hit at the edge's start
    box = World(Bounds(-10, 10, -10, 10), (rectangle([2.0, 1.0], (2.0, 2.0)),))
    assert float(box.ray_distance([[-5.0, 0.0]], [[1.0, 0.0]], 20.0)[0]) == pytest.approx(6.0)


def brute_hull_distance(world: World, hull_pts: np.ndarray) -> float:
    poly = Polygon(hull_pts)
    inner = [boundary_points(o, 0.005) for o in world.obstacles]
    if any(np.any(poly.contains(s)) for s in inner):
        return 0.0
    edge = boundary_points(poly, 0.005)
    return float(world.distance(edge).min()) if world.obstacles else math.inf


@settings(max_examples=30, deadline=None)
@given(world=worlds(), c=points(-15, 15), size=st.floats(0.5, 12.0), angle=st.floats(0.0, math.pi))
def test_polygon_distance_matches_brute_force(world: World, c: np.ndarray, size: float, angle: float) -> None:
    hull = rectangle(c, (size, size / 2), angle).vertices_xy_m
    expected = brute_hull_distance(world, hull)
    got = world.polygon_distance(hull)
    assert got == pytest.approx(expected, abs=1e-2)


def test_polygon_distance_obstacle_inside_hull_is_zero() -> None:
    w = World(Bounds(-20, 20, -20, 20), (Circle([0.0, 0.0], 0.5), rectangle([0, 0], (1, 1))))
    big = np.array([[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0], [0.0, 4.0]])
    assert w.polygon_distance(big) == 0.0
    assert w.polygon_distance([[3.0, -1.0], [3.0, 1.0]]) == pytest.approx(2.5)  # a 2-point hull
    assert w.polygon_distance([[3.0, 0.0]]) == pytest.approx(2.5)  # a 1-point hull


def random_segments(fs: FreeSpace, rng: np.random.Generator, n: int, length: float) -> tuple[np.ndarray, ...]:
    a = fs.sample(rng, n)
    ang = rng.uniform(0.0, 2.0 * math.pi, n)
    return a, a + rng.uniform(0.0, length, n)[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)


@settings(max_examples=15, deadline=None)
@given(world=worlds(max_obstacles=5), seed=st.integers(0, 2**32 - 1))
def test_segment_free_agrees_with_exact_and_dense_sampling(world: World, seed: int) -> None:
    fs = world.free_space(RHO)
    rng = np.random.default_rng(seed)
    a, b = random_segments(fs, rng, 100, 15.0)
    exact = fs.segments_free(a, b)
    fast = np.array([fs.segment_free_xy(*p, *q) for p, q in zip(a.tolist(), b.tolist(), strict=True)])
    np.testing.assert_array_equal(fast, exact)
    np.testing.assert_array_equal([fs.segment_free(p, q) for p, q in zip(a, b, strict=True)], exact)
    # independent: 1 cm samples; clearly free / clearly blocked segments must be classified so
    for p, q, ok in zip(a, b, exact, strict=True):
        n = max(2, math.ceil(float(np.hypot(*(q - p))) / 0.01))
        s = p + np.linspace(0.0, 1.0, n)[:, None] * (q - p)
        d = world.distance(s)
        inside = bool(np.all(fs.bounds.contains(s)))
        if inside and d.min() > RHO + 0.01:
            assert ok
        if not inside or d.min() < RHO - 0.01:
            assert not ok


@settings(max_examples=25, deadline=None)
@given(world=worlds(), pts=st.lists(points(-25, 25), min_size=1, max_size=20))
def test_grid_bound_and_scalar_paths_agree_with_exact(world: World, pts: list[np.ndarray]) -> None:
    fs = world.free_space(RHO)
    p = np.array(pts)
    exact = fs.clearance(p)
    assert np.all(fs.lower_clearance(p) <= np.minimum(exact, fs.clearance_cap_m) + 1e-12)
    for k, (x, y) in enumerate(p.tolist()):
        assert fs.clearance_lb_xy(x, y) <= exact[k] + 1e-12
        assert fs.clearance_xy(x, y) == pytest.approx(min(exact[k], fs.clearance_cap_m), abs=1e-9)
        assert fs.point_free_xy(x, y) == bool(fs.point_free(p[k])[0])
        near = fs.obstacles_near_xy(x, y, 4.0)
        dists, nearest = world.obstacle_distances(p[k])
        assert sorted(i for i, *_ in near) == [i for i in range(len(dists)) if dists[i] < 4.0]
        for i, d, qx, qy in near:
            assert d == pytest.approx(dists[i], abs=1e-9)
            assert (qx, qy) == pytest.approx(tuple(nearest[i]), abs=1e-9)


def test_free_space_basics_and_counter() -> None:
    w = two_obstacle_world()
    fs = w.free_space(RHO)
    assert (fs.bounds.xmin, fs.bounds.xmax) == (-9.0, 9.0)
    assert fs.rho_m == RHO and fs.world is w
    before = fs.checks
    assert fs.point_free([[-3.0, 0.0], [-1.5, 0.0], [-9.5, 0.0]]).tolist() == [True, False, False]
    assert fs.segment_free_xy(-5.0, -5.0, -5.0, 5.0)
    assert not fs.segment_free_xy(-5.0, 0.0, 5.0, 0.0)
    assert not fs.segment_free_xy(-5.0, 0.0, -9.5, 0.0)  # leaves the shrunk bounds
    assert fs.segment_free_xy(-2.0, 3.0, -2.0, 3.0)  # a degenerate segment is a point
    assert fs.checks == before + 7
    # the segment passing exactly rho above the circle is free, a hair closer is not
    assert fs.segment_free_xy(-3.0, 2.0, 2.0, 2.0)
    assert not fs.segment_free_xy(-3.0, 1.999, 2.0, 1.999)
    assert fs.clearance([[-3.0, 0.0]])[0] == pytest.approx(1.0)
    pts = fs.sample(np.random.default_rng(1), 500)
    assert np.all(fs.bounds.contains(pts))
    with pytest.raises(GeometryError):
        w.free_space(-1.0)


def test_hull_free() -> None:
    fs = two_obstacle_world().free_space(RHO)
    assert fs.hull_free(np.array([[-8.0, -8.0], [-4.0, -8.0], [-4.0, -4.0]]))
    assert not fs.hull_free(np.array([[-3.0, -3.0], [3.0, -3.0], [0.0, -1.5]]))  # circle's wall too close
    assert fs.hull_free(np.array([[-3.0, -3.0], [-3.0, 3.0], [-2.0, 0.0]]))  # exactly rho away: free
    assert not fs.hull_free(np.array([[-3.0, -3.0], [-3.0, 3.0], [-1.9, 0.0]]))  # 0.9 m away
    assert not fs.hull_free(np.array([[-8.0, -8.0], [-9.5, -8.0], [-8.0, -7.0]]))  # outside the bounds
    enclosing = np.array([[-3.0, -3.0], [3.0, -3.0], [3.0, 3.0], [-3.0, 3.0]])
    assert not fs.hull_free(enclosing)  # the circle lies inside the hull


def test_corridor_ring_world_is_handled() -> None:
    # a ring obstacle as two concave pieces sharing the cut edges: the free room is inside
    outer = [[0, 0], [10, 0], [10, 10], [0, 10]]
    room = [[3, 3], [7, 3], [7, 7], [3, 7]]
    lower = Polygon([outer[0], outer[1], outer[2], room[2], room[1], room[0]])
    upper = Polygon([outer[0], room[0], room[3], room[2], outer[2], outer[3]])
    w = World(Bounds(0, 10, 0, 10), (lower, upper))
    fs = w.free_space(0.5)
    assert fs.point_free_xy(5.0, 5.0) and not fs.point_free_xy(1.0, 1.0) and not fs.point_free_xy(5.0, 1.0)
    assert fs.segment_free_xy(4.0, 4.0, 6.0, 6.0)
    assert not fs.segment_free_xy(4.0, 4.0, 6.0, 9.0)
    assert float(w.ray_distance([[5.0, 5.0]], [[1.0, 0.0]], 20.0)[0]) == pytest.approx(2.0)


@settings(max_examples=20, deadline=None)
@given(world=worlds(max_obstacles=5))
def test_grid_nodes_store_the_exact_capped_distance(world: World) -> None:
    g = world.free_space(RHO, resolution_m=0.5).grid
    gx, gy = np.meshgrid(g.x0 + g.h * np.arange(g.nx), g.y0 + g.h * np.arange(g.ny))
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    exact = np.minimum(world.distance(pts), g.cap_m).reshape(g.ny, g.nx)
    np.testing.assert_allclose(g.array, exact, atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(world=worlds(max_obstacles=5), seed=st.integers(0, 2**32 - 1))
def test_hull_free_agrees_with_the_exact_polygon_distance(world: World, seed: int) -> None:
    fs = world.free_space(RHO)
    rng = np.random.default_rng(seed)
    for _ in range(40):
        k = int(rng.integers(1, 8))
        spread = float(rng.uniform(0.0, 12.0))
        pts = fs.sample(rng, 1) + rng.uniform(-spread, spread, (k, 2))
        exact = bool(np.all(fs.bounds.contains(pts))) and world.polygon_distance(pts) >= RHO
        assert fs.hull_free(pts) == exact


def test_scalar_queries_next_to_and_deep_inside_huge_polygons() -> None:
    # 25 m thick walls around a 10 x 10 m room: bucket cells deep inside the walls have no local edges
    outer = [[0, 0], [60, 0], [60, 60], [0, 60]]
    room = [[25, 25], [35, 25], [35, 35], [25, 35]]
    lower = Polygon([outer[0], outer[1], outer[2], room[2], room[1], room[0]])
    upper = Polygon([outer[0], room[0], room[3], room[2], outer[2], outer[3]])
    world = World(Bounds(0, 60, 0, 60), (lower, upper))
    fs = world.free_space(RHO)
    pts = np.random.default_rng(5).uniform(0.0, 60.0, (1500, 2))
    exact = fs.clearance(pts)
    dists = np.stack([np.maximum(o.signed_distance(pts), 0.0) for o in world.obstacles], axis=1)
    for k, (x, y) in enumerate(pts.tolist()):
        assert fs.clearance_xy(x, y) == pytest.approx(min(exact[k], fs.clearance_cap_m), abs=1e-9)
        assert fs.point_free_xy(x, y) == bool(fs.point_free(pts[k])[0])
        near = {i: d for i, d, _, _ in fs.obstacles_near_xy(x, y, 5.0)}
        assert sorted(near) == [i for i in range(2) if dists[k, i] < 5.0]
        for i, d in near.items():
            assert d == pytest.approx(dists[k, i], abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(worlds(max_obstacles=6), st.integers(0, 2**31 - 1))
def test_culled_distance_equals_the_minimum_over_every_obstacle(world: World, seed: int) -> None:
    pts = np.random.default_rng(seed).uniform(-30.0, 30.0, size=(400, 2))
    brute = np.full(pts.shape[0], np.inf)
    for o in world.obstacles:
        brute = np.minimum(brute, np.maximum(o.signed_distance(pts), 0.0))
    np.testing.assert_array_equal(world.distance(pts), brute)
    for o in world.obstacles:  # one pass for distance and nearest point, the same numbers as two
        d, near = o.distance_and_nearest(pts)
        np.testing.assert_array_equal(d, np.maximum(o.signed_distance(pts), 0.0))
        np.testing.assert_array_equal(near, o.nearest_points(pts))
