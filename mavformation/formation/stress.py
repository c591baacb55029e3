"""Formation weights: Zhao's equilibrium stress matrix Ω, or the paper's directed signed Laplacian with D.

`build_graph(shape, kind)` returns a `FormationGraph`, the one object the control laws and the metrics
need: the weight matrix L (Ω for `kind="stress"`, L^s for `"directed_barycentric"`), the stabilising
diagonal D (identity for a PSD stress), and G = -L_ff⁻¹ L_fl, which maps leader positions to follower
targets (docs/algorithms.md §4.1, §4.2, §4.3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mavformation.arrays import frozen_array
from mavformation.config import LaplacianKind
from mavformation.errors import FormationError
from mavformation.formation.design import moving_vertices, suggest_edges
from mavformation.formation.shape import DIMENSION, FormationShape
from mavformation.formation.stress_select import (
    ProgressFn,
    StressSelection,
    equilibrium_matrix,
    select_stress,
)

FloatArray = NDArray[np.float64]

# Tolerance of the PSD and rank checks of the selected stress, relative to λ_max: round-off only (the
# selection already guarantees λ_min >= 1e-9 of the mean eigenvalue on the complement of span{1, r}).
_EIG_TOL = 1e-11

__all__ = ["FormationGraph", "build_graph", "equilibrium_matrix", "stress_matrix_of"]


@dataclass(frozen=True, slots=True)
class FormationGraph:
    """Weights of a validated formation.

    laplacian: (N, N) L, with L [r 1] = 0. For `stress` it is the symmetric PSD Ω, normalised so that
        λ_min(Ω_ff) = 1; for `directed_barycentric` leader rows are zero and follower rows sum to 0.
    damping: (N_f,) diagonal of D (follower order of `shape.followers`); all ones for `stress`.
    gain: (N_f, N_l) G = -L_ff⁻¹ L_fl; rows sum to 1, p_f* = G p_l.
    """

    shape: FormationShape
    kind: LaplacianKind
    laplacian: FloatArray
    damping: FloatArray
    gain: FloatArray

    def __post_init__(self) -> None:
        for name in ("laplacian", "damping", "gain"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), f"FormationGraph.{name}"))

    @property
    def l_ff(self) -> FloatArray:
        f = list(self.shape.followers)
        return np.asarray(self.laplacian[np.ix_(f, f)], dtype=np.float64)

    @property
    def l_fl(self) -> FloatArray:
        return np.asarray(self.laplacian[np.ix_(list(self.shape.followers), list(self.shape.leaders))],
                          dtype=np.float64)

    @property
    def consensus_matrix(self) -> FloatArray:
        """M = D L_ff, the follower block of eq. (10)'s dynamics."""
        return np.asarray(self.damping[:, None] * self.l_ff, dtype=np.float64)

    def follower_targets(self, leader_values: FloatArray) -> FloatArray:
        """G applied to (N_l, 2) leader positions (or velocities, accelerations) -> (N_f, 2)."""
        return np.asarray(self.gain @ np.asarray(leader_values, dtype=np.float64), dtype=np.float64)

    def complete(self, leader_values: FloatArray) -> FloatArray:
        """(N, 2) array with leaders' values and followers' G-images, in vehicle order."""
        out = np.zeros((self.shape.count, DIMENSION))
        out[list(self.shape.leaders)] = leader_values
        out[list(self.shape.followers)] = self.follower_targets(leader_values)
        return out


def stress_matrix_of(weights: FloatArray, incidence: FloatArray) -> FloatArray:
    """Ω = Hᵀ diag(ω) H."""
    return np.asarray(incidence.T @ (weights[:, None] * incidence), dtype=np.float64)


def _infeasible_message(shape: FormationShape, selection: StressSelection,
                        progress: ProgressFn | None) -> str:
    """Why no admissible stress exists on `shape.edges`, and which edges would make one exist."""
    needed = shape.count - DIMENSION - 1
    if selection.stress_dimension == 0:
        head = (f"formation.edges: no equilibrium stress exists for these {len(shape.edges)} edges (the "
                f"equilibrium matrix has full column rank); the graph is too sparse for this shape")
    else:
        assert selection.certificate is not None
        moving = ", ".join(str(i + 1) for i in moving_vertices(selection.certificate))
        head = (f"formation.edges: no equilibrium stress of these {len(shape.edges)} edges is positive "
                f"semidefinite with rank N-d-1 = {needed} (stress space of dimension "
                f"{selection.stress_dimension}, best λ_min/mean <= {selection.lambda_min:.2g}); the graph is "
                f"not universally rigid for this shape: vehicles {moving} can move non-affinely")
    assert selection.certificate is not None
    extra = suggest_edges(shape.positions_m, shape.edges, selection.certificate, progress)
    pairs = ", ".join(f"[{a + 1}, {b + 1}]" for a, b in extra)
    return (f"{head}. Adding the {len(extra)} edge(s) {pairs} makes one exist "
            f"(or omit formation.edges to generate a graph)")


def _stress_graph(shape: FormationShape, progress: ProgressFn | None) -> FormationGraph:
    n = shape.count
    f = list(shape.followers)
    selection = select_stress(shape.positions_m, shape.edges, progress=progress)
    if selection.weights is None:
        raise FormationError(_infeasible_message(shape, selection, progress))
    omega = stress_matrix_of(selection.weights, shape.incidence)
    eig = np.linalg.eigvalsh(omega)
    top = max(float(np.max(np.abs(eig))), 1e-300)
    rank = int(np.sum(eig > _EIG_TOL * top))
    needed = n - DIMENSION - 1
    if eig[0] < -_EIG_TOL * top or rank != needed:  # the selection's certificate failed to verify
        raise FormationError(
            f"formation.edges: the selected stress is not positive semidefinite with rank N-d-1 = {needed} "
            f"(eigenvalues {np.round(eig / top, 6).tolist()} relative, rank {rank}); the shape is too close "
            f"to degenerate"
        )
    eig_ff = np.linalg.eigvalsh(omega[np.ix_(f, f)])
    if eig_ff[0] <= _EIG_TOL * top:
        raise FormationError(
            f"formation: Ω_ff is not positive definite (λ_min = {eig_ff[0] / top:.3g} relative); "
            f"the leaders do not localise the followers"
        )
    omega = omega / eig_ff[0]
    omega = (omega + omega.T) / 2.0
    l_ff = omega[np.ix_(f, f)]
    l_fl = omega[np.ix_(f, list(shape.leaders))]
    return FormationGraph(shape=shape, kind="stress", laplacian=omega, damping=np.ones(len(f)),
                          gain=-np.linalg.solve(l_ff, l_fl))


def barycentric_laplacian(shape: FormationShape) -> FloatArray:
    """Directed signed Laplacian: each follower is the minimum-norm affine combination of its neighbours.

    Row i (follower): L_ii = 1, L_ij = -a_ij with Σ a_ij = 1 and Σ a_ij r_j = r_i; leader rows are zero
    (eq. 1), so L [r 1] = 0.
    """
    pos = shape.positions_m
    L = np.zeros((shape.count, shape.count))
    for i in shape.followers:
        nb = list(shape.neighbours(i))
        lifted = np.vstack([pos[nb].T, np.ones(len(nb))])
        if np.linalg.matrix_rank(lifted) < DIMENSION + 1:
            raise FormationError(
                f"formation.edges: the neighbours {[j + 1 for j in nb]} of follower {i + 1} are collinear; "
                f"a barycentric weight needs {DIMENSION + 1} neighbours spanning the plane"
            )
        a = np.linalg.lstsq(lifted, np.append(pos[i], 1.0), rcond=None)[0]
        L[i, i] = 1.0
        L[i, nb] = -a
    return L


def stabilising_diagonal(l_ff: FloatArray, max_halvings: int = 60) -> FloatArray:
    """Diagonal d with D L_ff positive stable (Fisher–Fuller / Ballantine, §4.3); ones if L_ff is."""
    n = l_ff.shape[0]
    if float(np.min(np.linalg.eigvals(l_ff).real)) > 1e-9:
        return np.ones(n)
    minors = [float(np.linalg.det(l_ff[:k, :k])) for k in range(1, n + 1)]
    if min(abs(m) for m in minors) < 1e-12:
        raise FormationError(
            f"formation: a leading principal minor of L_ff is zero ({np.round(minors, 9).tolist()}); "
            f"reorder the followers to build the stabilising diagonal D"
        )
    d = np.zeros(n)
    d[0] = np.sign(minors[0])
    for k in range(1, n):
        sign = np.sign(minors[k] / minors[k - 1])
        eps = 0.5
        for _ in range(max_halvings):
            d[k] = sign * eps
            block = d[: k + 1, None] * l_ff[: k + 1, : k + 1]
            if float(np.min(np.linalg.eigvals(block).real)) > 1e-9:
                break
            eps *= 0.5
        else:
            raise FormationError(f"formation: no stabilising diagonal entry found for follower index {k}")
    return d


def _directed_graph(shape: FormationShape) -> FormationGraph:
    L = barycentric_laplacian(shape)
    f, leaders = list(shape.followers), list(shape.leaders)
    l_ff = L[np.ix_(f, f)]
    if abs(float(np.linalg.det(l_ff))) < 1e-12:
        raise FormationError("formation: the barycentric L_ff is singular; the leaders do not localise "
                             "the followers over this directed graph")
    gain = np.asarray(-np.linalg.solve(l_ff, L[np.ix_(f, leaders)]), dtype=np.float64)
    return FormationGraph(shape=shape, kind="directed_barycentric", laplacian=L,
                          damping=stabilising_diagonal(l_ff), gain=gain)


def build_graph(shape: FormationShape, kind: LaplacianKind = "stress",
                progress: ProgressFn | None = None) -> FormationGraph:
    """Weights for `shape`: the normalised PSD stress matrix (default) or the directed barycentric variant.

    `progress` receives a line per step of the stress selection (the CLI shows them past one second).
    With every vehicle a leader there is nothing to weigh: the maneuver gives every target (L = 0).
    """
    if not shape.followers and kind in ("stress", "directed_barycentric"):
        n = shape.count
        return FormationGraph(shape=shape, kind=kind, laplacian=np.zeros((n, n)), damping=np.ones(0),
                              gain=np.zeros((0, len(shape.leaders))))
    if kind == "stress":
        return _stress_graph(shape, progress)
    if kind == "directed_barycentric":
        return _directed_graph(shape)
    raise FormationError(f"formation.laplacian: unknown kind {kind!r} (stress | directed_barycentric)")
