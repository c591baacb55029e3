"""Exact footprint certificate of docs/algorithms.md §5.4, evaluated for many tape stations at once.

The footprint at station k is the convex hull of the targets c_k + R(θ_k) diag(s∥, s⊥) b_i, buffered by
r_safe. It is certified when the hull keeps >= r_safe from every raw obstacle, the targets stay in the
bounds shrunk by r_safe, and every pair of targets keeps the required separation.

Why this is fast and still exact:
* A = R S has det > 0, so the hull of the targets is the image of the hull of the body offsets, vertex
  for vertex: the hull is computed once, not per station and scale.
* For scales <= 1 every hull point lies within `reach` = max‖b_i‖ of c_k, so the clearance of the hull
  is at most d_k + reach (d_k = obstacle distance of c_k), and an obstacle edge or circle farther than
  d_k + 2·reach from c_k is farther from the hull than that: it can never be the nearest feature.
  Dropping those features (once, per station) leaves the minimum unchanged.
* A convex hull and a polygon are disjoint iff no hull edge touches a polygon edge and neither contains
  a vertex of the other; a circle meets the hull iff its centre is inside or within r of a hull edge.
  Those tests run as numpy arrays over all (station, feature) pairs of a batch.
The clearance is therefore the exact hull-to-obstacle distance (0 on overlap or outside the shrunk
bounds), identical to `World.polygon_distance` of the targets; tests compare the two.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mavformation.formation.trajectory import station_targets
from mavformation.geometry import (
    Circle,
    Polygon,
    convex_hull,
    point_segment_distance,
    segment_segment_distance,
)
from mavformation.world import Bounds, World

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

BISECTION_STEPS = 8  # §5.4 repair: scale resolution (1 - floor) / 2^8


def pairwise_separation(offsets_m: FloatArray, s_par: FloatArray, s_perp: FloatArray) -> FloatArray:
    """(K,) smallest pairwise distance of diag(s∥, s⊥) b (rotation does not change distances).

    Exact, and linear in N for spread-out formations: at station k a pair is at least min(s∥, s⊥)·‖d‖
    apart, and the nominally closest pairs give an upper bound U_k of the minimum, so a pair longer
    than max_k U_k / min(s∥, s⊥)_k can never be the closest one and is not evaluated (the full K × N²/2
    table was 75 % of building a 100-vehicle maneuver).
    """
    iu = np.triu_indices(offsets_m.shape[0], k=1)
    diff = offsets_m[iu[0]] - offsets_m[iu[1]]
    par, perp = np.asarray(s_par, dtype=np.float64)[:, None], np.asarray(s_perp, dtype=np.float64)[:, None]
    length = np.hypot(diff[:, 0], diff[:, 1])
    shortest = diff[length <= float(np.min(length)) * (1.0 + 1e-9)]
    upper = np.hypot(par * shortest[None, :, 0], perp * shortest[None, :, 1]).min(axis=1)
    cutoff = float(np.max(upper / np.minimum(par, perp)[:, 0]))
    near = diff[length <= cutoff * (1.0 + 1e-9)]
    dist = np.hypot(par * near[None, :, 0], perp * near[None, :, 1])
    return np.asarray(dist.min(axis=1), dtype=np.float64)


def _cross_ccw(edge_a: FloatArray, edge_b: FloatArray, points: FloatArray) -> FloatArray:
    """z of (b - a) x (p - a): >= 0 on the inner side of a counter-clockwise edge."""
    return np.asarray((edge_b[..., 0] - edge_a[..., 0]) * (points[..., 1] - edge_a[..., 1])
                      - (edge_b[..., 1] - edge_a[..., 1]) * (points[..., 0] - edge_a[..., 0]))


def _pairs_of(row_of: IntArray, pairs: tuple[IntArray, NDArray[Any], NDArray[Any]]
              ) -> tuple[IntArray, tuple[NDArray[Any], NDArray[Any]]]:
    """The (station, feature) pairs whose station is in this batch: batch rows and feature data."""
    ks, first, second = pairs
    rows = row_of[ks]
    use = rows >= 0
    return rows[use], (first[use], second[use])


def _near_edges(centers: FloatArray, limit: FloatArray, polygons: tuple[Polygon, ...]
                ) -> tuple[IntArray, IntArray]:
    """(station, edge) index pairs with edge distance <= limit[station], edges numbered across polygons
    in order, sorted by station. A polygon's stations are pre-selected by its bounding box (a lower bound
    on every edge's distance), so only nearby (station, polygon) pairs are evaluated exactly."""
    ks: list[IntArray] = []
    es: list[IntArray] = []
    offset = 0
    for poly in polygons:
        a, b = poly.edges
        x0, y0, x1, y1 = poly.bbox
        gap = np.hypot(np.maximum(np.maximum(x0 - centers[:, 0], centers[:, 0] - x1), 0.0),
                       np.maximum(np.maximum(y0 - centers[:, 1], centers[:, 1] - y1), 0.0))
        cand = np.flatnonzero(gap <= limit)
        if cand.size:
            d = point_segment_distance(centers[cand, None, :], a[None], b[None])  # (c, E_j)
            kk, ee = np.nonzero(d <= limit[cand, None])
            ks.append(cand[kk])
            es.append(ee + offset)
        offset += a.shape[0]
    if not ks:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    k, e = np.concatenate(ks), np.concatenate(es)
    order = np.lexsort((e, k))
    return np.asarray(k[order], dtype=np.intp), np.asarray(e[order], dtype=np.intp)


@dataclass(frozen=True, slots=True, eq=False)
class FootprintCertifier:
    """Certificate of the formation footprint at the stations `centers_m` (K, 2) of one tape.

    offsets_m (N, 2): body offsets b_i; separation_m: the pairwise distance every station must keep
    (d_sep plus the tracking allowance for pairs). Methods take `stations` (n,) unique station indices
    and per-station θ, s∥, s⊥ arrays (n,), all scales in (0, 1].
    """

    world: World
    centers_m: FloatArray
    offsets_m: FloatArray
    safety_radius_m: float
    separation_m: float
    _hull_body: FloatArray = field(init=False, repr=False)  # (H, 2) CCW hull of the offsets
    _inner: Bounds = field(init=False, repr=False)
    # (station, feature) pairs that can hold a station's nearest feature, each sorted by station
    _circle_pairs: tuple[IntArray, FloatArray, FloatArray] = field(init=False, repr=False)
    _edge_pairs: tuple[IntArray, FloatArray, FloatArray] = field(init=False, repr=False)
    _polygon_pairs: tuple[IntArray, IntArray, FloatArray] = field(init=False, repr=False)  # + first vertex
    _polygons: tuple[Polygon, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        centers = np.asarray(self.centers_m, dtype=np.float64)
        offsets = np.asarray(self.offsets_m, dtype=np.float64)
        object.__setattr__(self, "centers_m", centers)
        object.__setattr__(self, "offsets_m", offsets)
        object.__setattr__(self, "_hull_body", convex_hull(offsets))
        object.__setattr__(self, "_inner", self.world.bounds.shrink(self.safety_radius_m))
        reach = float(np.max(np.hypot(offsets[:, 0], offsets[:, 1])))
        limit = self.world.distance(centers) + 2.0 * reach  # (K,); +inf without obstacles
        circles = [o for o in self.world.obstacles if isinstance(o, Circle)]
        polygons = tuple(o for o in self.world.obstacles if isinstance(o, Polygon))
        object.__setattr__(self, "_polygons", polygons)
        if circles:
            cc = np.array([c.center_xy_m for c in circles])
            cr = np.array([c.radius_m for c in circles])
            gap = np.hypot(centers[:, None, 0] - cc[None, :, 0], centers[:, None, 1] - cc[None, :, 1]) - cr
            ks, js = np.nonzero(gap <= limit[:, None])
            circle_pairs = (ks, cc[js], cr[js])
        else:
            circle_pairs = (np.zeros(0, np.intp), np.zeros((0, 2)), np.zeros(0))
        if polygons:
            ea = np.concatenate([p.edges[0] for p in polygons])
            eb = np.concatenate([p.edges[1] for p in polygons])
            owner = np.concatenate([np.full(p.edges[0].shape[0], j) for j, p in enumerate(polygons)])
            ks, es = _near_edges(centers, limit, polygons)
            edge_pairs = (ks, ea[es], eb[es])
            station_owner = np.unique(np.stack([ks, owner[es]], axis=1), axis=0).reshape(-1, 2)
            first = np.array([p.vertices_xy_m[0] for p in polygons])
            polygon_pairs = (station_owner[:, 0], station_owner[:, 1], first[station_owner[:, 1]])
        else:
            edge_pairs = (np.zeros(0, np.intp), np.zeros((0, 2)), np.zeros((0, 2)))
            polygon_pairs = (np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros((0, 2)))
        object.__setattr__(self, "_circle_pairs", circle_pairs)
        object.__setattr__(self, "_edge_pairs", edge_pairs)
        object.__setattr__(self, "_polygon_pairs", polygon_pairs)

    def clearance(self, stations: IntArray, theta: FloatArray, s_par: FloatArray, s_perp: FloatArray
                  ) -> FloatArray:
        """(n,) exact distance of the targets' convex hull to the obstacles (0 if it leaves the shrunk
        bounds or overlaps an obstacle; +inf without obstacles)."""
        stations = np.asarray(stations, dtype=np.intp)
        n = stations.size
        s_par, s_perp = np.asarray(s_par, dtype=np.float64), np.asarray(s_perp, dtype=np.float64)
        if n and max(float(np.max(s_par)), float(np.max(s_perp))) > 1.0:
            raise ValueError("footprint certificate: scales must lie in (0, 1] (the feature culling "
                             "assumes the formation never grows beyond its nominal reach)")
        hull = station_targets(self.centers_m[stations], np.asarray(theta, dtype=np.float64), s_par, s_perp,
                               self._hull_body)  # (n, H, 2), CCW like the body hull
        out = np.full(n, np.inf)
        row_of = np.full(self.centers_m.shape[0], -1, dtype=np.intp)
        row_of[stations] = np.arange(n)
        area = self._hull_body.shape[0] >= 3
        ha, hb = hull, np.roll(hull, -1, axis=1)

        def inside_hull(rows: IntArray, points: FloatArray) -> BoolArray:
            if not area:
                return np.zeros(rows.size, dtype=bool)
            return np.asarray(np.all(_cross_ccw(ha[rows], hb[rows], points[:, None, :]) >= 0.0, axis=1))

        rows, (centre, radius) = _pairs_of(row_of, self._circle_pairs)
        if rows.size:
            edge = point_segment_distance(centre[:, None, :], ha[rows], hb[rows]).min(axis=1)
            value = np.where(inside_hull(rows, centre), 0.0, np.maximum(edge - radius, 0.0))
            np.minimum.at(out, rows, value)
        rows, (ea, eb) = _pairs_of(row_of, self._edge_pairs)
        if rows.size:
            value = segment_segment_distance(ha[rows], hb[rows], ea[:, None, :], eb[:, None, :]).min(axis=1)
            np.minimum.at(out, rows, value)
        rows, (owner, first) = _pairs_of(row_of, self._polygon_pairs)
        if rows.size:
            out[rows[inside_hull(rows, first)]] = 0.0  # the obstacle lies (partly) inside the hull
            for j in np.unique(owner).tolist():
                mine = rows[owner == j]
                out[mine[self._polygons[j].contains(hull[mine, 0])]] = 0.0  # the hull lies inside it
        in_bounds = np.all(self._inner.contains(hull.reshape(-1, 2)).reshape(n, -1), axis=1)
        out[~in_bounds] = 0.0
        return out

    def passes(self, stations: IntArray, theta: FloatArray, s_par: FloatArray, s_perp: FloatArray,
               clearance_m: FloatArray | None = None) -> BoolArray:
        """(n,) separation >= separation_m and hull clearance >= r_safe."""
        separated = pairwise_separation(self.offsets_m, s_par, s_perp) >= self.separation_m - 1e-9
        if clearance_m is None:
            clearance_m = self.clearance(stations, theta, s_par, s_perp)
        return np.asarray(separated & (clearance_m >= self.safety_radius_m))

    def repair(self, stations: IntArray, theta: FloatArray, s_par: FloatArray, s_perp: FloatArray, *,
               s_par_min: float, s_perp_min: float) -> tuple[FloatArray, FloatArray, BoolArray]:
        """Largest passing (s∥, s⊥) per station and whether one exists (§5.4).

        Bisect s⊥ in [s⊥,min, s⊥] where s⊥,min passes; elsewhere bisect s∥ in [s∥,min, s∥] at s⊥,min;
        a station failing at (s∥,min, s⊥,min) is infeasible (its returned scales are the floors).
        """
        stations = np.asarray(stations, dtype=np.intp)
        theta, s_par, s_perp = (np.asarray(a, dtype=np.float64) for a in (theta, s_par, s_perp))
        floor_perp = np.full(stations.size, s_perp_min)
        floor_par = np.full(stations.size, s_par_min)
        lateral = self.passes(stations, theta, s_par, floor_perp)
        feasible = lateral.copy()
        rest = ~lateral
        if np.any(rest):
            feasible[rest] = self.passes(stations[rest], theta[rest], floor_par[rest], floor_perp[rest])
        out_par, out_perp = s_par.copy(), floor_perp.copy()
        out_par[~feasible] = s_par_min
        sel = np.flatnonzero(lateral)
        if sel.size:
            out_perp[sel] = self._bisect(stations[sel], theta[sel], s_par[sel], floor_perp[sel], s_perp[sel],
                                         lateral_axis=True)
        sel = np.flatnonzero(rest & feasible)
        if sel.size:
            out_par[sel] = self._bisect(stations[sel], theta[sel], floor_perp[sel], floor_par[sel],
                                        s_par[sel], lateral_axis=False)
        return out_par, out_perp, feasible

    def _bisect(self, stations: IntArray, theta: FloatArray, other: FloatArray, lo: FloatArray,
                hi: FloatArray, *, lateral_axis: bool) -> FloatArray:
        """Largest passing value of one scale in [lo, hi] (lo passes), the other scale held at `other`."""
        lo, hi = lo.copy(), hi.copy()
        for _ in range(BISECTION_STEPS):
            mid = 0.5 * (lo + hi)
            ok = (self.passes(stations, theta, other, mid) if lateral_axis
                  else self.passes(stations, theta, mid, other))
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
        return lo
