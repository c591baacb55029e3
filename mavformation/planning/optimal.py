"""The optimal-length reference: a visibility-graph shortest path in the planner's inflated world.

Exactly what it computes: the shortest start -> goal path through a graph whose nodes are the vertices of
*circumscribed* polygons of the inflated obstacles' rounded parts — around each circle a regular polygon
at radius (r + ρ)/cos(Δ/2), around each convex polygon corner the tangent polygon of its ρ-arc, with
angular pieces Δ <= π/24 — pushed outward by 1 µm, plus start and goal. Nodes are kept only if exactly
free; an edge joins two nodes only if it locally supports both nodes' obstacles (the reduced visibility
graph's tangency rule) and the segment is exactly free (`FreeSpace.segment_free_xy`).

So the result is a real collision-free path: its length is an UPPER bound on the true optimum L*.
Tightness: in the reduced visibility graph of the circumscribed polygons the shortest path is exact for
those polygons, and a circumscribed polygon's detour over the arc it replaces is at most a factor
1/cos(Δ/2) − 1 <= 0.09% of that arc. One caveat: at reflex polygon corners the tangency rule uses the ring
neighbours across the corner, which could drop an edge the optimum needs; that can only make L longer,
never infeasible. Checked against the closed-form optimum around a circle (tests): within 0.1%. Ratios
"tape / optimal" against L are therefore at worst ~0.1% optimistic (up to that caveat).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from mavformation.geometry import Circle, Polygon
from mavformation.world import FreeSpace

FloatArray = NDArray[np.float64]

_MAX_PIECE_RAD = math.pi / 24.0
_PUSH_OUT = 1e-6  # relative and absolute outward push of every node, so it is strictly free


@dataclass(frozen=True, slots=True)
class OptimalPath:
    """length_m: the reference length (see module docstring); path_xy_m (K, 2); nodes/edges: graph size.

    length_m is math.inf (and path empty) when start and goal are not connected in the graph.
    """

    length_m: float
    path_xy_m: FloatArray
    nodes: int
    edges: int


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


def optimal_path(space: FreeSpace, start: FloatArray, goal: FloatArray) -> OptimalPath:
    """The visibility-graph reference path from start to goal in `space` (see the module docstring)."""
    s = np.asarray(start, dtype=np.float64).reshape(2)
    g = np.asarray(goal, dtype=np.float64).reshape(2)
    if space.segment_free_xy(float(s[0]), float(s[1]), float(g[0]), float(g[1])):
        return OptimalPath(float(np.hypot(*(g - s))), np.stack([s, g]), 2, 1)
    rings = _obstacle_rings(space)
    pts = [s[None, :], g[None, :]]
    prev = [np.full((2, 2), np.nan)]  # tangency neighbours; NaN = no constraint (start, goal)
    nxt = [np.full((2, 2), np.nan)]
    for ring in rings:
        pts.append(ring)
        prev.append(np.roll(ring, 1, axis=0))
        nxt.append(np.roll(ring, -1, axis=0))
    p, pp, pn = np.concatenate(pts), np.concatenate(prev), np.concatenate(nxt)
    keep = np.asarray(space.point_free(p))
    keep[:2] = True
    p, pp, pn = p[keep], pp[keep], pn[keep]
    n = p.shape[0]
    i, j = np.triu_indices(n, k=1)
    d = p[j] - p[i]
    ok = _supports(d, p[i], pp[i], pn[i]) & _supports(-d, p[j], pp[j], pn[j])
    i, j = i[ok], j[ok]
    free = np.fromiter((space.segment_free_xy(float(p[a, 0]), float(p[a, 1]), float(p[b, 0]), float(p[b, 1]))
                        for a, b in zip(i.tolist(), j.tolist(), strict=True)), dtype=bool, count=i.size)
    i, j = i[free], j[free]
    w = np.hypot(*(p[j] - p[i]).T)
    graph = coo_matrix((np.concatenate([w, w]), (np.concatenate([i, j]), np.concatenate([j, i]))),
                       shape=(n, n)).tocsr()
    dist, pred = dijkstra(graph, indices=0, return_predecessors=True)
    if not math.isfinite(float(dist[1])):
        return OptimalPath(math.inf, np.zeros((0, 2)), n, int(i.size))
    order = [1]
    while order[-1] != 0:
        order.append(int(pred[order[-1]]))
    return OptimalPath(float(dist[1]), p[order[::-1]], n, int(i.size))


def _supports(d: FloatArray, q: FloatArray, prev: FloatArray, nxt: FloatArray) -> NDArray[np.bool_]:
    """The line through q along d has both ring neighbours of q on one side (or q is unconstrained)."""
    c1 = d[:, 0] * (prev[:, 1] - q[:, 1]) - d[:, 1] * (prev[:, 0] - q[:, 0])
    c2 = d[:, 0] * (nxt[:, 1] - q[:, 1]) - d[:, 1] * (nxt[:, 0] - q[:, 0])
    free_end = np.isnan(prev[:, 0])
    return np.asarray(free_end | (c1 * c2 >= 0.0))
