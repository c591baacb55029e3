"""Shared Hypothesis strategies (append new ones; keep each one small and documented)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st

from mavformation.geometry import Circle, Obstacle, Polygon, rectangle
from mavformation.world import Bounds, World

# ---- geometry and world (H1) ---------------------------------------------------------------------

coordinate = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False, allow_infinity=False)


@st.composite
def points(draw: st.DrawFn, lo: float = -20.0, hi: float = 20.0) -> np.ndarray:
    """A single (2,) point with coordinates in [lo, hi]."""
    xy = st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False)
    return np.array([draw(xy), draw(xy)])


@st.composite
def circles(draw: st.DrawFn) -> Circle:
    return Circle(draw(points(-10.0, 10.0)), draw(st.floats(min_value=0.2, max_value=6.0)))


@st.composite
def star_polygons(draw: st.DrawFn) -> Polygon:
    """A star-shaped (often concave) simple polygon around a centre, radii in [0.3, 1] * R."""
    n = draw(st.integers(min_value=4, max_value=9))
    center = draw(points(-8.0, 8.0))
    big_r = draw(st.floats(min_value=1.0, max_value=7.0))
    # one vertex per sector of 2π/n: consecutive angles differ by < π, so the ring is star-shaped
    jitter = draw(st.lists(st.floats(min_value=0.25, max_value=0.75), min_size=n, max_size=n))
    radii = draw(st.lists(st.floats(min_value=0.3, max_value=1.0), min_size=n, max_size=n))
    ang = (np.arange(n) + np.array(jitter)) * (2.0 * math.pi / n)
    rad = big_r * np.array(radii)
    return Polygon(center + rad[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1))


@st.composite
def rectangles(draw: st.DrawFn) -> Polygon:
    side = st.floats(min_value=0.3, max_value=10.0)
    return rectangle(draw(points(-8.0, 8.0)), (draw(side), draw(side)),
                     draw(st.floats(min_value=-math.pi, max_value=math.pi)))


obstacles: st.SearchStrategy[Obstacle] = st.one_of(circles(), star_polygons(), rectangles())


@st.composite
def worlds(draw: st.DrawFn, max_obstacles: int = 4) -> World:
    """A 50 x 50 m world centred on the origin with 0..max_obstacles obstacles (overlaps allowed)."""
    obs = draw(st.lists(obstacles, min_size=0, max_size=max_obstacles))
    return World(Bounds(-25.0, 25.0, -25.0, 25.0), tuple(obs))


# ---- formation (H3) ------------------------------------------------------------------------------


@st.composite
def affine_maps(draw: st.DrawFn, invertible: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(A (2, 2), b (2,)): a planar affine map; with `invertible` |det A| >= 0.05 and cond(A) < 100."""
    entry = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False, allow_infinity=False)
    A = np.array([[draw(entry), draw(entry)], [draw(entry), draw(entry)]])
    b = np.array([draw(coordinate), draw(coordinate)])
    if invertible:
        from hypothesis import assume

        assume(abs(np.linalg.det(A)) >= 0.05 and np.linalg.cond(A) < 100.0)
    return A, b


# ---- planning (H2) -------------------------------------------------------------------------------


@st.composite
def planning_problems(draw: st.DrawFn) -> tuple[World, float, np.ndarray, np.ndarray]:
    """(world, rho_m, start, goal): a `worlds()` world, an inflation in [0.1, 1.5] m and two far-apart
    corner-region points (not checked for freedom: callers `assume` what they need)."""
    world = draw(worlds(max_obstacles=5))
    rho = draw(st.floats(min_value=0.1, max_value=1.5))
    corner = st.floats(min_value=14.0, max_value=22.0)
    start = np.array([-draw(corner), -draw(corner)])
    goal = np.array([draw(corner), draw(corner)])
    return world, rho, start, goal


# every obstacle of `worlds()` lies within 16 m of the origin (circle centres +-10 m, radius <= 6 m; the
# polygons reach less far), so with an inflation <= 1.5 m the ring 17.5 m < |x| or |y| < 25 m is free
FREE_RING_M = 17.5


@st.composite
def connected_planning_problems(draw: st.DrawFn) -> tuple[World, float, np.ndarray, np.ndarray]:
    """Like `planning_problems`, with start and goal in the always-free ring along the bounds: both are
    free and joined by a free path by construction, so a complete planner must find one."""
    world = draw(worlds(max_obstacles=5))
    rho = draw(st.floats(min_value=0.1, max_value=1.5))
    corner = st.floats(min_value=FREE_RING_M, max_value=22.0)
    return world, rho, np.array([-draw(corner), -draw(corner)]), np.array([draw(corner), draw(corner)])


@st.composite
def formation_points(draw: st.DrawFn, min_count: int = 4, max_count: int = 30) -> np.ndarray:
    """(N, 2) formation positions in a 40 x 40 m square, every pair >= 1 m apart (as d_sep keeps them),
    spanning the plane."""
    from hypothesis import assume

    n = draw(st.integers(min_value=min_count, max_value=max_count))
    xy = st.floats(min_value=0.0, max_value=40.0, allow_nan=False, allow_infinity=False)
    pts = np.array([[draw(xy), draw(xy)] for _ in range(n)])
    dist = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(n) * 1e9
    assume(float(dist.min()) >= 1.0)
    lifted = np.hstack([pts, np.ones((n, 1))])
    assume(np.linalg.svd(lifted, compute_uv=False)[-1] > 1.0)  # well away from collinear
    return pts
