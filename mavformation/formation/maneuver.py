"""Build the offline maneuver along a path tape: shape profiles, footprint certificate, speed profile.

Two shape modes (ALGORITHMS.md §5):
* `corridor` (default, §5.3): A = R(ψ) diag(s∥, s⊥) about the box centre; the lateral scale comes from
  the free width on each side (rays), is slope-limited and eroded-then-averaged, and every station's
  footprint (convex hull of the targets, buffered by r_safe) is certified against the raw obstacles
  and the bounds, with bisection repair. Stations that cannot be repaired produce a `ReplanRequest`.
* `paper` (§5.2, corrected eq. 5–8): uniform scale clip(d/kd_max, sc_min, 1) from the reference
  point's obstacle distance and θ from the look-ahead chord, about the leader centroid, absolute (no
  drift); its footprint is measured, not certified.
The result is a `Maneuver` (trajectory.py) or a `ReplanRequest` value: the caller re-plans.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mavformation.config import FormationConfig, MotionConfig
from mavformation.formation.profiles import safe_scale_profile, speed_profile, time_table
from mavformation.formation.shape import FormationShape
from mavformation.formation.trajectory import Maneuver, station_targets
from mavformation.geometry import Circle
from mavformation.tape import PathTape
from mavformation.world import World

FloatArray = NDArray[np.float64]

RAY_CAP_M = 20.0  # W_cap of §5.3.2
REPLAN_RADIUS_M = 3.0  # O_extra = disk of 3 m at an infeasible station (§5.3.5)
LOOKAHEAD_M = 1.0  # L_a of the paper mode (§5.2)
_BISECTION_STEPS = 8
_MAX_REPAIR_ROUNDS = 30


@dataclass(frozen=True, slots=True)
class ReplanRequest:
    """No certified maneuver exists on this tape: add `extra_obstacles` to the world and plan again.

    stations_m: arc lengths of the infeasible stations (one representative per 3 m).
    """

    extra_obstacles: tuple[Circle, ...]
    stations_m: tuple[float, ...]
    reason: str = "formation_infeasible"


def _separation(offsets_m: FloatArray, s_par: FloatArray, s_perp: FloatArray) -> FloatArray:
    """(K,) smallest pairwise distance of diag(s∥, s⊥) b (rotation does not change distances)."""
    iu = np.triu_indices(offsets_m.shape[0], k=1)
    diff = offsets_m[iu[0]] - offsets_m[iu[1]]
    dist = np.hypot(s_par[:, None] * diff[None, :, 0], s_perp[:, None] * diff[None, :, 1])
    return np.asarray(dist.min(axis=1), dtype=np.float64)


@dataclass(frozen=True, slots=True)
class _Certifier:
    """Checks station k's footprint: hull clearance >= r_safe, inside the bounds, pairs >= d_sep.

    Per station only the obstacles that can come within r_safe of the formation's reach disk are
    tested exactly (`_local[k]`); the others are at least `_far[k]` from the hull.
    """

    world: World
    centers_m: FloatArray
    offsets_m: FloatArray
    safety_radius_m: float
    separation_m: float
    _local: tuple[World, ...] = field(init=False, repr=False)
    _far: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        reach = float(np.max(np.hypot(self.offsets_m[:, 0], self.offsets_m[:, 1])))  # scales are <= 1
        k = self.centers_m.shape[0]
        per_obstacle = (np.stack([o.signed_distance(self.centers_m) for o in self.world.obstacles])
                        if self.world.obstacles else np.full((0, k), np.inf))
        near = per_obstacle < reach + self.safety_radius_m
        local = tuple(World(self.world.bounds, tuple(o for o, hit in zip(self.world.obstacles, near[:, j],
                                                                          strict=True) if hit))
                      for j in range(k))
        far = np.where(near, np.inf, per_obstacle).min(axis=0, initial=np.inf) - reach
        object.__setattr__(self, "_local", local)
        object.__setattr__(self, "_far", far)

    def clearance(self, k: int, theta: float, s_par: float, s_perp: float) -> float:
        """Distance of the targets' convex hull to the obstacles (0 if it leaves the shrunk bounds)."""
        targets = station_targets(self.centers_m[k][None, :], np.array([theta]), np.array([s_par]),
                                  np.array([s_perp]), self.offsets_m)[0]
        inner = self.world.bounds.shrink(self.safety_radius_m)
        if not bool(np.all(inner.contains(targets))):
            return 0.0
        local = self._local[k]
        exact = float(local.polygon_distance(targets)) if local.obstacles else np.inf
        return float(min(exact, self._far[k]))

    def passes(self, k: int, theta: float, s_par: float, s_perp: float,
               clearance_m: float | None = None) -> bool:
        sep = _separation(self.offsets_m, np.array([s_par]), np.array([s_perp]))[0]
        if sep < self.separation_m - 1e-9:
            return False
        if clearance_m is None:
            clearance_m = self.clearance(k, theta, s_par, s_perp)
        return clearance_m >= self.safety_radius_m

    def repair(self, k: int, theta: float, s_par: float, s_perp: float, *,
               s_par_min: float, s_perp_min: float) -> tuple[float, float] | None:
        """Largest (s∥, s⊥) that passes: bisect s⊥ first, then s∥ at s⊥,min (§5.3.5); None if infeasible."""
        if self.passes(k, theta, s_par, s_perp_min):
            lo, hi = s_perp_min, s_perp
            for _ in range(_BISECTION_STEPS):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if self.passes(k, theta, s_par, mid) else (lo, mid)
            return s_par, lo
        if not self.passes(k, theta, s_par_min, s_perp_min):
            return None
        lo, hi = s_par_min, s_par
        for _ in range(_BISECTION_STEPS):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self.passes(k, theta, mid, s_perp_min) else (lo, mid)
        return lo, s_perp_min


def lateral_free_width(world: World, tape: PathTape) -> tuple[FloatArray, FloatArray]:
    """(w_L, w_R): free distance from each tape point along ±normal to an obstacle or the bounds (§5.3.2)."""
    normal = np.stack([-np.sin(tape.heading_rad), np.cos(tape.heading_rad)], axis=1)
    left = world.ray_distance(tape.xy_m, normal, RAY_CAP_M)
    right = world.ray_distance(tape.xy_m, -normal, RAY_CAP_M)
    return np.asarray(left, dtype=np.float64), np.asarray(right, dtype=np.float64)


def required_lateral_scale(tape: PathTape, *, width_left_m: FloatArray, width_right_m: FloatArray,
                           offsets_m: FloatArray, s_par: FloatArray, safety_radius_m: float) -> FloatArray:
    """s⊥,req(σ) = min(1, (w(σ_i) - r_safe)/|y_i|) over agents at stations σ_i = σ + s∥ x_i (§5.3.3)."""
    req = np.ones(tape.s_m.shape)
    for x_i, y_i in offsets_m:
        if abs(y_i) < 1e-9:
            continue
        sigma_i = np.clip(tape.s_m + s_par * x_i, 0.0, tape.length_m)
        width = np.interp(sigma_i, tape.s_m, width_left_m if y_i > 0 else width_right_m)
        req = np.minimum(req, (width - safety_radius_m) / abs(y_i))
    return req


def _spacing(tape: PathTape) -> float:
    return float(np.mean(np.diff(tape.s_m)))


def _replan_request(tape: PathTape, bad: list[int]) -> ReplanRequest:
    centers: list[Circle] = []
    stations: list[float] = []
    for k in bad:
        point = tape.xy_m[k]
        if all(np.hypot(*(point - c.center_xy_m)) >= REPLAN_RADIUS_M for c in centers):
            centers.append(Circle(point, REPLAN_RADIUS_M))
            stations.append(float(tape.s_m[k]))
    return ReplanRequest(extra_obstacles=tuple(centers), stations_m=tuple(stations))


def _corridor_profiles(world: World, tape: PathTape, offsets_m: FloatArray, config: FormationConfig,
                       motion: MotionConfig) -> tuple[FloatArray, FloatArray, FloatArray] | ReplanRequest:
    """s∥, s⊥ and the certified footprint clearance per station, or the stations that cannot fit."""
    certifier = _Certifier(world, tape.xy_m, offsets_m, config.safety_radius_m, config.separation_m)
    spacing = _spacing(tape)
    width_left, width_right = lateral_free_width(world, tape)
    cap_par = np.ones(tape.s_m.shape)
    cap_perp = np.ones(tape.s_m.shape)
    s_par = safe_scale_profile(cap_par, config.s_par_min, motion, spacing)
    clearance = np.full(tape.s_m.shape, -1.0)
    checked_par = np.full(tape.s_m.shape, np.nan)
    checked_perp = np.full(tape.s_m.shape, np.nan)
    for _ in range(_MAX_REPAIR_ROUNDS):
        geometric = required_lateral_scale(tape, width_left_m=width_left, width_right_m=width_right,
                                           offsets_m=offsets_m, s_par=s_par,
                                           safety_radius_m=config.safety_radius_m)
        s_perp = safe_scale_profile(np.minimum(geometric, cap_perp), config.s_perp_min, motion, spacing)
        s_par = safe_scale_profile(cap_par, config.s_par_min, motion, spacing)
        bad: list[int] = []
        failing = False
        for k in np.flatnonzero((s_par != checked_par) | (s_perp != checked_perp)):
            theta = float(tape.heading_rad[k])
            checked_par[k], checked_perp[k] = s_par[k], s_perp[k]
            clearance[k] = certifier.clearance(int(k), theta, s_par[k], s_perp[k])
            if certifier.passes(int(k), theta, s_par[k], s_perp[k], clearance[k]):
                continue
            failing = True
            fixed = certifier.repair(int(k), theta, s_par[k], s_perp[k], s_par_min=config.s_par_min,
                                     s_perp_min=config.s_perp_min)
            if fixed is None:
                bad.append(int(k))
            else:
                cap_par[k], cap_perp[k] = min(cap_par[k], fixed[0]), min(cap_perp[k], fixed[1])
        if bad:
            return _replan_request(tape, bad)
        if not failing:
            return s_par, s_perp, clearance
    stuck = [int(k) for k in range(tape.s_m.size)
             if not certifier.passes(k, float(tape.heading_rad[k]), s_par[k], s_perp[k])]
    return _replan_request(tape, stuck)


def _paper_profiles(world: World, tape: PathTape, config: FormationConfig,
                    motion: MotionConfig) -> tuple[FloatArray, FloatArray]:
    """θ from the look-ahead chord (held when short) and the uniform scale clip(d/kd_max, sc_min, 1)."""
    ahead = tape.position_at(tape.s_m + LOOKAHEAD_M)
    chord = ahead - tape.xy_m
    theta = np.array(tape.heading_rad, copy=True)
    for k in range(tape.s_m.size):
        if np.hypot(*chord[k]) >= 0.2:
            theta[k] = np.arctan2(chord[k, 1], chord[k, 0])
        elif k > 0:
            theta[k] = theta[k - 1]
    theta = np.unwrap(theta)
    required = np.clip(world.distance(tape.xy_m) / config.kd_max_m, config.sc_min, 1.0)
    scale = safe_scale_profile(required, config.sc_min, motion, _spacing(tape))
    return theta, scale


def build_maneuver(world: World, tape: PathTape, shape: FormationShape, config: FormationConfig,
                   motion: MotionConfig) -> Maneuver | ReplanRequest:
    """The maneuver for `config.shape_mode` along `tape`, or a re-plan request (corridor mode only)."""
    if config.shape_mode == "corridor":
        offsets = shape.positions_m - shape.reference_m
        profiles = _corridor_profiles(world, tape, offsets, config, motion)
        if isinstance(profiles, ReplanRequest):
            return profiles
        s_par, s_perp, clearance = profiles
        theta = np.asarray(tape.heading_rad, dtype=np.float64)
    else:
        offsets = shape.positions_m - shape.leader_centroid_m
        theta, scale = _paper_profiles(world, tape, config, motion)
        s_par = s_perp = scale
        certifier = _Certifier(world, tape.xy_m, offsets, config.safety_radius_m, config.separation_m)
        clearance = np.array([certifier.clearance(k, float(theta[k]), s_par[k], s_perp[k])
                              for k in range(tape.s_m.size)])
    rotation_rate = np.abs(np.gradient(theta, tape.s_m))
    scale_rate = np.maximum(np.abs(np.gradient(s_par, tape.s_m)), np.abs(np.gradient(s_perp, tape.s_m)))
    speed = speed_profile(tape.s_m, tape.curvature_1_m, rotation_rate, scale_rate, motion)
    return Maneuver(shape_mode=config.shape_mode, sigma_m=tape.s_m, center_m=tape.xy_m, theta_rad=theta,
                    s_par=s_par, s_perp=s_perp, offsets_m=offsets, speed_m_s=speed,
                    time_s=time_table(tape.s_m, speed), footprint_clearance_m=clearance,
                    separation_m=_separation(offsets, s_par, s_perp),
                    safety_radius_m=config.safety_radius_m)
