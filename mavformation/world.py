"""The world model: a rectangular workspace with obstacles, and the planner's configuration space.

`World` answers exact distance questions about the raw obstacles (docs/algorithms.md §1, §5.2, §5.4).
`FreeSpace` is the centroid planner's configuration space for one inflation radius rho: a point is free
when it lies in the bounds shrunk by rho and its distance to every raw obstacle is >= rho (the exact
Minkowski sum with a disk, without polygonising the disk). It adds the fast paths of the RRT hot loop
(see `clearance.py`). Core frame: x east, y north, metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from mavformation.clearance import DistanceGrid, ScalarObstacles
from mavformation.errors import GeometryError
from mavformation.geometry import (
    BBox,
    BoolArray,
    Circle,
    FloatArray,
    Obstacle,
    Polygon,
    as_points,
    closest_on_segment,
    convex_hull,
    convex_hull_xy,
    ring_contains,
    row_chunks,
)

IntArray = NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class Bounds:
    """Axis-aligned box [xmin, xmax] x [ymin, ymax] in metres (closed)."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float

    def __post_init__(self) -> None:
        vals = (self.xmin, self.xmax, self.ymin, self.ymax)
        if not all(math.isfinite(v) for v in vals):
            raise GeometryError(f"bounds: non-finite value in {vals}")
        if not (self.xmin < self.xmax and self.ymin < self.ymax):
            raise GeometryError(f"bounds: need xmin < xmax and ymin < ymax (got {vals})")
        for name, v in zip(("xmin", "xmax", "ymin", "ymax"), vals, strict=True):
            object.__setattr__(self, name, float(v))

    @property
    def bbox(self) -> BBox:
        return (self.xmin, self.ymin, self.xmax, self.ymax)

    @property
    def size_m(self) -> tuple[float, float]:
        return (self.xmax - self.xmin, self.ymax - self.ymin)

    def shrink(self, margin_m: float) -> Bounds:
        """The box eroded by margin_m on every side (GeometryError if nothing is left)."""
        return Bounds(self.xmin + margin_m, self.xmax - margin_m, self.ymin + margin_m, self.ymax - margin_m)

    def contains(self, points: ArrayLike) -> BoolArray:
        p = as_points(points)
        return np.asarray((p[:, 0] >= self.xmin) & (p[:, 0] <= self.xmax)
                          & (p[:, 1] >= self.ymin) & (p[:, 1] <= self.ymax))

    def distance_to_boundary(self, points: ArrayLike) -> FloatArray:
        """Distance to the nearest box edge for points inside (negative outside: the worst violation)."""
        p = as_points(points)
        return np.asarray(np.minimum(np.minimum(p[:, 0] - self.xmin, self.xmax - p[:, 0]),
                                     np.minimum(p[:, 1] - self.ymin, self.ymax - p[:, 1])))


def _ray_hits_circle(o: FloatArray, u: FloatArray, c: Circle) -> FloatArray:
    """Smallest t >= 0 with |o + t u - c| = r (inf if none); o, u (N, 2), u unit."""
    w = o - c.center_xy_m
    b = np.einsum("ij,ij->i", w, u)
    cc = np.einsum("ij,ij->i", w, w) - c.radius_m**2
    disc = b * b - cc
    root = np.sqrt(np.maximum(disc, 0.0))
    t1, t2 = -b - root, -b + root
    t = np.where(t1 >= 0.0, t1, np.where(t2 >= 0.0, t2, np.inf))
    return np.asarray(np.where(disc >= 0.0, t, np.inf))


def _ray_hits_edges(o: FloatArray, u: FloatArray, ea: FloatArray, eb: FloatArray) -> FloatArray:
    """Smallest t >= 0 at which each ray meets any of the edges (inf if none)."""
    e = eb - ea  # (E, 2)
    w = ea[None, :, :] - o[:, None, :]  # (N, E, 2)
    den = u[:, None, 0] * e[None, :, 1] - u[:, None, 1] * e[None, :, 0]
    safe = np.where(den != 0.0, den, 1.0)
    t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / safe
    s = (w[..., 0] * u[:, None, 1] - w[..., 1] * u[:, None, 0]) / safe
    hit = (den != 0.0) & (t >= 0.0) & (s >= 0.0) & (s <= 1.0)
    # a ray running along an edge meets it at the edge's nearer endpoint
    par = (den == 0.0) & (np.abs(w[..., 0] * u[:, None, 1] - w[..., 1] * u[:, None, 0]) == 0.0)
    ta = w[..., 0] * u[:, None, 0] + w[..., 1] * u[:, None, 1]
    tb = ta + e[None, :, 0] * u[:, None, 0] + e[None, :, 1] * u[:, None, 1]
    t_par = np.where((ta < 0.0) & (tb < 0.0), np.inf, np.maximum(np.minimum(ta, tb), 0.0))
    best = np.where(hit, t, np.inf)
    best = np.where(par, np.minimum(best, t_par), best)
    return np.asarray(best.min(axis=1))


@dataclass(frozen=True, slots=True, eq=False)
class World:
    """Workspace bounds and raw (uninflated) obstacles."""

    bounds: Bounds
    obstacles: tuple[Obstacle, ...] = ()
    _bboxes: FloatArray = field(init=False, repr=False)  # (M, 4) xmin, ymin, xmax, ymax

    def __post_init__(self) -> None:
        obs = tuple(self.obstacles)
        for k, o in enumerate(obs):
            if not isinstance(o, Circle | Polygon):
                raise GeometryError(f"world obstacle {k}: not a Circle or Polygon ({type(o).__name__})")
        object.__setattr__(self, "obstacles", obs)
        boxes = np.array([o.bbox for o in obs], dtype=np.float64).reshape(-1, 4)
        boxes.setflags(write=False)
        object.__setattr__(self, "_bboxes", boxes)

    def with_obstacles(self, extra: Sequence[Obstacle]) -> World:
        return World(self.bounds, (*self.obstacles, *extra))

    def _signed_per_obstacle(self, p: FloatArray) -> FloatArray:
        """(M, N) signed distances of every point to every obstacle."""
        if not self.obstacles:
            return np.full((0, p.shape[0]), np.inf)
        return np.stack([o.signed_distance(p) for o in self.obstacles])

    def signed_distance(self, points: ArrayLike) -> FloatArray:
        """min over obstacles of their signed distance (negative inside; +inf with no obstacles).

        Exact outside the union; inside, the magnitude is the depth into the deepest single obstacle
        (a lower bound on the depth into an overlapping union).
        """
        p = as_points(points)
        sd = self._signed_per_obstacle(p)
        return np.asarray(sd.min(axis=0)) if sd.shape[0] else np.full(p.shape[0], np.inf)

    def distance(self, points: ArrayLike) -> FloatArray:
        """Exact distance to the union of the raw obstacles (0 inside; +inf with no obstacles).

        Culled by bounding boxes: each point first takes the obstacle whose box is nearest, then an
        obstacle is evaluated only at the points where its box gap (a lower bound on its distance) beats
        the best so far. The same numbers as the minimum over every obstacle, for a fraction of the work
        when there are many obstacles.
        """
        p = as_points(points)
        out = np.full(p.shape[0], np.inf)
        if not self.obstacles:
            return out
        for sl in row_chunks(p.shape[0], len(self.obstacles)):
            out[sl] = self._culled_distance(p[sl])
        return out

    def _culled_distance(self, p: FloatArray) -> FloatArray:
        gap = self.box_gaps(p)  # (M, N)
        first = np.argmin(gap, axis=0)
        best = np.empty(p.shape[0])
        for k in np.unique(first).tolist():
            rows = np.flatnonzero(first == k)
            best[rows] = np.maximum(self.obstacles[k].signed_distance(p[rows]), 0.0)
        for k, o in enumerate(self.obstacles):
            rows = np.flatnonzero((gap[k] < best) & (first != k))
            if rows.size:
                best[rows] = np.minimum(best[rows], np.maximum(o.signed_distance(p[rows]), 0.0))
        return best

    def box_gaps(self, points: FloatArray) -> FloatArray:
        """(M, N) distance from each point to each obstacle's bounding box (0 inside the box)."""
        boxes, px, py = self._bboxes, points[None, :, 0], points[None, :, 1]
        gx = np.maximum(np.maximum(boxes[:, 0:1] - px, px - boxes[:, 2:3]), 0.0)
        gy = np.maximum(np.maximum(boxes[:, 1:2] - py, py - boxes[:, 3:4]), 0.0)
        return np.asarray(np.hypot(gx, gy))

    def nearest(self, points: ArrayLike) -> tuple[FloatArray, FloatArray, IntArray]:
        """(distance (N,), nearest boundary point (N, 2), obstacle index (N,)); index -1 with no obstacles."""
        p = as_points(points)
        n = p.shape[0]
        if not self.obstacles:
            return np.full(n, np.inf), np.full((n, 2), np.nan), np.full(n, -1, dtype=np.int64)
        sd = self._signed_per_obstacle(p)
        k = np.argmin(sd, axis=0)
        near = np.empty((n, 2))
        for idx, o in enumerate(self.obstacles):
            rows = k == idx
            if np.any(rows):
                near[rows] = o.nearest_points(p[rows])
        return np.maximum(sd[k, np.arange(n)], 0.0), near, k.astype(np.int64)

    def obstacle_distances(self, point: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Per obstacle: distance from `point` (2,) (0 inside) and nearest boundary point: (M,), (M, 2)."""
        p = as_points(point)[:1]
        if not self.obstacles:
            return np.zeros(0), np.zeros((0, 2))
        d = np.array([max(0.0, float(o.signed_distance(p)[0])) for o in self.obstacles])
        near = np.concatenate([o.nearest_points(p) for o in self.obstacles])
        return d, near

    def ray_distance(self, origins: ArrayLike, directions: ArrayLike, max_m: float) -> FloatArray:
        """Distance along each unit ray to the first obstacle or bounds boundary, capped at max_m.

        0 if the origin is inside (or on) an obstacle or outside the bounds.
        """
        o = as_points(origins, "origins")
        u = as_points(directions, "directions")
        u = np.broadcast_to(u, o.shape)
        b = self.bounds
        # a tiny direction component gives a huge (or infinite) exit distance: that is the right answer
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            tx = np.where(u[:, 0] > 0.0, (b.xmax - o[:, 0]) / u[:, 0],
                          np.where(u[:, 0] < 0.0, (b.xmin - o[:, 0]) / u[:, 0], np.inf))
            ty = np.where(u[:, 1] > 0.0, (b.ymax - o[:, 1]) / u[:, 1],
                          np.where(u[:, 1] < 0.0, (b.ymin - o[:, 1]) / u[:, 1], np.inf))
        best = np.minimum(np.minimum(tx, ty), float(max_m))
        # a ray can only meet an obstacle whose box lies within max_m of its origin
        near = self.box_gaps(o) <= float(max_m) if self.obstacles else np.zeros((0, o.shape[0]), dtype=bool)
        for obs, rows in zip(self.obstacles, near, strict=True):
            idx = np.flatnonzero(rows)
            if not idx.size:
                continue
            hits = (_ray_hits_circle(o[idx], u[idx], obs) if isinstance(obs, Circle)
                    else _ray_hits_edges(o[idx], u[idx], *obs.edges))
            best[idx] = np.minimum(best[idx], hits)
        blocked = ~self.bounds.contains(o) | (self.distance(o) <= 0.0)
        return np.asarray(np.where(blocked, 0.0, np.maximum(best, 0.0)))

    def polygon_distance(self, vertices: ArrayLike) -> float:
        """Distance from the convex hull of `vertices` to the nearest raw obstacle (0 on any overlap).

        Obstacles are visited in order of their bounding-box gap to the hull and skipped once that gap
        exceeds the best distance found, so only the few nearby ones are evaluated exactly.
        """
        hull = convex_hull(vertices)
        if not self.obstacles:
            return math.inf
        ea, eb = hull, np.roll(hull, -1, axis=0)
        area_hull = hull.shape[0] >= 3
        lo, hi = hull.min(axis=0), hull.max(axis=0)
        boxes = self._bboxes
        gap = np.hypot(np.maximum(0.0, np.maximum(boxes[:, 0] - hi[0], lo[0] - boxes[:, 2])),
                       np.maximum(0.0, np.maximum(boxes[:, 1] - hi[1], lo[1] - boxes[:, 3])))
        best = math.inf
        for k in np.argsort(gap, kind="stable").tolist():
            if gap[k] >= best:
                break
            obs = self.obstacles[k]
            if isinstance(obs, Circle):
                c = obs.center_xy_m[None, :]
                if area_hull and bool(ring_contains(c, ea, eb)[0]):
                    return 0.0
                q = closest_on_segment(c, ea, eb)
                d = float(np.min(np.hypot(q[:, 0] - c[0, 0], q[:, 1] - c[0, 1]))) - obs.radius_m
            else:
                if area_hull and bool(ring_contains(obs.vertices_xy_m[:1], ea, eb)[0]):
                    return 0.0  # the obstacle lies (partly) inside the hull
                d = float(obs.segment_distance(ea, eb).min())
            best = min(best, max(0.0, d))
            if best == 0.0:
                return 0.0
        return best

    def free_space(self, rho_m: float, *, resolution_m: float | None = None) -> FreeSpace:
        return FreeSpace(self, rho_m, resolution_m=resolution_m)


@dataclass(slots=True)
class CheckStats:
    """Mutable counters of a FreeSpace (the FreeSpace itself is immutable)."""

    checks: int = 0  # segment and point validity checks
    exact_fallbacks: int = 0  # segment checks the grid could not decide

    def reset(self) -> None:
        self.checks = 0
        self.exact_fallbacks = 0


def _default_resolution(bounds: Bounds) -> float:
    # 0.25 m up to ~125 m square maps (<= 250k nodes); coarser beyond, to keep precompute bounded
    w, h = bounds.size_m
    return max(0.25, math.sqrt(w * h / 250_000.0))


@dataclass(frozen=True, slots=True, eq=False)
class FreeSpace:
    """Configuration space of a point centroid: obstacles inflated by rho_m, bounds shrunk by rho_m.

    Free means: inside `bounds` (the shrunk box) and distance to every raw obstacle >= rho_m. All
    validity answers are exact (the grid only accelerates them); `stats.checks` counts them.
    """

    world: World
    rho_m: float
    resolution_m: float | None = None
    clearance_cap_m: float = 6.0  # clearance_xy is exact below this (> ρ0 = 5 m of the APF)
    bounds: Bounds = field(init=False)
    grid: DistanceGrid = field(init=False, repr=False)
    scalar: ScalarObstacles = field(init=False, repr=False)
    stats: CheckStats = field(init=False, repr=False)
    _tau: float = field(init=False, repr=False)
    # the grid's (values, x0, y0, h, 1/h, nx), unpacked at once in the hot loop
    _grid_params: tuple[list[float], float, float, float, float, int] = field(init=False, repr=False)
    # labels of the cells not proven blocked, 8-connected (computed on first use by `proven_disconnected`)
    _components: list[IntArray] = field(init=False, repr=False, default_factory=list)

    def __post_init__(self) -> None:
        rho = float(self.rho_m)
        if not (math.isfinite(rho) and rho >= 0.0):
            raise GeometryError(f"free space rho_m: must be finite and >= 0 (got {self.rho_m!r})")
        h = _default_resolution(self.world.bounds) if self.resolution_m is None else float(self.resolution_m)
        if not (math.isfinite(h) and h > 0.0):
            raise GeometryError(f"free space resolution_m: must be > 0 (got {self.resolution_m!r})")
        object.__setattr__(self, "rho_m", rho)
        object.__setattr__(self, "resolution_m", h)
        object.__setattr__(self, "bounds", self.world.bounds.shrink(rho))
        cap = float(self.clearance_cap_m)
        if not (math.isfinite(cap) and cap > 0.0):
            raise GeometryError(f"free space clearance_cap_m: must be > 0 (got {self.clearance_cap_m!r})")
        object.__setattr__(self, "clearance_cap_m", cap)
        extent = self.world.bounds.bbox
        object.__setattr__(self, "grid", DistanceGrid(self.world.obstacles, extent, h, rho + cap))
        object.__setattr__(self, "scalar", ScalarObstacles(self.world.obstacles, extent, rho + cap))
        object.__setattr__(self, "stats", CheckStats())
        # smallest sphere-tracing stride before handing over to the exact test
        object.__setattr__(self, "_tau", 0.25 * h)
        g = self.grid
        object.__setattr__(self, "_grid_params", (g.values, g.x0, g.y0, g.h, g.inv_h, g.nx))

    @property
    def checks(self) -> int:
        return self.stats.checks

    # ---- numpy API -------------------------------------------------------------------------------
    def clearance(self, points: ArrayLike) -> FloatArray:
        """max(0, distance to raw obstacles - rho): distance to the inflated boundary (bounds ignored)."""
        return np.asarray(np.maximum(self.world.distance(points) - self.rho_m, 0.0))

    def point_free(self, points: ArrayLike) -> BoolArray:
        p = as_points(points)
        self.stats.checks += p.shape[0]
        return np.asarray(self.bounds.contains(p) & (self.world.distance(p) >= self.rho_m))

    def segments_free(self, a: ArrayLike, b: ArrayLike) -> BoolArray:
        """Exact validity of each segment [a_i, b_i] (N,), vectorized over segments."""
        pa, pb = as_points(a, "a"), as_points(b, "b")
        self.stats.checks += pa.shape[0]
        ok = self.bounds.contains(pa) & self.bounds.contains(pb)
        for o in self.world.obstacles:
            ok &= o.segment_distance(pa, pb) >= self.rho_m
        return np.asarray(ok)

    def segment_free(self, a: ArrayLike, b: ArrayLike) -> bool:
        pa, pb = as_points(a, "a"), as_points(b, "b")
        return self.segment_free_xy(float(pa[0, 0]), float(pa[0, 1]), float(pb[0, 0]), float(pb[0, 1]))

    def hull_free(self, points: ArrayLike) -> bool:
        """EXACT: the convex hull of the points lies in the shrunk bounds and keeps >= rho from every
        obstacle. Plain-float path: every hull edge is traced like a segment, and an obstacle with no
        edge near it can only violate the hull by lying inside it, which its anchor point reveals."""
        self.stats.checks += 1
        b = self.bounds
        pts = [(float(x), float(y)) for x, y in as_points(points).tolist()]
        if not all(b.xmin <= x <= b.xmax and b.ymin <= y <= b.ymax for x, y in pts):
            return False
        hull = convex_hull_xy(pts)
        if len(hull) == 1:
            return self._trace_clear(*hull[0], *hull[0])
        n = len(hull)
        for k in range(n if n >= 3 else 1):  # a 2-point hull is one segment
            if not self._trace_clear(*hull[k], *hull[(k + 1) % n]):
                return False
        if n < 3:
            return True
        xs, ys = [p[0] for p in hull], [p[1] for p in hull]
        hx0, hx1, hy0, hy1 = min(xs), max(xs), min(ys), max(ys)
        sc = self.scalar
        for i, (x0, y0, x1, y1) in enumerate(sc.bboxes):
            if x0 > hx1 or x1 < hx0 or y0 > hy1 or y1 < hy0:
                continue
            px, py = sc.anchors[i]
            if all((hull[k - 1][0] - px) * (hull[k][1] - py) >= (hull[k - 1][1] - py) * (hull[k][0] - px)
                   for k in range(n)):
                return False  # the anchor is inside (or on) the CCW hull
        return True

    def sample(self, rng: np.random.Generator, n: int) -> FloatArray:
        """n points uniform in the shrunk bounds (not filtered for obstacles)."""
        b = self.bounds
        return np.asarray(rng.uniform((b.xmin, b.ymin), (b.xmax, b.ymax), size=(n, 2)))

    def lower_clearance(self, points: ArrayLike) -> FloatArray:
        """Grid lower bound on clearance (may be negative near the boundary), vectorized."""
        return np.asarray(self.grid.lower_bounds(as_points(points)) - self.rho_m)

    def proven_disconnected(self, a: ArrayLike, b: ArrayLike) -> bool:
        """True only if no free path joins the free points a and b; False means "not proven" (sample).

        The proof is a flood fill over the grid's cells (squares of side h centred on the nodes). A cell
        is *proven blocked* when it lies outside the shrunk bounds or when its node's exact distance d(n)
        satisfies d(n) + h/√2 < rho: by the 1-Lipschitz bound every point of the cell is then closer than
        rho to an obstacle. Every free point lies in a cell that is not proven blocked, and a continuous
        path passes from a closed cell only into one sharing an edge or a corner, so a free path from a to
        b stays inside one 8-connected component of the unblocked cells. Different components: no path.
        The cells are conservative (an unblocked cell need not be free), so the same component proves
        nothing. The labelling is computed once per free space (a few ms on a 400 x 400 grid).
        """
        if not self._components:
            self._components.append(self._unblocked_components())
        labels = self._components[0]
        g = self.grid

        def cell(p: FloatArray) -> int:
            i = min(max(math.floor((p[0] - g.x0) * g.inv_h + 0.5), 0), g.nx - 1)
            j = min(max(math.floor((p[1] - g.y0) * g.inv_h + 0.5), 0), g.ny - 1)
            return int(labels[j, i])

        la, lb = cell(as_points(a)[0]), cell(as_points(b)[0])
        return 0 not in (la, lb) and la != lb

    def _unblocked_components(self) -> IntArray:
        g, b, half = self.grid, self.bounds, 0.5 * self.grid.h
        xs = g.x0 + g.h * np.arange(g.nx)
        ys = g.y0 + g.h * np.arange(g.ny)
        # the cell [x - h/2, x + h/2] x [y - h/2, y + h/2] meets the shrunk box
        in_box = (((xs + half >= b.xmin) & (xs - half <= b.xmax))[None, :]
                  & ((ys + half >= b.ymin) & (ys - half <= b.ymax))[:, None])
        blocked = ~in_box | (g.array + math.sqrt(2.0) * half < self.rho_m)
        labels, _ = ndimage.label(~blocked, structure=np.ones((3, 3), dtype=bool))
        return np.asarray(labels, dtype=np.int64)

    # ---- scalar hot path (pure Python floats) ----------------------------------------------------
    def clearance_xy(self, x: float, y: float) -> float:
        """EXACT min(clearance_cap_m, max(0, distance to raw obstacles - rho)) at (x, y)."""
        rho, cap = self.rho_m, self.clearance_cap_m
        dn, nx_, ny_ = self.grid.node_xy(x, y)
        e = math.hypot(x - nx_, y - ny_)
        if dn - e >= rho + cap:
            return cap
        d = self.scalar.distance(x, y, min(dn + e, rho + cap), outside=dn > e)
        return min(cap, max(0.0, d - rho))

    def clearance_lb_xy(self, x: float, y: float) -> float:
        """A LOWER BOUND on the clearance at (x, y) from the grid alone (<= exact; may be < 0); ~0.3 µs."""
        return self.grid.lower_bound_xy(x, y) - self.rho_m

    def obstacles_near_xy(self, x: float, y: float, max_m: float) -> list[tuple[int, float, float, float]]:
        """(index, raw distance, nearest x, nearest y) of obstacles whose raw distance is < max_m (exact)."""
        dn, nx_, ny_ = self.grid.node_xy(x, y)
        return self.scalar.near(x, y, max_m, outside=dn > math.hypot(x - nx_, y - ny_))

    def point_free_xy(self, x: float, y: float) -> bool:
        self.stats.checks += 1
        b = self.bounds
        if not (b.xmin <= x <= b.xmax and b.ymin <= y <= b.ymax):
            return False
        rho = self.rho_m
        dn, nx_, ny_ = self.grid.node_xy(x, y)
        e = math.hypot(x - nx_, y - ny_)
        if dn - e >= rho:
            return True
        if dn + e < rho:
            return False
        return self.scalar.distance(x, y, rho, outside=dn > e) >= rho

    def segment_free_xy(self, ax: float, ay: float, bx: float, by: float) -> bool:
        """EXACT validity of segment [a, b]: sphere tracing on the grid's lower bound, exact fallback.

        At a point p with lower bound lb(p) >= rho + stride, the disk of radius lb(p) - rho around p
        is free, so the trace jumps that far along the segment. A point whose upper bound is < rho is
        blocked. Only where the segment grazes the inflated boundary (within ~h of it) does a piece of
        it, up to clearance_cap_m long, go to the exact segment-obstacle test; tracing resumes after it.
        """
        self.stats.checks += 1
        b = self.bounds
        if not (b.xmin <= ax <= b.xmax and b.ymin <= ay <= b.ymax
                and b.xmin <= bx <= b.xmax and b.ymin <= by <= b.ymax):
            return False  # the shrunk box is convex: both ends inside <=> the whole segment inside
        return self._trace_clear(ax, ay, bx, by)

    def _trace_clear(self, ax: float, ay: float, bx: float, by: float) -> bool:
        """Exact obstacle test of a segment whose ends lie in the shrunk bounds (no counting)."""
        rho, tau = self.rho_m, self._tau
        values, x0, y0, h, inv_h, nx = self._grid_params
        dx, dy = bx - ax, by - ay
        length = math.hypot(dx, dy)
        # one lookup settles most short segments: the midpoint's free disk covers the whole segment
        mx, my = ax + 0.5 * dx, ay + 0.5 * dy
        i = int((mx - x0) * inv_h + 0.5)
        j = int((my - y0) * inv_h + 0.5)
        dn = values[j * nx + i]
        e = math.hypot(mx - (x0 + i * h), my - (y0 + j * h))
        if dn - e - rho >= 0.5 * length:
            return True
        # certain rejections before tracing: a blocked segment (a step into an obstacle, most of the
        # planners' failed checks) usually has its far end or its midpoint surely inside (upper bound < rho)
        if dn + e < rho:
            return False
        i = int((bx - x0) * inv_h + 0.5)
        j = int((by - y0) * inv_h + 0.5)
        if values[j * nx + i] + math.hypot(bx - (x0 + i * h), by - (y0 + j * h)) < rho:
            return False
        ux, uy = (dx / length, dy / length) if length > 0.0 else (0.0, 0.0)
        t = 0.0
        while True:
            px, py = ax + ux * t, ay + uy * t
            # node indices need no clamping: p lies in the shrunk bounds, inside the grid
            i = int((px - x0) * inv_h + 0.5)
            j = int((py - y0) * inv_h + 0.5)
            dn = values[j * nx + i]
            e = math.hypot(px - (x0 + i * h), py - (y0 + j * h))
            stride = dn - e - rho
            if stride >= tau:
                t += stride
                if t >= length:
                    return True
                continue
            if dn + e < rho:
                return False
            # grazing or entering: a few probes ahead usually find a surely-blocked point cheaply
            for k in (1.0, 2.0, 4.0):
                tp = t + k * h
                if tp > length:
                    break
                qx, qy = ax + ux * tp, ay + uy * tp
                i = int((qx - x0) * inv_h + 0.5)
                j = int((qy - y0) * inv_h + 0.5)
                if values[j * nx + i] + math.hypot(qx - (x0 + i * h), qy - (y0 + j * h)) < rho:
                    return False
            # exact test of the next piece only, then trace on: a long segment that grazes one boundary
            # (a tangent, a wall follower) would otherwise scan every obstacle along its whole length
            self.stats.exact_fallbacks += 1
            t_end = t + self.clearance_cap_m
            if t_end >= length:
                return self.scalar.segment_clear(px, py, bx, by, rho)
            if not self.scalar.segment_clear(px, py, ax + ux * t_end, ay + uy * t_end, rho):
                return False
            t = t_end
