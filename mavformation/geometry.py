"""Exact planar geometry in numpy: circles, simple (possibly concave) polygons and segment distances.

Core frame: x east, y north, metres. Every function is vectorized over rows of (N, 2) arrays; the
shapes are value types, validated on construction (a bad shape raises GeometryError). This replaces
shapely for the planner's world model (docs/algorithms.md §1): distances are exact up to floating point,
with no boundary discretisation (a circle is a true circle, not a 64-gon).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mavformation.errors import GeometryError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
BBox = tuple[float, float, float, float]

# Rows of points x edges evaluated per numpy pass: bounds the temporaries to a few MB.
_CHUNK_ELEMENTS = 1 << 19


def as_points(points: ArrayLike, name: str = "points") -> FloatArray:
    """(N, 2) float64 view/copy of `points`; a single (2,) point becomes (1, 2)."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == 2:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise GeometryError(f"{name}: expected shape (N, 2), got {arr.shape}")
    return arr


def _cross(o: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """z of (a - o) x (b - o), broadcast over leading axes: > 0 when o, a, b turn counter-clockwise."""
    return np.asarray((a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1])
                      - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0]))


def closest_on_segment(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Closest point of segment [a, b] to p, broadcast over leading axes (..., 2)."""
    ab = b - a
    denom = np.einsum("...i,...i->...", ab, ab)
    num = np.einsum("...i,...i->...", p - a, ab)
    t = np.clip(np.divide(num, denom, out=np.zeros(np.broadcast(num, denom).shape), where=denom > 0.0),
                0.0, 1.0)
    return np.asarray(a + t[..., None] * ab)


def point_segment_distance(p: ArrayLike, a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Distance from p to segment [a, b]; all (..., 2), broadcast. Zero-length segments are points."""
    pp = np.asarray(p, dtype=np.float64)
    q = closest_on_segment(pp, np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    return np.asarray(np.hypot(pp[..., 0] - q[..., 0], pp[..., 1] - q[..., 1]))


def segments_cross(a1: FloatArray, b1: FloatArray, a2: FloatArray, b2: FloatArray) -> BoolArray:
    """True where the two segments cross properly (interiors meet at one point), broadcast.

    Touching and collinear contacts are not reported here: they have an endpoint at distance 0 from
    the other segment, which `segment_segment_distance` finds through its endpoint distances.
    """
    o1 = np.sign(_cross(a1, b1, a2))
    o2 = np.sign(_cross(a1, b1, b2))
    o3 = np.sign(_cross(a2, b2, a1))
    o4 = np.sign(_cross(a2, b2, b1))
    return np.asarray((o1 * o2 < 0) & (o3 * o4 < 0))


def segment_segment_distance(a1: ArrayLike, b1: ArrayLike, a2: ArrayLike, b2: ArrayLike) -> FloatArray:
    """Exact distance between segments [a1, b1] and [a2, b2] (0 if they intersect); (..., 2), broadcast."""
    p1, q1 = np.asarray(a1, dtype=np.float64), np.asarray(b1, dtype=np.float64)
    p2, q2 = np.asarray(a2, dtype=np.float64), np.asarray(b2, dtype=np.float64)
    d = np.minimum(np.minimum(point_segment_distance(p1, p2, q2), point_segment_distance(q1, p2, q2)),
                   np.minimum(point_segment_distance(p2, p1, q1), point_segment_distance(q2, p1, q1)))
    return np.asarray(np.where(segments_cross(p1, q1, p2, q2), 0.0, d))


def signed_area(vertices: FloatArray) -> float:
    """Shoelace area of a closed vertex ring (> 0 for counter-clockwise)."""
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


_HULL_FLAT_EPS_M = 1e-9  # a hull vertex this close to the line through its neighbours is dropped


def convex_hull(points: ArrayLike) -> FloatArray:
    """Convex hull vertices (k, 2), counter-clockwise, collinear points dropped (monotone chain).

    Degenerate inputs give k = 1 (all points equal) or k = 2 (all collinear). The chain itself is exact;
    then every vertex within _HULL_FLAT_EPS_M of the segment joining its two neighbours is dropped, since
    such a sliver is one `Polygon` rightly refuses (its own cross products can round to exactly zero).
    The test is a distance, not a cross product: near-coincident points make a tiny base whose cross
    products are tiny however far the third point lies, and dropping on them would cut real corners.
    """
    pts = [(float(x), float(y)) for x, y in as_points(points).tolist()]
    hull = np.array(convex_hull_xy(pts), dtype=np.float64).reshape(-1, 2)
    while hull.shape[0] >= 3:
        # each vertex's distance to the segment joining its neighbours (to the neighbour itself when the
        # two coincide), so a near-coincident vertex goes too
        height = point_segment_distance(hull, np.roll(hull, 1, axis=0), np.roll(hull, -1, axis=0))
        flat = np.flatnonzero(height <= _HULL_FLAT_EPS_M)
        if flat.size == 0:
            break
        hull = np.delete(hull, flat[0], axis=0)
    if hull.shape[0] == 2 and math.dist(*hull.tolist()) <= _HULL_FLAT_EPS_M:
        hull = hull[:1]
    return hull


def convex_hull_xy(points: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """The exact monotone chain in plain floats (cheap for the few points of a hot-loop hull): CCW, only
    exactly collinear points dropped, so the hull of a certificate contains every input point."""
    pts = sorted(set(points))
    if len(pts) <= 2:
        return pts

    def chain(seq: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for px, py in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (py - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (px - out[-2][0])) <= 0.0:
                out.pop()
            out.append((px, py))
        return out

    return chain(pts)[:-1] + chain(pts[::-1])[:-1]


def _ring_edges(vertices: FloatArray) -> tuple[FloatArray, FloatArray]:
    return vertices, np.roll(vertices, -1, axis=0)


def row_chunks(n_rows: int, n_cols: int) -> list[slice]:
    """Row slices of an (n_rows x n_cols) evaluation that bound its temporaries to a few MB each."""
    step = max(1, _CHUNK_ELEMENTS // max(1, n_cols))
    return [slice(i, min(i + step, n_rows)) for i in range(0, n_rows, step)]


def ring_contains(points: FloatArray, edge_a: FloatArray, edge_b: FloatArray) -> BoolArray:
    """Crossing-number point-in-polygon for a closed ring given as edges (E, 2) -> (N,) bool.

    Points exactly on the boundary may come out either way; callers that need a closed set also test
    the boundary distance.
    """
    out = np.zeros(points.shape[0], dtype=bool)
    for sl in row_chunks(points.shape[0], edge_a.shape[0]):
        px, py = points[sl, 0:1], points[sl, 1:2]
        ay, by = edge_a[None, :, 1], edge_b[None, :, 1]
        straddle = (ay > py) != (by > py)
        dy = np.where(straddle, by - ay, 1.0)
        x_cross = edge_a[None, :, 0] + (py - ay) * (edge_b[None, :, 0] - edge_a[None, :, 0]) / dy
        out[sl] = (np.count_nonzero(straddle & (px < x_cross), axis=1) % 2) == 1
    return out


def _nearest_on_edges(points: FloatArray, edge_a: FloatArray, edge_b: FloatArray
                      ) -> tuple[FloatArray, FloatArray]:
    """Distance (N,) to the nearest of E edges and that nearest point (N, 2)."""
    dist = np.empty(points.shape[0])
    near = np.empty((points.shape[0], 2))
    for sl in row_chunks(points.shape[0], edge_a.shape[0]):
        p = points[sl, None, :]
        q = closest_on_segment(p, edge_a[None], edge_b[None])
        d = np.hypot(p[..., 0] - q[..., 0], p[..., 1] - q[..., 1])
        k = np.argmin(d, axis=1)
        rows = np.arange(d.shape[0])
        dist[sl] = d[rows, k]
        near[sl] = q[rows, k]
    return dist, near


def segments_to_edges_distance(a: FloatArray, b: FloatArray, edge_a: FloatArray, edge_b: FloatArray
                               ) -> FloatArray:
    """Distance (N,) from each segment [a_i, b_i] to the nearest of E edges (0 on contact)."""
    out = np.empty(a.shape[0])
    for sl in row_chunks(a.shape[0], edge_a.shape[0]):
        d = segment_segment_distance(a[sl, None, :], b[sl, None, :], edge_a[None], edge_b[None])
        out[sl] = d.min(axis=1)
    return out


def _validated_center(center_xy_m: ArrayLike) -> FloatArray:
    c = np.array(center_xy_m, dtype=np.float64).reshape(-1)
    if c.shape != (2,) or not np.all(np.isfinite(c)):
        raise GeometryError(f"circle center: expected a finite [x, y] (got {center_xy_m!r})")
    c.setflags(write=False)
    return c


@dataclass(frozen=True, slots=True, eq=False)
class Circle:
    """A disk: center_xy_m (2,), radius_m > 0."""

    center_xy_m: FloatArray
    radius_m: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_xy_m", _validated_center(self.center_xy_m))
        r = float(self.radius_m)
        if not (math.isfinite(r) and r > 0.0):
            raise GeometryError(f"circle radius_m: must be finite and > 0 (got {self.radius_m!r})")
        object.__setattr__(self, "radius_m", r)

    @property
    def bbox(self) -> BBox:
        cx, cy = float(self.center_xy_m[0]), float(self.center_xy_m[1])
        r = self.radius_m
        return (cx - r, cy - r, cx + r, cy + r)

    @property
    def area_m2(self) -> float:
        return math.pi * self.radius_m**2

    def signed_distance(self, points: ArrayLike) -> FloatArray:
        p = as_points(points)
        return np.asarray(np.hypot(p[:, 0] - self.center_xy_m[0], p[:, 1] - self.center_xy_m[1])
                          - self.radius_m)

    def contains(self, points: ArrayLike) -> BoolArray:
        return np.asarray(self.signed_distance(points) <= 0.0)

    def nearest_points(self, points: ArrayLike) -> FloatArray:
        p = as_points(points)
        v = p - self.center_xy_m
        n = np.hypot(v[:, 0], v[:, 1])
        # the centre is equidistant from the whole circle: pick the +x point
        unit = np.where(n[:, None] > 0.0, v / np.where(n > 0.0, n, 1.0)[:, None], np.array([1.0, 0.0]))
        return np.asarray(self.center_xy_m + self.radius_m * unit)

    def segment_distance(self, a: ArrayLike, b: ArrayLike) -> FloatArray:
        pa, pb = as_points(a, "a"), as_points(b, "b")
        d = point_segment_distance(self.center_xy_m, pa, pb) - self.radius_m
        return np.asarray(np.maximum(d, 0.0))

    def distance_and_nearest(self, points: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(distance (N,), 0 inside; nearest boundary point (N, 2)) in one pass."""
        return np.asarray(np.maximum(self.signed_distance(points), 0.0)), self.nearest_points(points)


def segments_touch(a1: FloatArray, b1: FloatArray, a2: FloatArray, b2: FloatArray) -> BoolArray:
    """True where two segments share at least one point (crossing, touching or collinear overlap)."""
    o1, o2 = np.sign(_cross(a1, b1, a2)), np.sign(_cross(a1, b1, b2))
    o3, o4 = np.sign(_cross(a2, b2, a1)), np.sign(_cross(a2, b2, b1))
    general = (o1 * o2 <= 0) & (o3 * o4 <= 0)
    collinear = (o1 == 0) & (o2 == 0) & (o3 == 0) & (o4 == 0)
    # all four points on one line (or a degenerate segment on the other's line): meet iff boxes overlap
    lo1, hi1 = np.minimum(a1, b1), np.maximum(a1, b1)
    lo2, hi2 = np.minimum(a2, b2), np.maximum(a2, b2)
    overlap = np.all((lo1 <= hi2) & (lo2 <= hi1), axis=-1)
    return np.asarray(np.where(collinear, overlap, general))


def _check_simple(v: FloatArray) -> None:
    n = v.shape[0]
    a, b = _ring_edges(v)
    if np.any(np.all(a == b, axis=1)):
        raise GeometryError("polygon: repeated consecutive vertex (zero-length edge)")
    # adjacent edges i, i+1 must not fold back onto each other
    nxt_b = np.roll(b, -1, axis=0)
    # collinear consecutive edges that turn back: the middle vertex b is not between a and nxt_b
    back = np.einsum("ij,ij->i", a - b, nxt_b - b) > 0.0
    fold = (_cross(a, b, nxt_b) == 0.0) & back
    if np.any(fold):
        raise GeometryError(f"polygon: edges {int(np.argmax(fold))} and {(int(np.argmax(fold)) + 1) % n}"
                            " fold back onto each other")
    i, j = np.triu_indices(n, k=2)
    keep = ~((i == 0) & (j == n - 1))  # first and last edge are adjacent
    i, j = i[keep], j[keep]
    if i.size:
        meet = segments_touch(a[i], b[i], a[j], b[j])
        if np.any(meet):
            k = int(np.argmax(meet))
            raise GeometryError(f"polygon: self-intersecting (edges {int(i[k])} and {int(j[k])} meet)")


@dataclass(frozen=True, slots=True, eq=False)
class Polygon:
    """A simple polygon (concave allowed, no holes): vertices_xy_m (V, 2), stored counter-clockwise."""

    vertices_xy_m: FloatArray
    _edge_a: FloatArray = field(init=False, repr=False)
    _edge_b: FloatArray = field(init=False, repr=False)
    _bbox: BBox = field(init=False, repr=False)

    def __post_init__(self) -> None:
        try:
            v = np.array(self.vertices_xy_m, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise GeometryError(f"polygon vertices: not a list of [x, y] ({exc})") from exc
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
            raise GeometryError(f"polygon vertices: expected >= 3 rows of [x, y] (got shape {v.shape})")
        if not np.all(np.isfinite(v)):
            raise GeometryError("polygon vertices: non-finite coordinate")
        if np.all(v[0] == v[-1]) and v.shape[0] > 3:
            v = v[:-1]  # tolerate an explicitly closed ring
        _check_simple(v)
        area = signed_area(v)
        if area == 0.0:
            raise GeometryError("polygon: zero area")
        if area < 0.0:
            v = v[::-1].copy()
        v.setflags(write=False)
        a, b = _ring_edges(v)
        b = np.array(b)
        b.setflags(write=False)
        object.__setattr__(self, "vertices_xy_m", v)
        object.__setattr__(self, "_edge_a", a)
        object.__setattr__(self, "_edge_b", b)
        lo, hi = v.min(axis=0), v.max(axis=0)
        object.__setattr__(self, "_bbox", (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])))

    @property
    def bbox(self) -> BBox:
        return self._bbox

    @property
    def edges(self) -> tuple[FloatArray, FloatArray]:
        """Edge start and end points, (V, 2) each, counter-clockwise."""
        return self._edge_a, self._edge_b

    @property
    def area_m2(self) -> float:
        return signed_area(self.vertices_xy_m)

    def signed_distance(self, points: ArrayLike) -> FloatArray:
        p = as_points(points)
        dist, _ = _nearest_on_edges(p, self._edge_a, self._edge_b)
        inside = ring_contains(p, self._edge_a, self._edge_b)
        return np.asarray(np.where(inside, -dist, dist))

    def contains(self, points: ArrayLike) -> BoolArray:
        p = as_points(points)
        dist, _ = _nearest_on_edges(p, self._edge_a, self._edge_b)
        return np.asarray(ring_contains(p, self._edge_a, self._edge_b) | (dist == 0.0))

    def nearest_points(self, points: ArrayLike) -> FloatArray:
        _, near = _nearest_on_edges(as_points(points), self._edge_a, self._edge_b)
        return near

    def distance_and_nearest(self, points: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(distance (N,), 0 inside; nearest boundary point (N, 2)) with one pass over the edges."""
        p = as_points(points)
        dist, near = _nearest_on_edges(p, self._edge_a, self._edge_b)
        return np.asarray(np.where(ring_contains(p, self._edge_a, self._edge_b), 0.0, dist)), near

    def segment_distance(self, a: ArrayLike, b: ArrayLike) -> FloatArray:
        pa, pb = as_points(a, "a"), as_points(b, "b")
        d = segments_to_edges_distance(pa, pb, self._edge_a, self._edge_b)
        # a segment that touches no edge is either wholly outside or wholly inside
        inside = ring_contains(pa, self._edge_a, self._edge_b)
        return np.asarray(np.where(inside, 0.0, d))


Obstacle = Circle | Polygon


def rectangle(center_xy_m: ArrayLike, size_m: ArrayLike, angle_rad: float = 0.0) -> Polygon:
    """A w x h rectangle centred on center_xy_m, rotated by angle_rad counter-clockwise."""
    c = np.asarray(center_xy_m, dtype=np.float64).reshape(-1)
    size = np.asarray(size_m, dtype=np.float64).reshape(-1)
    if c.shape != (2,) or size.shape != (2,) or not (np.all(np.isfinite(c)) and np.all(np.isfinite(size))):
        raise GeometryError(f"rectangle: center and size must be finite [x, y] / [w, h] (got {c}, {size})")
    if np.any(size <= 0.0) or not math.isfinite(angle_rad):
        raise GeometryError(f"rectangle: sides must be > 0 and angle finite (got {size}, {angle_rad})")
    hw, hh = size / 2.0
    corners = np.array([[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh]])
    cs, sn = math.cos(angle_rad), math.sin(angle_rad)
    rot = np.array([[cs, -sn], [sn, cs]])
    return Polygon(corners @ rot.T + c)


def boundary_points(obstacle: Obstacle, spacing_m: float) -> FloatArray:
    """Points along the obstacle boundary, at most spacing_m apart (for drawing and brute-force checks)."""
    if isinstance(obstacle, Circle):
        n = max(8, math.ceil(2.0 * math.pi * obstacle.radius_m / spacing_m))
        t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
        return np.asarray(obstacle.center_xy_m + obstacle.radius_m * np.stack([np.cos(t), np.sin(t)], 1))
    a, b = obstacle.edges
    parts = []
    for pa, pb in zip(a, b, strict=True):
        n = max(1, math.ceil(float(np.hypot(*(pb - pa))) / spacing_m))
        t = np.arange(n)[:, None] / n
        parts.append(pa + t * (pb - pa))
    return np.concatenate(parts)


def obstacle_distance(first: Obstacle, second: Obstacle) -> float:
    """Exact distance between two obstacles (0 if they touch, overlap or one contains the other)."""
    if isinstance(first, Circle) and isinstance(second, Circle):
        gap = float(np.hypot(*(first.center_xy_m - second.center_xy_m))) - first.radius_m - second.radius_m
        return max(0.0, gap)
    if isinstance(first, Circle):
        first, second = second, first
    assert isinstance(first, Polygon)
    if isinstance(second, Circle):
        return max(0.0, float(first.signed_distance(second.center_xy_m)[0]) - second.radius_m)
    a, b = second.edges
    d = float(first.segment_distance(a, b).min())
    if d > 0.0 and bool(second.contains(first.vertices_xy_m[:1])[0]):
        return 0.0
    return d
