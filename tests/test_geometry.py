"""geometry.py against independent brute force: dense boundary samples, winding numbers, scipy hulls."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull, QhullError, cKDTree

from mavformation.errors import GeometryError
from mavformation.geometry import (
    Circle,
    Obstacle,
    Polygon,
    boundary_points,
    convex_hull,
    obstacle_distance,
    point_segment_distance,
    rectangle,
    segment_segment_distance,
    segments_touch,
)
from tests.strategies import circles, obstacles, points, rectangles, star_polygons

SPACING = 0.004  # brute-force boundary sample spacing (m); tolerances below derive from it
TOL = 0.01


def winding_inside(obstacle: Obstacle, pts: np.ndarray) -> np.ndarray:
    """Independent inside test: circle by radius, polygon by the winding number (sum of angles)."""
    if isinstance(obstacle, Circle):
        return np.hypot(*(pts - obstacle.center_xy_m).T) < obstacle.radius_m
    v = obstacle.vertices_xy_m
    a = v[None, :, :] - pts[:, None, :]
    b = np.roll(v, -1, axis=0)[None, :, :] - pts[:, None, :]
    ang = np.arctan2(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0], (a * b).sum(-1))
    return np.abs(ang.sum(axis=1)) > math.pi


def brute_distance(obstacle: Obstacle, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    samples = boundary_points(obstacle, SPACING)
    d, k = cKDTree(samples).query(pts)
    return np.asarray(d), samples[k]


@settings(max_examples=60, deadline=None)
@given(obstacle=obstacles, pts=st.lists(points(), min_size=1, max_size=8))
def test_signed_distance_and_nearest_match_brute_force(obstacle: Obstacle, pts: list[np.ndarray]) -> None:
    p = np.array(pts)
    sd = obstacle.signed_distance(p)
    d_bf, _ = brute_distance(obstacle, p)
    np.testing.assert_allclose(np.abs(sd), d_bf, atol=TOL)
    clear = d_bf > TOL  # away from the boundary, the sign must match the winding number
    np.testing.assert_array_equal((sd < 0)[clear], winding_inside(obstacle, p)[clear])
    near = obstacle.nearest_points(p)
    np.testing.assert_allclose(np.hypot(*(near - p).T), np.abs(sd), atol=1e-9)
    on_boundary, _ = brute_distance(obstacle, near)  # the nearest point lies on the boundary
    assert np.all(on_boundary < TOL)
    np.testing.assert_array_equal(obstacle.contains(p)[clear], (sd <= 0)[clear])


@settings(max_examples=60, deadline=None)
@given(obstacle=obstacles, p=points(), q=points())
def test_signed_distance_is_1_lipschitz(obstacle: Obstacle, p: np.ndarray, q: np.ndarray) -> None:
    sd = obstacle.signed_distance(np.array([p, q]))
    assert abs(sd[0] - sd[1]) <= float(np.hypot(*(p - q))) + 1e-9


@settings(max_examples=60, deadline=None)
@given(obstacle=obstacles, a=points(), b=points())
def test_segment_distance_matches_brute_force(obstacle: Obstacle, a: np.ndarray, b: np.ndarray) -> None:
    n = max(2, math.ceil(float(np.hypot(*(b - a))) / SPACING))
    seg = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    d_bf, _ = brute_distance(obstacle, seg)
    expected = 0.0 if np.any(winding_inside(obstacle, seg)) else float(d_bf.min())
    got = float(obstacle.segment_distance(a, b)[0])
    assert got == pytest.approx(expected, abs=TOL)


def test_concave_polygon_values() -> None:
    # a U opening to +x: the notch point (1, 1) is outside, 1 m from the bottom and top arms
    u = Polygon([[0, 0], [3, 0], [3, 0.5], [0.5, 0.5], [0.5, 1.5], [3, 1.5], [3, 2], [0, 2]])
    np.testing.assert_allclose(u.signed_distance([[1.0, 1.0], [0.25, 1.0], [-1.0, 1.0]]), [0.5, -0.25, 1.0])
    np.testing.assert_allclose(u.nearest_points([[1.0, 0.9]]), [[1.0, 0.5]])
    # a segment inside the notch touches nothing; one across the arm hits it
    assert float(u.segment_distance([1.0, 1.0], [2.5, 1.0])[0]) == pytest.approx(0.5)
    assert float(u.segment_distance([1.0, 1.0], [1.0, -1.0])[0]) == 0.0
    assert u.area_m2 == pytest.approx(6.0 - 2.5)


def test_polygon_is_stored_counter_clockwise_and_validated() -> None:
    cw = Polygon([[0, 0], [0, 1], [1, 1], [1, 0]])
    assert cw.area_m2 == pytest.approx(1.0)
    np.testing.assert_allclose(cw.vertices_xy_m[0], [1, 0])
    closed = Polygon([[0, 0], [1, 0], [1, 1], [0, 0]])
    assert closed.vertices_xy_m.shape == (3, 2)
    bad = {
        "self-intersecting": [[0, 0], [2, 2], [2, 0], [0, 1]],
        "bow tie": [[0, 0], [1, 1], [1, 0], [0, 1]],
        "two vertices": [[0, 0], [1, 1]],
        "zero area": [[0, 0], [1, 0], [2, 0]],
        "non-finite": [[0, 0], [1, 0], [float("nan"), 1]],
        "repeated vertex": [[0, 0], [1, 0], [1, 0], [0, 1]],
        "touching at a vertex": [[0, 0], [2, 0], [1, 1], [2, 2], [0, 2], [1, 1]],
    }
    for name, verts in bad.items():
        with pytest.raises(GeometryError):
            Polygon(np.array(verts, dtype=float))
            pytest.fail(name)
    with pytest.raises(GeometryError):
        Circle([0, 0], 0.0)
    with pytest.raises(GeometryError):
        Circle([0, float("inf")], 1.0)


def test_rotated_rectangle() -> None:
    r = rectangle([1.0, 2.0], (4.0, 2.0), math.pi / 2)  # long side along y after the turn
    x0, y0, x1, y1 = r.bbox
    assert (x0, y0, x1, y1) == pytest.approx((0.0, 0.0, 2.0, 4.0))
    assert r.area_m2 == pytest.approx(8.0)
    assert r.contains([[1.0, 3.9]])[0] and not r.contains([[2.5, 2.0]])[0]
    diamond = rectangle([0, 0], (2.0, 2.0), math.pi / 4)
    assert float(diamond.signed_distance([[2.0, 0.0]])[0]) == pytest.approx(2.0 - math.sqrt(2.0))
    with pytest.raises(GeometryError):
        rectangle([0, 0], (0.0, 1.0))


@settings(max_examples=40, deadline=None)
@given(st.lists(points(), min_size=3, max_size=30))
# near-coincident points (1e-96 apart) once made a far corner look collinear: half the hull was lost
@example([np.array([0.0, 0.5]), np.array([-1.0, 0.0]), np.array([-1.27710469e-96, 0.0]),
          np.array([-4.12185103e-165, 1.0])])
@example([np.array([0.0, 0.0]), np.array([-1.0, 0.0]), np.array([-1.27710469e-96, 0.0]),
          np.array([-4.12185103e-165, 1.0])])
def test_convex_hull_matches_scipy(pts: list[np.ndarray]) -> None:
    p = np.array(pts)
    hull = convex_hull(p)
    try:
        ref = ConvexHull(p)
    except QhullError:  # scipy refuses (near-)degenerate inputs; check collinear output instead
        assert hull.shape[0] <= 2 or abs(Polygon(hull).area_m2) < 1e-6
        return
    if hull.shape[0] < 3:
        assert ref.volume < 1e-9
        return
    assert Polygon(hull).area_m2 == pytest.approx(ref.volume, rel=1e-9, abs=1e-9)
    x, y = hull[:, 0], hull[:, 1]
    assert 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)) > 0  # CCW
    assert set(map(tuple, hull)) <= set(map(tuple, p))


@settings(max_examples=40, deadline=None)
@given(a1=points(), b1=points(), a2=points(), b2=points())
def test_segment_segment_distance_brute_force(a1, b1, a2, b2) -> None:  # type: ignore[no-untyped-def]
    t = np.linspace(0.0, 1.0, 1001)[:, None]
    s1 = a1 + t * (b1 - a1)
    s2 = a2 + t * (b2 - a2)
    bf = float(cKDTree(s2).query(s1)[0].min())
    got = float(segment_segment_distance(a1, b1, a2, b2))
    step = max(float(np.hypot(*(b1 - a1))), float(np.hypot(*(b2 - a2)))) / 1000
    assert got <= bf + 1e-9
    assert got >= bf - step - 1e-9


def test_point_segment_distance_degenerate_segment() -> None:
    assert float(point_segment_distance([3.0, 4.0], [0.0, 0.0], [0.0, 0.0])) == pytest.approx(5.0)
    assert float(point_segment_distance([1.0, 1.0], [0.0, 0.0], [2.0, 0.0])) == pytest.approx(1.0)


@settings(max_examples=40, deadline=None)
@given(first=obstacles, second=st.one_of(circles(), star_polygons(), rectangles()))
def test_obstacle_distance_brute_force(first: Obstacle, second: Obstacle) -> None:
    b1 = boundary_points(first, SPACING)
    b2 = boundary_points(second, SPACING)
    overlap = np.any(winding_inside(first, b2)) or np.any(winding_inside(second, b1))
    expected = 0.0 if overlap else float(cKDTree(b2).query(b1)[0].min())
    assert obstacle_distance(first, second) == pytest.approx(expected, abs=TOL)
    assert obstacle_distance(second, first) == pytest.approx(expected, abs=TOL)


lattice = st.lists(st.integers(-3, 3), min_size=2, max_size=2).map(lambda v: np.array(v, dtype=float))


@settings(max_examples=150, deadline=None)
@given(a1=lattice, b1=lattice, a2=lattice, b2=lattice)
def test_segments_touch_matches_the_distance(a1, b1, a2, b2) -> None:  # type: ignore[no-untyped-def]
    # small integer coordinates: many exact touches, collinear overlaps and degenerate segments
    touch = bool(segments_touch(a1, b1, a2, b2))
    assert touch == (float(segment_segment_distance(a1, b1, a2, b2)) < 1e-9)


def test_convex_hull_drops_a_sliver_vertex_polygon_would_refuse() -> None:
    # found by the property test above: a third point 1.5e-281 m off the line made a "triangle" whose
    # own cross products round to zero, so Polygon(convex_hull(p)) raised
    hull = convex_hull(np.array([[0.0, 0.0], [1.0, 1.0], [1.46529728e-281, 0.0]]))
    assert hull.shape[0] == 2
    np.testing.assert_array_equal(convex_hull(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1e-3]])),
                                  [[0.0, 0.0], [1.0, 0.0], [0.0, 1e-3]])  # a thin real triangle stays
