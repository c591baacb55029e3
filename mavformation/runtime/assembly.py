"""The assembly move: from the formation as it took off to the maneuver's first station, as one affine motion.

After take-off the vehicles stand in the nominal shape (heading east, unit scale) around some centre;
the maneuver starts at the tape's first station with heading θ(0) and scales s∥(0), s⊥(0). Moving every
vehicle straight to its first target could squeeze the shape during a rotation (a chord is shorter
than the arc), so the assembly interpolates the affine parameters themselves — centre, θ, s∥, s⊥ — with
a smoothstep. Every intermediate configuration is then the nominal shape rotated and scaled between
the two end scales, so the separation never drops below the smaller end's.

The vehicles never stand exactly in the nominal shape (take-off drift, a real fleet's spawn slots), so
the move starts from where they actually are: each vehicle's residual from the fitted shape is carried
along and faded out with the same smoothstep, (1 - λ) r_i. The first target is the vehicle's own
position (no jump) and the last the station's. `min_separation_m` is the smallest pairwise distance of
the planned move (sampled), the figure the run-time separation guard (guard.py) then protects.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mavformation.formation.control import Commands
from mavformation.formation.trajectory import Maneuver, station_targets

FloatArray = NDArray[np.float64]

MIN_DURATION_S = 2.0
# smoothstep peaks at 1.5x the mean speed; a rotation's arc is up to pi/2 times its chord
_DURATION_PER_M_S = 2.5
_DIFF_STEP_S = 1e-3
_CHECK_SAMPLES = 64  # samples of the planned move for its minimum separation


def _smoothstep(u: float) -> tuple[float, float]:
    """λ(u) = 3u² - 2u³ and dλ/du on u in [0, 1] (clamped)."""
    u = min(max(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u)


@dataclass(frozen=True, slots=True)
class Assembly:
    """Affine interpolation from (centre_from, θ_from, s = 1) to the maneuver's station 0 in `duration_s`."""

    offsets_m: FloatArray
    center_from_m: FloatArray
    center_to_m: FloatArray
    theta_from_rad: float
    theta_to_rad: float
    s_par_to: float
    s_perp_to: float
    duration_s: float
    fit_residual_m: float
    residuals_m: FloatArray  # (N, 2) where each vehicle stood off the fitted shape, faded out over the move
    min_separation_m: float = float("inf")

    @classmethod
    def to_maneuver(cls, maneuver: Maneuver, positions_xy_m: FloatArray, cruise_speed_m_s: float,
                    theta_from_rad: float = 0.0) -> Assembly:
        """From the vehicles' positions (N, 2), read as the nominal shape at heading `theta_from_rad`.

        The start centre is the least-squares fit of that shape to the positions; `fit_residual_m` is the
        largest vehicle distance from the fitted shape (large when the vehicles did not start in formation).
        """
        p = np.asarray(positions_xy_m, dtype=np.float64)
        c, s = np.cos(theta_from_rad), np.sin(theta_from_rad)
        rotated = maneuver.offsets_m @ np.array([[c, -s], [s, c]]).T
        center_from = np.mean(p - rotated, axis=0)
        residuals = p - center_from - rotated
        residual = float(np.max(np.hypot(*residuals.T)))
        end = maneuver.targets_at(0.0)
        distance = float(np.max(np.hypot(*(end - p).T)))
        duration = max(MIN_DURATION_S, _DURATION_PER_M_S * distance / cruise_speed_m_s)
        theta_to = float(maneuver.theta_rad[0])
        # rotate the short way round
        theta_to = theta_from_rad + float(np.angle(np.exp(1j * (theta_to - theta_from_rad))))
        plan = cls(offsets_m=np.array(maneuver.offsets_m), center_from_m=center_from,
                   center_to_m=np.array(maneuver.center_m[0]), theta_from_rad=theta_from_rad,
                   theta_to_rad=theta_to, s_par_to=float(maneuver.s_par[0]),
                   s_perp_to=float(maneuver.s_perp[0]), duration_s=duration, fit_residual_m=residual,
                   residuals_m=residuals)
        moves = np.stack([plan.targets_at(t) for t in np.linspace(0.0, duration, _CHECK_SAMPLES)])
        i, j = np.triu_indices(len(p), k=1)
        gaps = np.hypot(*(moves[:, i] - moves[:, j]).transpose(2, 0, 1)) if len(i) else np.array([np.inf])
        return dataclasses.replace(plan, min_separation_m=float(np.min(gaps)))

    def targets_at(self, elapsed_s: float) -> FloatArray:
        """(N, 2) targets after `elapsed_s` seconds of assembly."""
        lam, _ = _smoothstep(elapsed_s / self.duration_s)
        center = self.center_from_m + lam * (self.center_to_m - self.center_from_m)
        theta = self.theta_from_rad + lam * (self.theta_to_rad - self.theta_from_rad)
        s_par = 1.0 + lam * (self.s_par_to - 1.0)
        s_perp = 1.0 + lam * (self.s_perp_to - 1.0)
        shape = station_targets(center[None, :], np.array([theta]), np.array([s_par]), np.array([s_perp]),
                                self.offsets_m)[0]
        return np.asarray(shape + (1.0 - lam) * self.residuals_m, dtype=np.float64)

    def commands(self, elapsed_s: float, rate: float = 1.0) -> Commands:
        """Position and velocity (central difference) setpoints; no acceleration feed-forward. `rate`: how
        fast the assembly clock runs now (the separation guard, the vehicles' limits); velocity scales."""
        pos = self.targets_at(elapsed_s)
        ahead = self.targets_at(elapsed_s + _DIFF_STEP_S)
        behind = self.targets_at(max(elapsed_s - _DIFF_STEP_S, 0.0))
        span = _DIFF_STEP_S + min(elapsed_s, _DIFF_STEP_S)
        vel = rate * (ahead - behind) / span
        return Commands(position_m=pos, velocity_m_s=vel, acceleration_m_s2=np.zeros_like(pos))

    def done(self, elapsed_s: float) -> bool:
        return elapsed_s >= self.duration_s
