"""The nominal formation: positions, leaders and graph, validated before any stress is computed.

`FormationShape` is the combinatorial and geometric half of a formation design (docs/algorithms.md §4.1,
§4.4); `stress.py` adds the weights. Every check that can be decided without a stress lives here and
raises `FormationError` naming the vehicles (1-based, as in the mission file) and the numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mavformation.arrays import frozen_array
from mavformation.config import FormationConfig, nominal_reference_point
from mavformation.errors import FormationError
from mavformation.formation.design import low_degree_suggestion

FloatArray = NDArray[np.float64]

DIMENSION = 2
# Positions closer than this are the same point for the affine-span and duplicate checks.
_SAME_POINT_M = 1e-6


def _affine_rank(points: FloatArray) -> int:
    """Rank of [points 1]: d+1 means the points affinely span R^d."""
    scale = max(1.0, float(np.max(np.abs(points))))
    lifted = np.hstack([points / scale, np.ones((points.shape[0], 1))])
    return int(np.linalg.matrix_rank(lifted, tol=1e-9))


@dataclass(frozen=True, slots=True)
class FormationShape:
    """A validated nominal configuration r (body frame: x forward, y left, metres) and its graph.

    positions_m: (N, 2). leaders / followers: 0-based indices, leaders first in `order`.
    edges: undirected, each (i, j) with i < j, no duplicates.
    reference_m: (2,) the body point that follows the tape in corridor mode (bounding-box centre).
    """

    positions_m: FloatArray
    leaders: tuple[int, ...]
    followers: tuple[int, ...]
    edges: tuple[tuple[int, int], ...]
    reference_m: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "positions_m", frozen_array(self.positions_m, "FormationShape.positions_m",
                                                             shape_tail=(DIMENSION,)))
        object.__setattr__(self, "reference_m", frozen_array(self.reference_m, "FormationShape.reference_m"))

    @property
    def count(self) -> int:
        return int(self.positions_m.shape[0])

    @property
    def degrees(self) -> tuple[int, ...]:
        deg = [0] * self.count
        for i, j in self.edges:
            deg[i] += 1
            deg[j] += 1
        return tuple(deg)

    def neighbours(self, i: int) -> tuple[int, ...]:
        return tuple(sorted({b for a, b in self.edges if a == i} | {a for a, b in self.edges if b == i}))

    @property
    def incidence(self) -> FloatArray:
        """(m, N) incidence matrix H, row k = e_j - e_i for edge (i, j)."""
        H = np.zeros((len(self.edges), self.count))
        for k, (i, j) in enumerate(self.edges):
            H[k, i], H[k, j] = -1.0, 1.0
        return H

    @property
    def leader_centroid_m(self) -> FloatArray:
        return np.asarray(self.positions_m[list(self.leaders)].mean(axis=0), dtype=np.float64)

    def min_separation_m(self, scale_par: float = 1.0, scale_perp: float = 1.0) -> float:
        """Smallest pairwise distance of the nominal shape after S = diag(s∥, s⊥) (rotation-invariant)."""
        scaled = self.positions_m * np.array([scale_par, scale_perp])
        diff = scaled[:, None, :] - scaled[None, :, :]
        dist = np.linalg.norm(diff, axis=-1)
        return float(np.min(dist[np.triu_indices(self.count, k=1)]))


def _normalised_edges(config: FormationConfig) -> tuple[tuple[int, int], ...]:
    seen: set[tuple[int, int]] = set()
    edges: list[tuple[int, int]] = []
    for a, b in config.edges:
        if a == b:
            raise FormationError(f"formation.edges: self-loop on vehicle {a + 1}")
        edge = (min(a, b), max(a, b))
        if edge in seen:
            raise FormationError(f"formation.edges: duplicate edge {edge[0] + 1}-{edge[1] + 1}")
        seen.add(edge)
        edges.append(edge)
    return tuple(edges)


def build_shape(config: FormationConfig) -> FormationShape:
    """Validate the nominal configuration and graph of `config` (§4.1 assumptions a and the degree rule).

    Raises FormationError for: fewer than d+1 leaders, leaders that do not affinely span the plane
    (collinear), duplicate positions, self-loops/duplicate edges, and, when there are followers, no
    edges or any vertex of degree < d+1 (naming the edges that would fix it). Leaders only is allowed.
    The stress conditions (existence, PSD, rank, Ω_ff ≻ 0) are checked by `stress.build_graph`.
    """
    pos = np.asarray(config.positions_m, dtype=np.float64)
    n = pos.shape[0]
    leaders = tuple(config.leaders)
    if len(leaders) < DIMENSION + 1:
        raise FormationError(
            f"formation.leaders: need at least {DIMENSION + 1} leaders to fix an affine image in 2-D "
            f"(got {len(leaders)}: {[i + 1 for i in leaders]})"
        )
    diff = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    for i, j in zip(*np.triu_indices(n, k=1), strict=True):
        if diff[i, j] < _SAME_POINT_M:
            raise FormationError(
                f"formation.positions: vehicles {i + 1} and {j + 1} share the position {pos[i].tolist()}"
            )
    if _affine_rank(pos[list(leaders)]) < DIMENSION + 1:
        raise FormationError(
            f"formation.leaders: leaders {[i + 1 for i in leaders]} are collinear "
            f"(positions {pos[list(leaders)].tolist()}); they must affinely span the plane"
        )
    edges = _normalised_edges(config)
    followers = tuple(i for i in range(n) if i not in leaders)
    shape = FormationShape(positions_m=pos, leaders=leaders, followers=followers, edges=edges,
                           reference_m=nominal_reference_point(config))
    if not followers:  # leaders only (N = 3 is the smallest fleet): no follower law, no stress needed
        return shape
    if not edges:
        raise FormationError("formation.edges: no edges for the followers; give them, or omit the key in "
                             "the mission file to generate a graph")
    suggestion = low_degree_suggestion(pos, edges)
    if suggestion is not None:
        raise FormationError(
            f"formation.edges: every vehicle needs degree >= {DIMENSION + 1} for a PSD stress; {suggestion}"
        )
    return shape
