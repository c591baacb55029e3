"""Formation metrics of docs/algorithms.md §7: δpf, separation, clearance, shape signals.

All inputs are (N, 2) core-frame positions in vehicle order; nothing here has side effects, so the
runtime, the telemetry sink and the benchmarks compute the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mavformation.formation.stress import FormationGraph
from mavformation.formation.trajectory import Maneuver
from mavformation.world import World

FloatArray = NDArray[np.float64]


def formation_error_m(graph: FormationGraph, positions_m: FloatArray,
                      leader_positions_m: FloatArray | None = None) -> float:
    """δpf = ‖p_f - G p_l‖ over the stacked follower vector (§7).

    With `leader_positions_m` None the actual leader positions are used (dpf_actual, Zhao); pass the
    commanded leader targets (N_l, 2) for the paper's eq. (11) variant (dpf_cmd).
    """
    p = np.asarray(positions_m, dtype=np.float64)
    leaders = p[list(graph.shape.leaders)] if leader_positions_m is None else leader_positions_m
    return float(np.linalg.norm(p[list(graph.shape.followers)] - graph.follower_targets(leaders)))


def min_separation_m(positions_m: FloatArray) -> float:
    """Smallest distance between any two vehicles."""
    p = np.asarray(positions_m, dtype=np.float64)
    dist = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
    return float(np.min(dist[np.triu_indices(p.shape[0], k=1)]))


def min_separation_over_m(track_m: FloatArray, max_distances: int = 4_000_000) -> float:
    """Smallest distance between any two vehicles over a (T, N, 2) track, exact, in chunks of ticks so
    memory stays ~`max_distances` floats (one (T, N, N) array is 1.7 GB for 200 vehicles and 2700 ticks)."""
    track = np.asarray(track_m, dtype=np.float64)
    i, j = np.triu_indices(track.shape[1], k=1)
    step = max(1, max_distances // max(1, i.size))
    best = np.inf
    for k in range(0, track.shape[0], step):
        block = track[k:k + step]
        gap = np.hypot(block[:, i, 0] - block[:, j, 0], block[:, i, 1] - block[:, j, 1])
        best = min(best, float(np.min(gap)))
    return best


def vehicle_clearance_m(world: World, positions_m: FloatArray) -> float:
    """Smallest distance of any vehicle centre to the raw obstacles (subtract r_a for the disk)."""
    return float(np.min(world.distance(positions_m)))


def footprint_clearance_m(world: World, positions_m: FloatArray) -> float:
    """Distance of the vehicles' convex hull to the raw obstacles (0 if an obstacle is inside it)."""
    return float(world.polygon_distance(positions_m))


@dataclass(frozen=True, slots=True)
class ShapeSignals:
    """θ (rad), s∥, s⊥ and sc = sqrt(s∥ s⊥) of the commanded shape at a tape station (§7)."""

    theta_rad: float
    s_par: float
    s_perp: float

    @property
    def sc(self) -> float:
        return float(np.sqrt(self.s_par * self.s_perp))


def shape_signals(maneuver: Maneuver, sigma_m: float) -> ShapeSignals:
    s = float(np.clip(sigma_m, 0.0, maneuver.length_m))
    return ShapeSignals(theta_rad=float(np.interp(s, maneuver.sigma_m, maneuver.theta_rad)),
                        s_par=float(np.interp(s, maneuver.sigma_m, maneuver.s_par)),
                        s_perp=float(np.interp(s, maneuver.sigma_m, maneuver.s_perp)))
