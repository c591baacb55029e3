"""The optimal-length reference: a shortest path through the planner's inflated world, by lazy A*.

What it computes: the shortest start -> goal path in the *tangent visibility graph* of circumscribed
polygons of the inflated obstacles' rounded parts. Around each circle a regular polygon at radius
(r + ρ)/cos(Δ/2), around each convex polygon corner the tangent polygon of its ρ-arc, with angular pieces
Δ <= π/24, all pushed outward by 1 µm; plus start and goal. A node is kept only if it is exactly free. An
edge joins two nodes only if the line through them supports both nodes' rings locally (both ring
neighbours on one side: the bitangent rule of the reduced visibility graph, which keeps every edge a
shortest path can use) and the segment is exactly free (`FreeSpace.segment_free_xy`).

How, so that it scales to hundreds of obstacles: the graph is never built. A* with the Euclidean distance
to the goal (admissible and consistent) pops candidate edges in order of f = g + |uv| + h(v); the
bitangent rule is evaluated for one node against all others in one numpy pass when that node is expanded,
and a segment is collision-checked only when its edge is popped (lazy A*: an edge found blocked is
dropped, the node waits for its next-best parent). With a consistent heuristic this returns the same
shortest path as Dijkstra over the full graph, checking a small fraction of its edges. An optional time
budget on an injected clock stops the search and reports the reference as skipped.

So the result is a real collision-free path: its length is an UPPER bound on the true optimum L*.
Tightness: the circumscribed polygon replaces an arc of angle Δ by two tangent pieces, longer by the
factor tan(Δ/2)/(Δ/2) <= 1.0015, and only the wrapped arcs of a path pay it. One caveat: at reflex polygon
corners the tangency rule uses the ring neighbours across the corner, which could drop an edge the
optimum needs; that can only make L longer, never infeasible. Checked against the closed-form optimum
around a circle (tests): within 0.1%.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mavformation.geometry import Circle, Polygon
from mavformation.world import FreeSpace

FloatArray = NDArray[np.float64]

_MAX_PIECE_RAD = math.pi / 24.0
_PUSH_OUT = 1e-6  # relative and absolute outward push of every node, so it is strictly free
_CLOCK_EVERY = 64  # expansions between two reads of the clock


@dataclass(frozen=True, slots=True)
class OptimalPath:
    """length_m: the reference length (see module docstring); path_xy_m (K, 2).

    nodes: graph nodes (free ring vertices + start + goal); edges_checked: segments collision-checked;
    expanded: nodes A* expanded; elapsed_s: time on the injected clock (0 without one). length_m is
    math.inf (path empty) when start and goal are not connected in the graph, and math.nan (path empty,
    `skipped` True) when the time budget ran out first.
    """

    length_m: float
    path_xy_m: FloatArray
    nodes: int
    edges_checked: int
    expanded: int = 0
    elapsed_s: float = 0.0
    skipped: bool = False


def _arc_nodes(center: FloatArray, radius: float, a0: float, sweep: float) -> FloatArray:
    """Vertices of the tangent polygon of the arc (center, radius) from angle a0 over `sweep` (> 0)."""
    m = max(1, math.ceil(sweep / _MAX_PIECE_RAD - 1e-9))
    delta = sweep / m
    r = radius / math.cos(delta / 2.0) * (1.0 + _PUSH_OUT) + _PUSH_OUT
    ang = a0 + delta * (np.arange(m) + 0.5)
    return np.asarray(center + r * np.stack([np.cos(ang), np.sin(ang)], axis=1))


def _obstacle_rings(space: FreeSpace) -> list[FloatArray]:
    """Per obstacle, its ring of candidate nodes in boundary order (CCW)."""
    rho = space.rho_m
    rings: list[FloatArray] = []
    for o in space.world.obstacles:
        if isinstance(o, Circle):
            rings.append(_arc_nodes(o.center_xy_m, o.radius_m + rho, 0.0, 2.0 * math.pi))
            continue
        assert isinstance(o, Polygon)
        v = o.vertices_xy_m
        n = v.shape[0]
        parts = []
        for k in range(n):
            e_in, e_out = v[k] - v[k - 1], v[(k + 1) % n] - v[k]
            if e_in[0] * e_out[1] - e_in[1] * e_out[0] <= 0.0:
                continue  # reflex (or flat) corner of a CCW polygon: the offset boundary has no arc here
            # outward normals of a CCW ring point to the right of each edge
            a0 = math.atan2(-e_in[0], e_in[1])
            a1 = math.atan2(-e_out[0], e_out[1])
            sweep = (a1 - a0) % (2.0 * math.pi)
            if rho > 0.0:
                parts.append(_arc_nodes(v[k], rho, a0, sweep))
            else:
                parts.append(v[k][None, :] + _PUSH_OUT * np.array([[math.cos(a0 + sweep / 2),
                                                                    math.sin(a0 + sweep / 2)]]))
        if parts:
            rings.append(np.concatenate(parts))
    return rings


class _Graph:
    """Free nodes with, per node, the offsets (ax, ay), (bx, by) to its two ring neighbours.

    Start and goal have zero offsets: every line through them passes the one-side test (no ring there).
    Coordinates are kept as separate contiguous arrays: the bitangent test runs once per expansion over
    every node, and strided (N, 2) columns would make it several times slower.
    """

    __slots__ = ("ax", "ay", "bx", "by", "points", "x", "y")

    def __init__(self, space: FreeSpace, start: FloatArray, goal: FloatArray) -> None:
        pts, prev, nxt = [start[None, :], goal[None, :]], [np.array([start, goal])], [np.array([start, goal])]
        keep = [np.ones(2, dtype=bool)]
        obstacles = space.world.obstacles
        boxes = np.array([o.bbox for o in obstacles], dtype=np.float64).reshape(-1, 4)
        for ring in _obstacle_rings(space):
            pts.append(ring)
            prev.append(np.roll(ring, 1, axis=0))
            nxt.append(np.roll(ring, -1, axis=0))
            # exact freeness, tested only against the obstacles whose box comes within rho of the ring's
            # (nodes sit 1 µm outside their own inflated boundary, where the distance grid cannot decide)
            lo, hi = ring.min(axis=0), ring.max(axis=0)
            gap = np.hypot(np.maximum(0.0, np.maximum(boxes[:, 0] - hi[0], lo[0] - boxes[:, 2])),
                           np.maximum(0.0, np.maximum(boxes[:, 1] - hi[1], lo[1] - boxes[:, 3])))
            ok = space.bounds.contains(ring)
            for k in np.flatnonzero(gap < space.rho_m).tolist():
                ok &= np.maximum(obstacles[k].signed_distance(ring), 0.0) >= space.rho_m
            keep.append(ok)
        mask = np.concatenate(keep)
        p, pp, pn = np.concatenate(pts)[mask], np.concatenate(prev)[mask], np.concatenate(nxt)[mask]
        pp, pn = pp - p, pn - p
        self.points = p
        self.x, self.y = p[:, 0].copy(), p[:, 1].copy()
        self.ax, self.ay = pp[:, 0].copy(), pp[:, 1].copy()
        self.bx, self.by = pn[:, 0].copy(), pn[:, 1].copy()

    def tangent_neighbours(self, u: int) -> NDArray[np.int64]:
        """Nodes v whose line uv supports the rings at both u and v (both neighbours on one side)."""
        dx, dy = self.x - self.x[u], self.y - self.y[u]
        ok = (dx * self.ay - dy * self.ax) * (dx * self.by - dy * self.bx) >= 0.0
        ok &= (dx * self.ay[u] - dy * self.ax[u]) * (dx * self.by[u] - dy * self.bx[u]) >= 0.0
        ok[u] = False
        return np.flatnonzero(ok)


def optimal_path(space: FreeSpace, start: FloatArray, goal: FloatArray, *,
                 clock: Callable[[], float] | None = None, time_limit_s: float | None = None) -> OptimalPath:
    """The reference path from start to goal in `space` (see the module docstring).

    With `time_limit_s` (seconds on `clock`), a search that outlasts the budget returns a skipped result.
    """
    tick = clock if clock is not None else _no_clock
    t0 = tick()
    s = np.asarray(start, dtype=np.float64).reshape(2)
    g = np.asarray(goal, dtype=np.float64).reshape(2)
    if space.segment_free_xy(float(s[0]), float(s[1]), float(g[0]), float(g[1])):
        return OptimalPath(float(np.hypot(*(g - s))), np.stack([s, g]), 2, 1, elapsed_s=tick() - t0)
    graph = _Graph(space, s, g)
    p = graph.points
    n = p.shape[0]
    h = np.hypot(p[:, 0] - g[0], p[:, 1] - g[1])
    xs, ys = p[:, 0].tolist(), p[:, 1].tolist()
    cost = np.full(n, math.inf)  # settled path lengths (inf = open)
    parent = np.full(n, -1, dtype=np.int64)
    queue: list[tuple[float, float, int, int]] = [(float(h[0]), 0.0, 0, -1)]  # (f, g, node, parent)
    checked = expanded = 0
    while queue:
        _, g_v, v, u = heapq.heappop(queue)
        if math.isfinite(cost[v]):
            continue
        if u >= 0:
            checked += 1
            if not space.segment_free_xy(xs[u], ys[u], xs[v], ys[v]):
                continue  # lazy: this edge is blocked; v waits for its next-best parent
        cost[v], parent[v] = g_v, u
        if v == 1:
            break
        expanded += 1
        if time_limit_s is not None and expanded % _CLOCK_EVERY == 0 and tick() - t0 > time_limit_s:
            return OptimalPath(math.nan, np.zeros((0, 2)), n, checked, expanded, tick() - t0, skipped=True)
        w = graph.tangent_neighbours(v)
        w = w[np.isinf(cost[w])]
        g_w = g_v + np.hypot(p[w, 0] - xs[v], p[w, 1] - ys[v])
        for f_k, g_k, k in zip((g_w + h[w]).tolist(), g_w.tolist(), w.tolist(), strict=True):
            heapq.heappush(queue, (f_k, g_k, k, v))
    if not math.isfinite(cost[1]):
        return OptimalPath(math.inf, np.zeros((0, 2)), n, checked, expanded, tick() - t0)
    order = [1]
    while order[-1] != 0:
        order.append(int(parent[order[-1]]))
    return OptimalPath(float(cost[1]), p[order[::-1]], n, checked, expanded, tick() - t0)


def _no_clock() -> float:
    return 0.0
