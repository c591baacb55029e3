"""Choosing the equilibrium stress: the SDP of Zhao's design condition, solved by a barrier method.

Zhao's condition (docs/algorithms.md §4.1) asks for a stress ω of the graph (E ω = 0) whose matrix
Ω = Hᵀ diag(ω) H is positive semidefinite of rank N − d − 1. With Q an orthonormal basis of the
complement of span{1, r} (N × k, k = N − d − 1) and g_e = Qᵀ h_e for each edge, the matrix restricted to
that complement is X(ω) = Σ_e ω_e g_e g_eᵀ, so the condition is X(ω) ≻ 0. We solve

    maximise t   subject to   X(ω) ⪰ t I,   E ω = 0,   Σ_e ω_e = k / 2   (tr Ω = k: mean eigenvalue 1)

a semidefinite programme (Zhao solves the feasibility form with an LMI solver). It is solved here by a
primal log-barrier path-following method (Boyd & Vandenberghe, *Convex Optimization*, §11.6): for a
growing weight s, Newton's method maximises s·t + log det(X(ω) − t I) over the stress space. The edge
structure makes each Newton step cheap: with Z = (X − tI)⁻¹ and K = G Z Gᵀ (m × m), the gradient is
diag(K) and the Hessian −K∘K, so a step costs O(m² k) — no dense PSD cone, no new dependency.

The central path gives both answers: t > 0 is a stress with λ_min ≥ t; and t + k/s bounds the optimum
from above, so when that bound falls below the tolerance no such stress exists, and Y = Z / tr Z is the
certificate (Y ⪰ 0, tr Y = 1, ⟨X(ω), Y⟩ = 0 on the stress space): a "flex" of the framework in higher
dimension that no stress resists. Pairs of vertices that Y pulls apart are where edges are missing.
The result is deterministic (no random starts) and is the stress of largest λ_min up to `gap_rel`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import LinAlgError, cho_factor, cho_solve, null_space

FloatArray = NDArray[np.float64]
ProgressFn = Callable[[str], None]

DIMENSION = 2
# A stress is accepted when its smallest eigenvalue on the complement is at least this fraction of the
# mean eigenvalue: well above round-off (~1e-13 of the largest), below what valid but slack designs reach
# (a ring of 60 vehicles: 6e-8; a 10 x 20 grid: 1e-4). Graphs with no such stress stop near 1e-10.
MIN_RELATIVE_LAMBDA = 1e-9
_GAP_REL = 1e-2  # stop when the optimum is known to within 1 % of the current λ_min
_GROWTH = 8.0  # barrier weight factor per outer iteration
_MAX_NEWTON = 400
_CENTRED = 1e-6  # Newton decrement at which a point counts as centred


@dataclass(frozen=True, slots=True)
class StressSelection:
    """weights: (m,) the chosen ω (tr Ω = N − d − 1), or None when no admissible stress exists.

    lambda_min: the chosen stress's smallest eigenvalue on the complement of span{1, r} (mean 1), or,
        when infeasible, an upper bound on the best achievable one.
    certificate: when infeasible, the (N, N) PSD matrix Q Y Qᵀ that every stress of the graph is
        orthogonal to (its large pair distances say which vertices move non-affinely); else None.
    stress_dimension: q, the dimension of the stress space; newton_steps: work done.
    """

    weights: FloatArray | None
    lambda_min: float
    certificate: FloatArray | None
    stress_dimension: int
    newton_steps: int

    @property
    def feasible(self) -> bool:
        return self.weights is not None


def equilibrium_matrix(positions_m: FloatArray, edges: tuple[tuple[int, int], ...]) -> FloatArray:
    """E (N·d × m): E ω = 0 ⇔ Σ_j ω_ij (r_j - r_i) = 0 at every vertex (§4.2)."""
    n = positions_m.shape[0]
    E = np.zeros((n * DIMENSION, len(edges)))
    for k, (i, j) in enumerate(edges):
        delta = positions_m[j] - positions_m[i]
        E[i * DIMENSION:(i + 1) * DIMENSION, k] -= delta
        E[j * DIMENSION:(j + 1) * DIMENSION, k] += delta
    return E


def affine_complement(positions_m: FloatArray) -> FloatArray:
    """Q (N × (N − d − 1)): orthonormal basis of the complement of span{1, r_x, r_y}."""
    n = positions_m.shape[0]
    scale = max(1.0, float(np.max(np.abs(positions_m))))
    return np.asarray(null_space(np.hstack([positions_m / scale, np.ones((n, 1))]).T), dtype=np.float64)


class _Barrier:
    """log det(X(ω) − t I) with its derivatives, for ω = ω0 + D z (D spans the trace-0 stresses)."""

    def __init__(self, edge_vectors: FloatArray, omega0: FloatArray, directions: FloatArray) -> None:
        self.G = edge_vectors  # (m, k)
        self.omega0 = omega0
        self.D = directions  # (m, p)
        self.eye = np.eye(edge_vectors.shape[1])

    def matrix(self, z: FloatArray) -> FloatArray:
        """X(ω0 + D z) (X is linear in z: a line search only adds multiples of X(D step))."""
        return self.stress_part(self.omega0 + self.D @ z)

    def stress_part(self, omega: FloatArray) -> FloatArray:
        return np.asarray(self.G.T @ (omega[:, None] * self.G), dtype=np.float64)

    def logdet(self, X: FloatArray) -> float:
        """log det X, −inf outside the cone."""
        try:
            factor = cho_factor(X, lower=True, check_finite=False)
        except LinAlgError:
            return -np.inf
        return float(2.0 * np.sum(np.log(np.diag(factor[0]))))

    def newton(self, X: FloatArray, t: float, s: float) -> tuple[FloatArray, float, FloatArray]:
        """(Newton step on (z, t) for s·t + log det(X − tI), decrement², Z = (X − tI)⁻¹) at X ≻ tI."""
        factor = cho_factor(X - t * self.eye, lower=True, check_finite=False)
        Z = cho_solve(factor, self.eye, check_finite=False)
        A = self.G @ Z  # rows Z g_e
        grad_omega = np.einsum("ij,ij->i", A, self.G)  # g_eᵀ Z g_e
        cross = np.einsum("ij,ij->i", A, A)  # g_eᵀ Z² g_e
        K = A @ self.G.T
        hess_zz = -self.D.T @ ((K * K) @ self.D)
        hess_zt = self.D.T @ cross
        hess_tt = -float(np.sum(Z * Z))
        grad = np.append(self.D.T @ grad_omega, s - float(np.trace(Z)))
        hess = np.block([[hess_zz, hess_zt[:, None]], [hess_zt[None, :], np.array([[hess_tt]])]])
        step = np.linalg.solve(-hess, grad)
        return step, float(grad @ step), Z


def select_stress(positions_m: FloatArray, edges: tuple[tuple[int, int], ...], *,
                  optimise: bool = True, progress: ProgressFn | None = None) -> StressSelection:
    """The stress of largest λ_min on the complement of span{1, r} (within 1 %), or a certificate that
    none has λ_min ≥ MIN_RELATIVE_LAMBDA. With `optimise=False` it stops at the first admissible stress
    (a feasibility test, for suggesting edges)."""
    pos = np.asarray(positions_m, dtype=np.float64)
    n, m = pos.shape[0], len(edges)
    k = n - DIMENSION - 1
    Q = affine_complement(pos)
    first = np.array([a for a, _ in edges], dtype=np.intp)
    second = np.array([b for _, b in edges], dtype=np.intp)
    G = Q[second] - Q[first]  # (m, k): g_e = Qᵀ (e_j − e_i)
    basis = null_space(equilibrium_matrix(pos, edges)) if m else np.zeros((0, 0))
    q = basis.shape[1]
    trace_dir = basis.T @ np.ones(m) if q else np.zeros(0)

    def infeasible(bound: float, Y: FloatArray, steps: int) -> StressSelection:
        return StressSelection(None, bound, Q @ Y @ Q.T, q, steps)

    if q == 0 or float(np.linalg.norm(trace_dir)) < 1e-9 * np.sqrt(m):
        # no stress, or only trace-0 ones: no nonzero PSD stress; every stress is orthogonal to I / k
        return infeasible(0.0, np.eye(k) / k, 0)
    omega0 = basis @ (trace_dir * (0.5 * k / float(trace_dir @ trace_dir)))
    directions = basis @ null_space(trace_dir[None, :])
    barrier = _Barrier(G, omega0, directions)
    eig, vec = np.linalg.eigh(barrier.matrix(np.zeros(directions.shape[1])))
    if directions.shape[1] == 0:  # q = 1: the stress is fixed up to scale, and the trace fixes its sign
        if eig[0] >= MIN_RELATIVE_LAMBDA:
            return StressSelection(omega0, float(eig[0]), None, q, 0)
        return infeasible(float(eig[0]), np.outer(vec[:, 0], vec[:, 0]), 0)
    z, t = np.zeros(directions.shape[1]), float(eig[0]) - 1.0
    X = barrier.matrix(z)
    eye = barrier.eye
    s = float(np.sum(1.0 / (eig - t)))  # makes the start (near-)centred in t
    steps = 0
    while steps < _MAX_NEWTON:
        for _ in range(50):
            step, decrement, Z = barrier.newton(X, t, s)
            steps += 1
            dX, dt = barrier.stress_part(directions @ step[:-1]), float(step[-1])
            start = s * t + barrier.logdet(X - t * eye)
            alpha = 1.0
            while alpha > 1e-12:
                value = s * (t + alpha * dt) + barrier.logdet(X + alpha * dX - (t + alpha * dt) * eye)
                if value >= start + 0.25 * alpha * decrement:
                    break
                alpha *= 0.5
            z, t, X = z + alpha * step[:-1], t + alpha * dt, X + alpha * dX
            if progress is not None:
                progress(f"stress selection: Newton step {steps}, λ_min {t:.3g} (bound {t + k / s:.3g})")
            if decrement < _CENTRED or (not optimise and t >= MIN_RELATIVE_LAMBDA) or steps >= _MAX_NEWTON:
                break
        if t >= MIN_RELATIVE_LAMBDA and (not optimise or k / s <= _GAP_REL * t):
            break
        if t + k / s < MIN_RELATIVE_LAMBDA:
            return infeasible(t + k / s, Z / float(np.trace(Z)), steps)
        s *= _GROWTH
    if t < MIN_RELATIVE_LAMBDA:  # out of steps without a verdict: report the best bound we have
        return infeasible(t + k / s, Z / float(np.trace(Z)), steps)
    omega = omega0 + directions @ z
    return StressSelection(omega, float(np.linalg.eigvalsh(barrier.matrix(z))[0]), None, q, steps)
