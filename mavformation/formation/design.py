"""Formation graphs that admit Zhao's stress: generated ones, leader choice, and edges to add to a bad one.

Generation (a trilateration construction, cf. the K4-stacking / d-lateration frameworks of Connelly and
of Yang et al., "Constructing universally rigid tensegrity frameworks", IEEE TAC 2019): start from a
triangle and add the vertices one by one, each joined to an existing triangle {j, k, l} of mutually
adjacent vertices that affinely spans the plane. The four points have one affine dependency
w = e_v − Σ a_u e_u (r_v = Σ a_u r_u, Σ a_u = 1), and w wᵀ is a rank-one PSD stress on those six
edges (w ⊥ 1, r_x, r_y). Each w has a 1 at its own new vertex, so the N − 3 of them are independent and
Ω₀ = Σ w wᵀ is PSD of rank exactly N − 3: a certificate by construction, for any positions that span
the plane, with 3N − 6 edges (edges whose total weight is zero are then dropped while every vertex keeps
degree ≥ 3). Vertices are added nearest-first, and each joins the nearby triangle that is closest,
best conditioned (small |a|) and least used, which keeps the edges local and the degrees small; when no
nearby triangle is conditioned (Σ|a| ≤ 8, e.g. many vertices on one line) it looks among all of them,
since a huge |a| gives weights whose spread hides the rank N − 3 in rounding.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError

from mavformation.config import FormationConfig
from mavformation.errors import FormationError
from mavformation.formation.stress_select import ProgressFn, select_stress

FloatArray = NDArray[np.float64]
Edge = tuple[int, int]

DIMENSION = 2
_NEAR = 8  # a new vertex looks for its triangle among its 8 nearest placed vertices
_FLAT = 1e-3  # a triangle with twice-area < 1e-3 · (longest side)² counts as collinear
_W_BARY = 0.5  # cost weights: Σ|a| (conditioning) and the degrees of the triangle's vertices
_W_DEGREE = 1.0
_MAX_BARY = 8.0  # a triangle whose Σ|a| exceeds this is a poor anchor (huge weights): look further
_TRIM_UP_TO = 12  # suggestions of at most this many edges are made minimal (one test per edge)


@dataclass(frozen=True, slots=True)
class GeneratedGraph:
    """edges: sorted (i < j); weights: (m,) the constructed PSD stress of rank N − 3 on them."""

    edges: tuple[Edge, ...]
    weights: FloatArray


def _twice_area(p: FloatArray) -> float:
    return abs(float((p[1, 0] - p[0, 0]) * (p[2, 1] - p[0, 1]) - (p[1, 1] - p[0, 1]) * (p[2, 0] - p[0, 0])))


def _spans(p: FloatArray, dist: FloatArray, tri: tuple[int, int, int]) -> bool:
    longest = max(dist[tri[0], tri[1]], dist[tri[1], tri[2]], dist[tri[0], tri[2]])
    return _twice_area(p[list(tri)]) >= _FLAT * float(longest) ** 2


def _check_spans_plane(positions_m: FloatArray) -> None:
    scale = max(1.0, float(np.max(np.abs(positions_m))))
    lifted = np.hstack([positions_m / scale, np.ones((positions_m.shape[0], 1))])
    if np.linalg.matrix_rank(lifted, tol=1e-9) < DIMENSION + 1:
        raise FormationError("formation.positions: all vehicles are collinear; a formation graph needs "
                             "positions that span the plane")


def _seed_triangle(pos: FloatArray, dist: FloatArray) -> tuple[int, int, int]:
    """The vertex nearest the centroid, its nearest neighbour, and the nearest vertex that spans."""
    first = int(np.argmin(np.linalg.norm(pos - pos.mean(axis=0), axis=1)))
    order = [int(u) for u in np.argsort(dist[first], kind="stable")]
    second = order[1]
    for third in order[2:]:
        if _spans(pos, dist, (first, second, third)):
            return first, second, third
    raise FormationError("formation.positions: all vehicles are collinear; a formation graph needs "
                         "positions that span the plane")


def generate_graph(positions_m: FloatArray) -> GeneratedGraph:
    """A graph with a PSD stress of rank N − 3 for `positions_m` (distinct points spanning the plane)."""
    pos = np.asarray(positions_m, dtype=np.float64)
    n = pos.shape[0]
    _check_spans_plane(pos)
    if n == DIMENSION + 1:  # three leaders and nothing to stress
        return GeneratedGraph(((0, 1), (0, 2), (1, 2)), np.zeros(3))
    dist = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    spacing = float(np.median(np.sort(dist, axis=1)[:, 1]))
    seed = _seed_triangle(pos, dist)
    # triangle table, grown by 3 rows per vertex: vertices, whether it spans, and the inverse of
    # [[x], [y], [1]] of its corners (barycentric coordinates of any point in one product)
    capacity = 1 + 3 * (n - 3)
    tri_vertices = np.zeros((capacity, 3), dtype=np.intp)
    tri_spans = np.zeros(capacity, dtype=bool)
    tri_inverse = np.zeros((capacity, 3, 3))
    count = 0
    by_vertex: dict[int, list[int]] = {}

    def add_triangle(tri: tuple[int, int, int]) -> None:
        nonlocal count
        tri_vertices[count] = tri
        tri_spans[count] = _spans(pos, dist, tri)
        if tri_spans[count]:
            tri_inverse[count] = np.linalg.inv(np.vstack([pos[list(tri)].T, np.ones(3)]))
        for u in tri:
            by_vertex.setdefault(u, []).append(count)
        count += 1

    add_triangle(seed)
    degree = np.zeros(n, dtype=int)
    degree[list(seed)] = 2
    placed = np.zeros(n, dtype=bool)
    placed[list(seed)] = True
    gap = dist[:, list(seed)].min(axis=1)
    dependencies: list[FloatArray] = []
    for _ in range(n - 3):
        # nearest-first, ties towards the seed, so the placed set grows as a disk
        key = np.round(gap / (0.25 * spacing)) * (1.0 + float(dist.max())) + dist[seed[0]]
        v = int(np.argmin(np.where(placed, np.inf, key)))
        near = [int(u) for u in np.argsort(np.where(placed, dist[v], np.inf), kind="stable")[:_NEAR]
                if placed[u]]
        local = sorted({t for u in near for t in by_vertex[u] if set(tri_vertices[t].tolist()) <= set(near)})
        target = np.append(pos[v], 1.0)
        best: tuple[tuple[int, int, int], FloatArray] | None = None
        local_pool = np.array(local, dtype=np.intp)
        for candidates in (local_pool, np.arange(count)):
            pool = candidates[tri_spans[candidates]]
            if pool.size == 0:
                continue
            bary = tri_inverse[pool] @ target  # (P, 3)
            corners = tri_vertices[pool]
            conditioned = np.abs(bary).sum(axis=1) <= _MAX_BARY
            if conditioned.any():
                bary, corners = bary[conditioned], corners[conditioned]
            elif candidates is local_pool:
                continue  # no well-conditioned triangle nearby: search them all
            cost = (dist[v, corners].sum(axis=1) / spacing + _W_BARY * np.abs(bary).sum(axis=1)
                    + _W_DEGREE * degree[corners].sum(axis=1) / 3.0)
            pick = int(np.argmin(cost))  # the first of equal costs: deterministic
            a, b, c = (int(u) for u in corners[pick])
            best = ((a, b, c), bary[pick])
            break
        assert best is not None  # the seed triangle always spans
        tri, bary = best
        w = np.zeros(n)
        w[v], w[list(tri)] = 1.0, -bary
        dependencies.append(w)
        degree[list(tri)] += 1
        degree[v] = 3
        j, k, l_ = tri
        for new in ((v, j, k), (v, k, l_), (v, j, l_)):
            add_triangle(new)
        placed[v] = True
        gap = np.minimum(gap, dist[:, v])
    W = np.array(dependencies)
    omega_full = -(W.T @ W)  # Ω₀ = Wᵀ W, so ω_ij = −Ω₀_ij
    return _prune(omega_full, [(int(a), int(b), int(c)) for a, b, c in tri_vertices[:count]])


def _prune(omega_full: FloatArray, triangles: list[tuple[int, int, int]]) -> GeneratedGraph:
    """The triangles' edges, minus those the constructed stress leaves at zero weight (degree stays >= 3)."""
    edges = sorted({(min(a, b), max(a, b)) for tri in triangles for a, b in
                    ((tri[0], tri[1]), (tri[1], tri[2]), (tri[0], tri[2]))})
    n = omega_full.shape[0]
    degree = np.zeros(n, dtype=int)
    for a, b in edges:
        degree[a] += 1
        degree[b] += 1
    scale = float(np.max(np.abs(omega_full)))
    kept: list[Edge] = []
    for a, b in edges:
        if abs(omega_full[a, b]) <= 1e-12 * scale and degree[a] > DIMENSION + 1 and degree[b] > DIMENSION + 1:
            degree[a] -= 1
            degree[b] -= 1
            continue
        kept.append((a, b))
    return GeneratedGraph(tuple(kept), np.array([omega_full[a, b] for a, b in kept]))


def choose_leaders(positions_m: FloatArray) -> tuple[int, int, int]:
    """The three vertices spanning the largest triangle (hull vertices; ties to the lowest indices).

    Every follower target is G p_l, an affine combination of the leaders; leaders around the widest
    triangle keep those combinations close to convex, so leader tracking errors are not amplified.
    """
    pos = np.asarray(positions_m, dtype=np.float64)
    _check_spans_plane(pos)
    try:
        hull = sorted(int(i) for i in ConvexHull(pos).vertices)
    except QhullError:
        hull = list(range(pos.shape[0]))
    best: tuple[float, tuple[int, int, int]] = (-1.0, (0, 1, 2))
    for a_i, a in enumerate(hull):
        for b_i in range(a_i + 1, len(hull)):
            for c in hull[b_i + 1:]:
                area = _twice_area(pos[[a, hull[b_i], c]])
                if area > best[0] * (1.0 + 1e-9):
                    best = (area, (a, hull[b_i], c))
    return best[1]


def low_degree_suggestion(positions_m: FloatArray, edges: tuple[Edge, ...]) -> str | None:
    """For each vertex of degree < d + 1, edges to its nearest non-neighbours that would lift it (1-based)."""
    pos = np.asarray(positions_m, dtype=np.float64)
    n = pos.shape[0]
    neighbours: list[set[int]] = [set() for _ in range(n)]
    for a, b in edges:
        neighbours[a].add(b)
        neighbours[b].add(a)
    parts = []
    for i in range(n):
        missing = DIMENSION + 1 - len(neighbours[i])
        if missing <= 0:
            continue
        order = [int(j) for j in np.argsort(np.linalg.norm(pos - pos[i], axis=1), kind="stable")
                 if j != i and j not in neighbours[i]]
        parts.append(f"vehicle {i + 1} (degree {len(neighbours[i])}): add "
                     + ", ".join(f"[{i + 1}, {j + 1}]" for j in order[:missing]))
    return "; ".join(parts) if parts else None


def suggest_edges(positions_m: FloatArray, edges: tuple[Edge, ...], certificate: FloatArray,
                  progress: ProgressFn | None = None) -> tuple[Edge, ...]:
    """Edges that, added to `edges`, make an admissible stress exist.

    Candidates are the generated graph's edges that `edges` lacks (their union always admits one: the
    generated stress, zero on the extra edges), ranked by how far the infeasibility certificate pulls
    their ends apart; the top 1, 2, 4, ... are tried until the stress exists, and a short list is then
    trimmed to the edges it cannot do without.
    """
    have = set(edges)
    pool = [e for e in generate_graph(positions_m).edges if e not in have]
    if not pool:
        return ()
    stretch = np.array([certificate[a, a] + certificate[b, b] - 2.0 * certificate[a, b] for a, b in pool])
    ranked = [pool[i] for i in np.argsort(-stretch, kind="stable")]

    def admits(extra: list[Edge]) -> bool:
        return select_stress(positions_m, (*edges, *extra), optimise=False, progress=progress).feasible

    count = 1
    while count < len(ranked) and not admits(ranked[:count]):
        count *= 2
    chosen = ranked[:count]
    if len(chosen) <= _TRIM_UP_TO:  # a short list is worth making minimal: drop what is not needed
        for edge in reversed(list(chosen)):
            if len(chosen) > 1 and admits([e for e in chosen if e != edge]):
                chosen = [e for e in chosen if e != edge]
    return tuple(chosen)


def moving_vertices(certificate: FloatArray) -> tuple[int, ...]:
    """Vertices carrying most of the certificate's non-affine motion (diagonal >= half its maximum)."""
    diag = np.diag(certificate)
    return tuple(int(i) for i in np.flatnonzero(diag >= 0.5 * float(diag.max())))


def complete_design(config: FormationConfig) -> FormationConfig:
    """`config` with its leaders chosen (`choose_leaders`) and its graph generated (`generate_graph`)
    where they are empty; a given graph or leader set is kept as it is."""
    leaders = config.leaders or choose_leaders(config.positions_m)
    followers = [i for i in range(config.count) if i not in leaders]
    edges = config.edges
    if not edges and followers:
        edges = generate_graph(config.positions_m).edges
    return dataclasses.replace(config, leaders=tuple(leaders), edges=tuple(edges))
