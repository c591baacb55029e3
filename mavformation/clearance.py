"""Fast clearance kernels for the planner's hot loop: a conservative distance grid and scalar exact tests.

numpy pays ~1 µs of overhead per call on 2-vectors, and the RRT asks hundreds of scalar questions per
plan. So the hot path here is plain Python float math:

* `DistanceGrid` stores, at the nodes of a regular grid, the exact distance to the raw obstacle union,
  capped at `cap_m` (a node farther than cap from every obstacle stores cap). Because the distance is
  1-Lipschitz, for any point p and any node n:  d(n) - |p - n| <= d(p) <= d(n) + |p - n|  (the upper
  bound only where d(n) < cap). Both bounds are exact inequalities, so the grid never makes a wrong
  decision; it only says "cannot tell" in a thin band around the inflated boundary.
* `ScalarObstacles` holds the obstacles as float tuples and answers the exact questions the grid cannot
  (point distance, segment-vs-inflated-obstacle), culled by bounding boxes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from mavformation.geometry import BBox, Circle, Obstacle, Polygon

FloatArray = NDArray[np.float64]
Edge = tuple[float, float, float, float]


# The scalar kernels take unpacked floats on purpose: tuple packing costs more than the math.
def _point_segment_distance(px: float, py: float, ax: float, ay: float, bx: float, by: float  # noqa: PLR0917
                            ) -> float:
    dx, dy = bx - ax, by - ay
    wx, wy = px - ax, py - ay
    denom = dx * dx + dy * dy
    t = 0.0 if denom <= 0.0 else (wx * dx + wy * dy) / denom
    if t <= 0.0:
        return math.hypot(wx, wy)
    if t >= 1.0:
        return math.hypot(px - bx, py - by)
    return math.hypot(wx - t * dx, wy - t * dy)


def _bbox_gap_sq(box: BBox, x: float, y: float) -> float:
    """Squared distance from (x, y) to a bounding box (0 inside): a lower bound for what it holds."""
    x0, y0, x1, y1 = box
    gx = x0 - x if x < x0 else (x - x1 if x > x1 else 0.0)
    gy = y0 - y if y < y0 else (y - y1 if y > y1 else 0.0)
    return gx * gx + gy * gy


def _orient(ox: float, oy: float, ax: float, ay: float, bx: float, by: float) -> float:  # noqa: PLR0917
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


def _segments_within(ax: float, ay: float, bx: float, by: float, e: Edge, rho: float  # noqa: PLR0917
                     ) -> bool:
    """True if segment [a, b] comes closer than rho to edge e (or crosses it)."""
    cx, cy, dx, dy = e
    o1 = _orient(ax, ay, bx, by, cx, cy)
    o2 = _orient(ax, ay, bx, by, dx, dy)
    o3 = _orient(cx, cy, dx, dy, ax, ay)
    o4 = _orient(cx, cy, dx, dy, bx, by)
    if ((o1 > 0.0 and o2 < 0.0) or (o1 < 0.0 and o2 > 0.0)) and (
            (o3 > 0.0 and o4 < 0.0) or (o3 < 0.0 and o4 > 0.0)):
        return True
    return (_point_segment_distance(ax, ay, cx, cy, dx, dy) < rho
            or _point_segment_distance(bx, by, cx, cy, dx, dy) < rho
            or _point_segment_distance(cx, cy, ax, ay, bx, by) < rho
            or _point_segment_distance(dx, dy, ax, ay, bx, by) < rho)


def _ring_contains(px: float, py: float, edges: Sequence[Edge]) -> bool:
    inside = False
    for ax, ay, bx, by in edges:
        if (ay > py) != (by > py) and px < ax + (py - ay) * (bx - ax) / (by - ay):
            inside = not inside
    return inside


class ScalarObstacles:
    """The obstacles as plain float tuples, for exact scalar queries without numpy overhead.

    A coarse bucket index (cells of `bucket_m` over `extent`) lists, per cell, every obstacle within
    `reach_m` of the cell (`buckets`) and, per such polygon, only its edges within reach of the cell
    (`local`), so a query of radius <= reach_m visits a handful of edges even next to a huge polygon.
    """

    __slots__ = ("anchors", "bboxes", "bucket_m", "buckets", "circles", "edges", "kinds", "local", "nbx",
                 "nby", "origin", "reach_m")

    def __init__(self, obstacles: Sequence[Obstacle], extent: BBox, reach_m: float,
                 bucket_m: float = 4.0) -> None:
        self.bboxes: list[BBox] = [o.bbox for o in obstacles]
        self.reach_m = float(reach_m)
        self.bucket_m = float(bucket_m)
        self.origin = (float(extent[0]), float(extent[1]))
        self.nbx = max(1, math.ceil((extent[2] - extent[0]) / bucket_m))
        self.nby = max(1, math.ceil((extent[3] - extent[1]) / bucket_m))
        self.buckets: list[list[int]] = [[] for _ in range(self.nbx * self.nby)]
        for k, box in enumerate(self.bboxes):
            for cell in self.buckets_of(box):
                self.buckets[cell].append(k)
        self.kinds: list[bool] = [isinstance(o, Circle) for o in obstacles]  # True = circle
        self.circles: list[tuple[float, float, float]] = []
        self.edges: list[list[Edge]] = []
        self.anchors: list[tuple[float, float]] = []  # a point of each obstacle (centre / first vertex)
        for o in obstacles:
            if isinstance(o, Circle):
                self.circles.append((float(o.center_xy_m[0]), float(o.center_xy_m[1]), o.radius_m))
                self.edges.append([])
                self.anchors.append((float(o.center_xy_m[0]), float(o.center_xy_m[1])))
            else:
                assert isinstance(o, Polygon)
                a, b = o.edges
                self.circles.append((0.0, 0.0, 0.0))
                self.edges.append([(float(p[0]), float(p[1]), float(q[0]), float(q[1]))
                                   for p, q in zip(a, b, strict=True)])
                self.anchors.append((float(a[0, 0]), float(a[0, 1])))
        self.local = self._local_edges()

    def _local_edges(self) -> list[list[tuple[int, list[Edge] | None]]]:
        """Per cell: (obstacle, its edges within reach of the cell) — None for a circle, [] for a polygon
        that covers the whole cell with no edge within reach (the cell lies deep inside it)."""
        size = self.bucket_m
        local: list[list[tuple[int, list[Edge] | None]]] = [[] for _ in range(self.nbx * self.nby)]
        for k, edges in enumerate(self.edges):
            if self.kinds[k]:
                for cell in self.buckets_of(self.bboxes[k]):
                    local[cell].append((k, None))
                continue
            per_cell: dict[int, list[Edge]] = {}
            for e in edges:
                box = (min(e[0], e[2]), min(e[1], e[3]), max(e[0], e[2]), max(e[1], e[3]))
                for cell in self.buckets_of(box):
                    per_cell.setdefault(cell, []).append(e)
            for cell in self.buckets_of(self.bboxes[k]):
                if cell in per_cell:
                    local[cell].append((k, per_cell[cell]))
                else:
                    cx = self.origin[0] + (cell % self.nbx + 0.5) * size
                    cy = self.origin[1] + (cell // self.nbx + 0.5) * size
                    if _ring_contains(cx, cy, edges):
                        local[cell].append((k, []))
        return local

    def buckets_of(self, bbox: BBox) -> list[int]:
        """Flat indices of the cells within reach of bbox."""
        i0, j0 = self._cell(bbox[0] - self.reach_m, bbox[1] - self.reach_m)
        i1, j1 = self._cell(bbox[2] + self.reach_m, bbox[3] + self.reach_m)
        return [j * self.nbx + i for j in range(j0, j1 + 1) for i in range(i0, i1 + 1)]

    def _local_cell(self, x: float, y: float, radius_m: float) -> int | None:
        """The cell of (x, y) if its local lists answer a query of this radius, else None."""
        if radius_m > self.reach_m or x < self.origin[0] or y < self.origin[1]:
            return None
        i = int((x - self.origin[0]) / self.bucket_m)
        j = int((y - self.origin[1]) / self.bucket_m)
        return None if i >= self.nbx or j >= self.nby else j * self.nbx + i

    @staticmethod
    def _nearest_on(edges: Sequence[Edge], x: float, y: float) -> tuple[float, float, float]:
        best, bx_, by_ = math.inf, x, y
        for ax, ay, ex, ey in edges:
            dx, dy = ex - ax, ey - ay
            t = min(1.0, max(0.0, ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy)))
            qx, qy = ax + t * dx, ay + t * dy
            d = math.hypot(x - qx, y - qy)
            if d < best:
                best, bx_, by_ = d, qx, qy
        return best, bx_, by_

    def _local_distance(self, k: int, edges: list[Edge] | None, x: float, y: float, outside: bool
                        ) -> tuple[float, float, float]:
        """distance_to through a cell's local edge list (exact whenever the result is <= reach)."""
        if edges is None or not edges:
            return self.distance_to(k, x, y)  # a circle, or deep inside a polygon (rare)
        d, qx, qy = self._nearest_on(edges, x, y)
        if not outside and _ring_contains(x, y, self.edges[k]):
            d = 0.0
        return d, qx, qy

    def _cell(self, x: float, y: float) -> tuple[int, int]:
        i = int((x - self.origin[0]) / self.bucket_m)
        j = int((y - self.origin[1]) / self.bucket_m)
        return (0 if i < 0 else min(i, self.nbx - 1)), (0 if j < 0 else min(j, self.nby - 1))

    def candidates(self, x: float, y: float, radius_m: float) -> Sequence[int]:
        """Indices of every obstacle that may lie within radius_m of (x, y) (a superset)."""
        if radius_m > self.reach_m or not (self.origin[0] <= x and self.origin[1] <= y):
            return range(len(self.bboxes))
        i = int((x - self.origin[0]) / self.bucket_m)
        j = int((y - self.origin[1]) / self.bucket_m)
        if i >= self.nbx or j >= self.nby:
            return range(len(self.bboxes))
        return self.buckets[j * self.nbx + i]

    def distance_to(self, index: int, x: float, y: float) -> tuple[float, float, float]:
        """Exact distance from (x, y) to obstacle `index` (0 inside) and the nearest boundary point."""
        if self.kinds[index]:
            cx, cy, r = self.circles[index]
            vx, vy = x - cx, y - cy
            n = math.hypot(vx, vy)
            if n == 0.0:
                return 0.0, cx + r, cy
            return max(0.0, n - r), cx + r * vx / n, cy + r * vy / n
        best, bx_, by_ = self._nearest_on(self.edges[index], x, y)
        if _ring_contains(x, y, self.edges[index]):
            best = 0.0
        return best, bx_, by_

    def distance(self, x: float, y: float, upper: float = math.inf, *, outside: bool = False) -> float:
        """Exact distance to the obstacle union (0 inside), given any upper bound on it (for culling).

        Returns min(distance, upper) when nothing is closer than `upper`. `outside=True` promises that
        (x, y) lies outside every obstacle (skips the inside tests).
        """
        best = upper
        cell = self._local_cell(x, y, upper)
        if cell is not None:
            for k, edges in self.local[cell]:
                d = self._local_distance(k, edges, x, y, outside)[0]
                best = min(best, d)
            return best
        bboxes = self.bboxes
        for i in self.candidates(x, y, upper):
            if _bbox_gap_sq(bboxes[i], x, y) >= best * best:
                continue
            d = self.distance_to(i, x, y)[0]
            if d < best:
                best = d
                if best == 0.0:
                    break
        return best

    def near(self, x: float, y: float, max_m: float, *, outside: bool = False
             ) -> list[tuple[int, float, float, float]]:
        """(index, distance, nearest x, nearest y) of every obstacle closer than max_m to (x, y)."""
        out = []
        cell = self._local_cell(x, y, max_m)
        if cell is not None:
            for k, edges in self.local[cell]:
                d, qx, qy = self._local_distance(k, edges, x, y, outside)
                if d < max_m:
                    out.append((k, d, qx, qy))
            return out
        bboxes = self.bboxes
        for i in self.candidates(x, y, max_m):
            if _bbox_gap_sq(bboxes[i], x, y) >= max_m * max_m:
                continue
            d, qx, qy = self.distance_to(i, x, y)
            if d < max_m:
                out.append((i, d, qx, qy))
        return out

    def segment_clear(self, ax: float, ay: float, bx: float, by: float, rho: float) -> bool:
        """Exact: every point of segment [a, b] is at distance >= rho from every obstacle."""
        sx0, sx1 = (ax, bx) if ax <= bx else (bx, ax)
        sy0, sy1 = (ay, by) if ay <= by else (by, ay)
        # the bucket of a covers every obstacle within reach of a; beyond that, scan them all
        bboxes = self.bboxes
        near = self.candidates(ax, ay, math.hypot(bx - ax, by - ay) + rho)
        for i in near:
            x0, y0, x1, y1 = bboxes[i]
            if x0 - rho >= sx1 or x1 + rho <= sx0 or y0 - rho >= sy1 or y1 + rho <= sy0:
                continue
            if self.kinds[i]:
                cx, cy, r = self.circles[i]
                if _point_segment_distance(cx, cy, ax, ay, bx, by) < r + rho:
                    return False
                continue
            edges = self.edges[i]
            for e in edges:
                if _segments_within(ax, ay, bx, by, e, rho):
                    return False
            # no edge is near: the segment is wholly outside or wholly inside
            if _ring_contains(ax, ay, edges):
                return False
        return True


class DistanceGrid:
    """Exact distance to the raw obstacle union at the nodes of a regular grid, capped at cap_m.

    Nodes: x0 + i h (i < nx), y0 + j h (j < ny), row-major by j. `values` is a flat Python list
    (fast scalar indexing); `array` the same data as a read-only (ny, nx) numpy array.
    """

    __slots__ = ("array", "cap_m", "h", "inv_h", "nx", "ny", "values", "x0", "y0")

    def __init__(self, obstacles: Sequence[Obstacle], bbox: BBox, resolution_m: float, cap_m: float) -> None:
        xmin, ymin, xmax, ymax = bbox
        self.h = float(resolution_m)
        self.inv_h = 1.0 / self.h
        self.x0, self.y0 = float(xmin), float(ymin)
        self.nx = math.ceil((xmax - xmin) * self.inv_h - 1e-9) + 1
        self.ny = math.ceil((ymax - ymin) * self.inv_h - 1e-9) + 1
        self.cap_m = float(cap_m)
        grid = np.full((self.ny, self.nx), self.cap_m)
        for o in obstacles:
            # only nodes within cap of a shape can be closer than cap to it: work in that window
            window = self._window(o.bbox, cap_m)
            if window is None:
                continue
            (j0, j1, i0, i1) = window
            xs: FloatArray = self.x0 + self.h * np.arange(i0, i1 + 1, dtype=np.float64)
            ys: FloatArray = self.y0 + self.h * np.arange(j0, j1 + 1, dtype=np.float64)
            target = grid[j0:j1 + 1, i0:i1 + 1]
            if isinstance(o, Circle):
                d = np.hypot(xs[None, :] - o.center_xy_m[0], ys[:, None] - o.center_xy_m[1]) - o.radius_m
                np.minimum(target, np.maximum(d, 0.0), out=target)
            else:
                assert isinstance(o, Polygon)
                self._add_polygon(o, target, (j0, i0), xs, ys)
        grid.setflags(write=False)
        self.array: FloatArray = grid
        self.values: list[float] = grid.ravel().tolist()

    def _window(self, bbox: BBox, margin: float) -> tuple[int, int, int, int] | None:
        """Node index ranges (j0, j1, i0, i1) covering bbox grown by margin, or None if off the grid."""
        i0 = max(0, math.floor((bbox[0] - margin - self.x0) * self.inv_h))
        i1 = min(self.nx - 1, math.ceil((bbox[2] + margin - self.x0) * self.inv_h))
        j0 = max(0, math.floor((bbox[1] - margin - self.y0) * self.inv_h))
        j1 = min(self.ny - 1, math.ceil((bbox[3] + margin - self.y0) * self.inv_h))
        return None if i0 > i1 or j0 > j1 else (j0, j1, i0, i1)

    def _add_polygon(self, poly: Polygon, target: FloatArray, offset: tuple[int, int], xs: FloatArray,
                     ys: FloatArray) -> None:
        """min(target, distance to poly) in place, for the nodes xs x ys of the window at offset.

        Each edge only touches the nodes within cap of it (long walls cost their length, not the whole
        bounding box); inside nodes are found per row by crossing counts and set to 0.
        """
        a, b = poly.edges
        dist = np.full(target.shape, self.cap_m)
        for pa, pb in zip(a, b, strict=True):
            edge_box = (min(pa[0], pb[0]), min(pa[1], pb[1]), max(pa[0], pb[0]), max(pa[1], pb[1]))
            w = self._window(edge_box, self.cap_m)
            if w is None:
                continue
            j0, j1 = w[0] - offset[0], w[1] - offset[0]
            i0, i1 = w[2] - offset[1], w[3] - offset[1]
            px, py = xs[None, i0:i1 + 1], ys[j0:j1 + 1, None]
            ex, ey = pb[0] - pa[0], pb[1] - pa[1]
            t = np.clip(((px - pa[0]) * ex + (py - pa[1]) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
            d = np.hypot(px - (pa[0] + t * ex), py - (pa[1] + t * ey))
            sub = dist[j0:j1 + 1, i0:i1 + 1]
            np.minimum(sub, d, out=sub)
        # crossing number per row: x of every edge crossing the row's y (inf if it does not cross)
        ay, by = a[None, :, 1], b[None, :, 1]
        y = ys[:, None]
        straddle = (ay > y) != (by > y)
        x_cross = np.where(straddle, a[None, :, 0] + (y - ay) * (b[None, :, 0] - a[None, :, 0])
                           / np.where(straddle, by - ay, 1.0), -np.inf)
        inside = (np.count_nonzero(x_cross[:, None, :] > xs[None, :, None], axis=2) % 2) == 1
        dist[inside] = 0.0
        np.minimum(target, dist, out=target)

    def node_xy(self, x: float, y: float) -> tuple[float, float, float]:
        """(d(n), nx, ny) for the grid node n nearest to (x, y), clamped to the grid."""
        i = int((x - self.x0) * self.inv_h + 0.5)
        j = int((y - self.y0) * self.inv_h + 0.5)
        i = 0 if i < 0 else (self.nx - 1 if i >= self.nx else i)
        j = 0 if j < 0 else (self.ny - 1 if j >= self.ny else j)
        return self.values[j * self.nx + i], self.x0 + i * self.h, self.y0 + j * self.h

    def lower_bound_xy(self, x: float, y: float) -> float:
        """A lower bound (never above the truth) on the distance from (x, y) to the obstacle union."""
        d, nx_, ny_ = self.node_xy(x, y)
        return d - math.hypot(x - nx_, y - ny_)

    def lower_bounds(self, points: FloatArray) -> FloatArray:
        """Vectorized lower_bound_xy over (N, 2) points."""
        i = np.clip(np.floor((points[:, 0] - self.x0) * self.inv_h + 0.5).astype(np.int64), 0, self.nx - 1)
        j = np.clip(np.floor((points[:, 1] - self.y0) * self.inv_h + 0.5).astype(np.int64), 0, self.ny - 1)
        dn = self.array[j, i]
        return np.asarray(dn - np.hypot(points[:, 0] - (self.x0 + i * self.h),
                                        points[:, 1] - (self.y0 + j * self.h)))
