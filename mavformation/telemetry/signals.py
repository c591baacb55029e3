"""The paper's scalar signals recomputed from vehicle positions (tlog replay, reports, or a runtime
that wants them from one place).

Inputs are core-frame positions (x east, y north) in formation order, one row per vehicle, for T
samples: arrays (T, N, 2). δpf and separation are `formation.metrics` applied per sample (so replay,
reports and the live runtime agree): δpf with actual leader positions (`dpf_actual`) or the
leaders' commanded positions (`dpf_cmd`). The centroid is the leaders' centroid
when the formation is known (as the flight runtime computes it), else the mean of all vehicles; the
closest-vehicle clearance subtracts the vehicle radius (distance from the disk).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mavformation.formation import metrics

FloatArray = NDArray[np.float64]


def min_separation_m(positions_m: FloatArray) -> FloatArray:
    """(T, N, 2) -> (T,) smallest centre-to-centre distance between any two vehicles."""
    p = np.asarray(positions_m, dtype=np.float64)
    if p.shape[1] < 2:
        return np.full(p.shape[0], np.nan)
    return np.array([metrics.min_separation_m(sample) for sample in p])


def formation_error_m(positions_m: FloatArray, graph: Any,
                      leader_positions_m: FloatArray | None = None) -> FloatArray:
    """δpf (T,) per sample (`formation.metrics.formation_error_m`); `leader_positions_m` (T, N_l, 2)
    replaces the actual leader positions (the commanded variant)."""
    p = np.asarray(positions_m, dtype=np.float64)
    if leader_positions_m is None:
        return np.array([metrics.formation_error_m(graph, sample) for sample in p])
    return np.array([metrics.formation_error_m(graph, sample, lead)
                     for sample, lead in zip(p, np.asarray(leader_positions_m), strict=True)])


def clearances_m(world: Any, positions_m: FloatArray, vehicle_radius_m: float,
                 centroid_of: Sequence[int] | None = None) -> tuple[FloatArray, FloatArray]:
    """(centroid clearance (T,), closest-vehicle clearance (T,)) against `world.distance`; the
    centroid is over the vehicles `centroid_of` (all by default)."""
    p = np.asarray(positions_m, dtype=np.float64)
    t, n = p.shape[0], p.shape[1]
    rows = list(centroid_of) if centroid_of is not None else list(range(n))
    centroid = np.asarray(world.distance(p[:, rows].mean(axis=1)), dtype=np.float64)
    each = np.asarray(world.distance(p.reshape(-1, 2)), dtype=np.float64).reshape(t, n)
    return centroid, each.min(axis=1) - vehicle_radius_m


def affine_shape(positions_m: FloatArray, offsets_m: FloatArray) -> dict[str, FloatArray]:
    """Fit p_i = c + A b_i by least squares at each sample and split A = R(θ) P (polar decomposition):
    θ, s∥ = P[0, 0], s⊥ = P[1, 1] (body x forward, y left) and sc = sqrt(|det A|), i.e. the rotation
    and scales the formation actually flew. `offsets_m` (N, 2) are the nominal body offsets b_i."""
    p = np.asarray(positions_m, dtype=np.float64)
    b = np.asarray(offsets_m, dtype=np.float64)
    design = np.c_[np.ones(b.shape[0]), b]  # (N, 3): [1, bx, by]
    pinv = np.linalg.pinv(design)  # (3, N)
    coef = np.einsum("kn,tnd->tkd", pinv, p)  # (T, 3, 2): c, then rows of A^T
    a = np.transpose(coef[:, 1:, :], (0, 2, 1))  # (T, 2, 2): columns = images of body axes
    u, sv, vt = np.linalg.svd(a)
    rot = u @ vt
    flip = np.linalg.det(rot) < 0  # a mirrored fit: keep R proper, absorb the flip into P
    u[flip, :, -1] *= -1.0
    sv[flip, -1] *= -1.0
    rot = u @ vt
    sym = np.einsum("tji,tj,tjk->tik", vt, sv, vt)  # P = V Σ V^T
    theta = np.unwrap(np.arctan2(rot[:, 1, 0], rot[:, 0, 0]))
    return {"theta_rad": theta, "s_par": sym[:, 0, 0], "s_perp": sym[:, 1, 1],
            "sc": np.sqrt(np.abs(np.linalg.det(a)))}


def compute_signals(positions_m: FloatArray, *, world: Any = None, graph: Any = None,
                    vehicle_radius_m: float = 0.0,
                    leader_setpoints_m: FloatArray | None = None) -> dict[str, FloatArray]:
    """All signals available from positions: min separation always; clearances with a world; δpf
    (actual, and commanded if leader setpoints are given) with a formation graph (`graph.gain`,
    `graph.shape.leaders`, `graph.shape.followers`)."""
    p = np.asarray(positions_m, dtype=np.float64)
    out: dict[str, FloatArray] = {"min_separation_m": min_separation_m(p)}
    if world is not None and len(world.obstacles) > 0:
        leaders = graph.shape.leaders if graph is not None else None
        out["clearance_centroid_m"], out["clearance_closest_m"] = clearances_m(world, p, vehicle_radius_m,
                                                                               leaders)
    if graph is not None:
        out["dpf_actual"] = formation_error_m(p, graph)
        if leader_setpoints_m is not None:
            out["dpf_cmd"] = formation_error_m(p, graph, leader_setpoints_m)
    return out
