"""The offline maneuver as a value: per-station affine shape, speed profile and per-vehicle references.

`Maneuver` stores, at every tape station σ_k, the affine map A(σ) = R(θ) diag(s∥, s⊥) about the tape
point c(σ), the speed v(σ) and the arrival time t(σ). References for every vehicle follow from
p_i*(σ) = c(σ) + A(σ) b_i with the chain rule of docs/algorithms.md §5.5. Time along the maneuver is a
*progress clock* τ: dτ/dt = g(e_L), so σ̇ = v(σ) g(e_L) (§6.1) and the formation pauses when the leaders lag.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mavformation.arrays import frozen_array
from mavformation.config import ShapeMode

FloatArray = NDArray[np.float64]

# g(e_L) = clip(1 - (e_L - e0)/(e1 - e0), 0, 1) (§6.1).
PAUSE_START_M = 0.3
PAUSE_FULL_M = 1.0


def progress_gain(leader_error_m: float) -> float:
    """g(e_L): 1 while the worst leader error is below 0.3 m, 0 beyond 1.0 m, linear between."""
    return float(np.clip(1.0 - (leader_error_m - PAUSE_START_M) / (PAUSE_FULL_M - PAUSE_START_M), 0.0, 1.0))


@dataclass(frozen=True, slots=True)
class Reference:
    """Per-vehicle references in the core frame, each (N, 2): position m, velocity m/s, acceleration m/s²."""

    position_m: FloatArray
    velocity_m_s: FloatArray
    acceleration_m_s2: FloatArray


@dataclass(frozen=True, slots=True)
class ProgressStep:
    """Progress clock τ and the tape state it implies: σ (m), σ̇ (m/s), σ̈ (m/s²)."""

    time_s: float
    sigma_m: float
    sigma_dot_m_s: float
    sigma_ddot_m_s2: float


@dataclass(frozen=True, slots=True)
class Maneuver:
    """The formation's deformation and timing along a tape (K stations, N vehicles).

    sigma_m (K,), center_m (K, 2), theta_rad (K,), s_par (K,), s_perp (K,): the affine map at each station.
    offsets_m (N, 2): body offsets b_i = r_i - r_ref (r_ref: box centre in corridor mode, leader
        centroid in paper mode).
    speed_m_s (K,), time_s (K,): speed profile and arrival times (progress clock).
    footprint_clearance_m (K,): distance of the convex hull of the vehicle targets to the nearest obstacle.
    separation_m (K,): smallest pairwise target distance.
    """

    shape_mode: ShapeMode
    sigma_m: FloatArray
    center_m: FloatArray
    theta_rad: FloatArray
    s_par: FloatArray
    s_perp: FloatArray
    offsets_m: FloatArray
    speed_m_s: FloatArray
    time_s: FloatArray
    footprint_clearance_m: FloatArray
    separation_m: FloatArray
    safety_radius_m: float
    # Derived arrays (filled in __post_init__, never passed by callers): targets, dp*/dσ, d²p*/dσ², v v'.
    _targets: FloatArray = field(init=False, repr=False, compare=False)
    _d1: FloatArray = field(init=False, repr=False, compare=False)
    _d2: FloatArray = field(init=False, repr=False, compare=False)
    _accel: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("sigma_m", "center_m", "theta_rad", "s_par", "s_perp", "offsets_m", "speed_m_s",
                     "time_s", "footprint_clearance_m", "separation_m"):
            points = name in ("center_m", "offsets_m")
            # the clearance is +inf in a world without obstacles
            object.__setattr__(self, name, frozen_array(getattr(self, name), f"Maneuver.{name}",
                                                        shape_tail=(2,) if points else (),
                                                        finite=name != "footprint_clearance_m"))
        k = self.sigma_m.shape[0]
        for name in ("center_m", "theta_rad", "s_par", "s_perp", "speed_m_s", "time_s",
                     "footprint_clearance_m", "separation_m"):
            got = getattr(self, name).shape[0]
            if got != k:
                raise ValueError(f"Maneuver.{name}: expected {k} stations, got {got}")
        # Target arrays and their σ-derivatives (central differences on the certified profile, §5.5).
        targets = station_targets(self.center_m, self.theta_rad, self.s_par, self.s_perp, self.offsets_m)
        d1 = np.gradient(targets, self.sigma_m, axis=0)
        d2 = np.gradient(d1, self.sigma_m, axis=0)
        dv = np.gradient(self.speed_m_s, self.sigma_m)
        for name, value in (("_targets", targets), ("_d1", d1), ("_d2", d2), ("_accel", self.speed_m_s * dv)):
            object.__setattr__(self, name, frozen_array(value, f"Maneuver.{name}"))


    @property
    def count(self) -> int:
        return int(self.offsets_m.shape[0])

    @property
    def certified(self) -> bool:
        """Whether the footprint was certified (corridor mode); paper mode only measures it (§5.6)."""
        return self.shape_mode == "corridor"

    @property
    def length_m(self) -> float:
        return float(self.sigma_m[-1])

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1])

    @property
    def station_targets_m(self) -> FloatArray:
        """(K, N, 2) vehicle targets at every station."""
        return self._targets

    def _affine_along(self, sigma_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(A (K, 2, 2), c (K, 2)) at each σ_k: p_i* = c + A b_i with A = R(θ) diag(s∥, s⊥)
        (interpolated stations)."""
        s = np.clip(sigma_m, 0.0, self.length_m)
        theta = np.interp(s, self.sigma_m, self.theta_rad)
        c, si = np.cos(theta), np.sin(theta)
        par, perp = np.interp(s, self.sigma_m, self.s_par), np.interp(s, self.sigma_m, self.s_perp)
        A = np.stack([np.stack([c * par, -si * perp], axis=-1), np.stack([si * par, c * perp], axis=-1)],
                     axis=-2)
        center = np.stack([np.interp(s, self.sigma_m, self.center_m[:, 0]),
                           np.interp(s, self.sigma_m, self.center_m[:, 1])], axis=-1)
        return A, center

    def _interp(self, table: FloatArray, sigma_m: float) -> FloatArray:
        s = float(np.clip(sigma_m, 0.0, self.length_m))
        k = int(np.clip(np.searchsorted(self.sigma_m, s, side="right") - 1, 0, self.sigma_m.size - 2))
        w = (s - self.sigma_m[k]) / (self.sigma_m[k + 1] - self.sigma_m[k])
        return np.asarray((1.0 - w) * table[k] + w * table[k + 1], dtype=np.float64)

    def targets_along(self, sigma_m: FloatArray) -> FloatArray:
        """(K, N, 2) vehicle targets at each σ_k (the affine map there applied to the offsets)."""
        A, center = self._affine_along(sigma_m)
        return np.asarray(center[:, None, :] + np.einsum("nj,kij->kni", self.offsets_m, A), dtype=np.float64)

    def targets_at(self, sigma_m: float) -> FloatArray:
        """(N, 2) vehicle targets at σ."""
        return np.asarray(self.targets_along(np.array([sigma_m]))[0], dtype=np.float64)

    def targets_at_times(self, times_s: FloatArray) -> FloatArray:
        """(K, N, 2) vehicle targets at progress times τ_k: `targets_at(progress(τ).sigma_m)` for a whole
        horizon in one pass (the run-time guard predicts over ~15 of them every control tick)."""
        tau = np.clip(times_s, 0.0, self.duration_s)
        return self.targets_along(np.interp(tau, self.time_s, self.sigma_m))

    def reference(self, sigma_m: float, sigma_dot_m_s: float, sigma_ddot_m_s2: float) -> Reference:
        """ṗ* = p*' σ̇ and p̈* = p*'' σ̇² + p*' σ̈ (§5.5)."""
        d1 = self._interp(self._d1, sigma_m)
        d2 = self._interp(self._d2, sigma_m)
        return Reference(position_m=self.targets_at(sigma_m), velocity_m_s=d1 * sigma_dot_m_s,
                         acceleration_m_s2=d2 * sigma_dot_m_s**2 + d1 * sigma_ddot_m_s2)

    def progress(self, time_s: float, gain: float = 1.0, gain_rate_1_s: float = 0.0) -> ProgressStep:
        """Tape state at progress time τ, with σ̇ = v(σ)·g and σ̈ = v v'(σ)·g² + v(σ)·ġ (`gain_rate_1_s`;
        the progress law's own g(e_L) is taken as constant over a tick)."""
        tau = float(np.clip(time_s, 0.0, self.duration_s))
        sigma = float(np.interp(tau, self.time_s, self.sigma_m))
        speed = float(np.interp(sigma, self.sigma_m, self.speed_m_s))
        accel = float(np.interp(sigma, self.sigma_m, self._accel))
        return ProgressStep(time_s=tau, sigma_m=sigma, sigma_dot_m_s=speed * gain,
                            sigma_ddot_m_s2=accel * gain * gain + speed * gain_rate_1_s)

    def advance(self, step: ProgressStep, leader_error_m: float, dt_s: float, rate: float = 1.0,
                rate_dot_1_s: float = 0.0) -> ProgressStep:
        """The online progress law σ̇ = v(σ)·g(e_L)·r as one pure step of length dt_s; r ∈ [0, 1] is the
        runtime's time scale (vehicle limits, the separation guard): speed scales with r, acceleration r²,
        and a changing r (ṙ = `rate_dot_1_s`) adds v ṙ g to σ̈, so the references' acceleration
        feed-forward includes the slow-down instead of leaving it to the tracking error."""
        g = progress_gain(leader_error_m)
        gain = g * float(np.clip(rate, 0.0, 1.0))
        return self.progress(step.time_s + gain * max(dt_s, 0.0), gain, g * rate_dot_1_s)

    def reference_at_time(self, time_s: float) -> Reference:
        """Nominal (never paused) references as functions of time."""
        step = self.progress(time_s)
        return self.reference(step.sigma_m, step.sigma_dot_m_s, step.sigma_ddot_m_s2)


def station_targets(center_m: FloatArray, theta_rad: FloatArray, s_par: FloatArray, s_perp: FloatArray,
                    offsets_m: FloatArray) -> FloatArray:
    """(K, N, 2) targets c_k + R(θ_k) diag(s∥_k, s⊥_k) b_i."""
    local_x = s_par[:, None] * offsets_m[None, :, 0]
    local_y = s_perp[:, None] * offsets_m[None, :, 1]
    c, s = np.cos(theta_rad)[:, None], np.sin(theta_rad)[:, None]
    x = center_m[:, None, 0] + c * local_x - s * local_y
    y = center_m[:, None, 1] + s * local_x + c * local_y
    return np.stack([x, y], axis=-1)


def maneuver_summary(maneuver: Maneuver) -> dict[str, float]:
    """Numbers for `mavformation plan`: duration, shape ranges, certified clearance, separation."""
    return {
        "duration_s": maneuver.duration_s,
        "length_m": maneuver.length_m,
        "s_perp_min": float(np.min(maneuver.s_perp)),
        "s_perp_max": float(np.max(maneuver.s_perp)),
        "s_par_min": float(np.min(maneuver.s_par)),
        "s_par_max": float(np.max(maneuver.s_par)),
        "theta_min_rad": float(np.min(maneuver.theta_rad)),
        "theta_max_rad": float(np.max(maneuver.theta_rad)),
        "min_footprint_clearance_m": float(np.min(maneuver.footprint_clearance_m)),
        "min_separation_m": float(np.min(maneuver.separation_m)),
    }


def references_to_json(maneuver: Maneuver, sample_dt_s: float = 0.1) -> dict[str, object]:
    """JSON-ready per-vehicle references sampled every `sample_dt_s` of nominal time (core frame, ENU)."""
    if not sample_dt_s > 0.0:
        raise ValueError(f"sample_dt_s: must be > 0 (got {sample_dt_s!r})")
    times = np.arange(0.0, maneuver.duration_s + 0.5 * sample_dt_s, sample_dt_s)
    refs = [maneuver.reference_at_time(float(t)) for t in times]
    vehicles = []
    for i in range(maneuver.count):
        vehicles.append({
            "index": i,
            "position_m": [r.position_m[i].round(4).tolist() for r in refs],
            "velocity_m_s": [r.velocity_m_s[i].round(4).tolist() for r in refs],
            "acceleration_m_s2": [r.acceleration_m_s2[i].round(4).tolist() for r in refs],
        })
    sigma = np.array([maneuver.progress(float(t)).sigma_m for t in times])

    def signal(values: FloatArray, digits: int) -> list[float]:
        return [round(float(x), digits) for x in np.interp(sigma, maneuver.sigma_m, values)]

    return {
        "frame": "core ENU (x east, y north), metres",
        "shape_mode": maneuver.shape_mode,
        "time_s": times.round(4).tolist(),
        "sigma_m": sigma.round(4).tolist(),
        "theta_rad": signal(maneuver.theta_rad, 5),
        "s_par": signal(maneuver.s_par, 5),
        "s_perp": signal(maneuver.s_perp, 5),
        "vehicles": vehicles,
    }
