"""Build the offline maneuver along a path tape: shape profiles, footprint certificate, speed profile.

Two shape modes (docs/algorithms.md §5):
* `corridor` (default, §5.1): A = R(ψ) diag(s∥, s⊥) about the box centre; the lateral scale comes from
  the free width on each side (rays), is slope-limited and eroded-then-averaged, and every station's
  footprint (convex hull of the targets, buffered by r_safe) is certified against the raw obstacles
  and the bounds, with bisection repair. Stations that cannot be repaired produce a `ReplanRequest`.
  Pairs are certified at d_sep + separation_margin_m (`FormationConfig.pair_distance_m`), not at d_sep:
  the margin is the pairs' tracking allowance, as m_track is the obstacles'. The scales never go below
  the effective floors `s_perp_floor` / `s_par_floor` that keep that distance (0.40 / 0.80 for §4.4).
* `paper` (§5.6, corrected eq. 5–8): the paper-faithful baseline. Uniform scale clip(d/kd_max, floor, 1)
  from the tape point's obstacle distance (floor: `paper_scale_floor`, which keeps d_sep) and θ from the
  look-ahead chord, about the leader centroid, absolute (no drift). Its footprint is measured, NOT
  certified or repaired: it may touch obstacles, which is the point of the comparison.
The result is a `Maneuver` (trajectory.py) or a `ReplanRequest` value: the caller re-plans.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mavformation.config import FormationConfig, MotionConfig
from mavformation.formation.certificate import FootprintCertifier, pairwise_separation
from mavformation.formation.profiles import safe_scale_profile, speed_profile, time_table
from mavformation.formation.shape import FormationShape
from mavformation.formation.trajectory import Maneuver
from mavformation.geometry import Circle
from mavformation.tape import PathTape
from mavformation.world import World

FloatArray = NDArray[np.float64]

RAY_CAP_M = 20.0  # W_cap of §5.2
REPLAN_RADIUS_M = 3.0  # O_extra = disk of 3 m at an infeasible station (§5.4)
LOOKAHEAD_M = 1.0  # L_a of the paper mode (§5.6)
_MAX_REPAIR_ROUNDS = 30


@dataclass(frozen=True, slots=True)
class ReplanRequest:
    """No certified maneuver exists on this tape: add `extra_obstacles` to the world and plan again.

    stations_m: arc lengths of the infeasible stations (one representative per 3 m).
    """

    extra_obstacles: tuple[Circle, ...]
    stations_m: tuple[float, ...]
    reason: str = "formation_infeasible"


def lateral_free_width(world: World, tape: PathTape) -> tuple[FloatArray, FloatArray]:
    """(w_L, w_R): free distance from each tape point along ±normal to an obstacle or the bounds (§5.2)."""
    normal = np.stack([-np.sin(tape.heading_rad), np.cos(tape.heading_rad)], axis=1)
    left = world.ray_distance(tape.xy_m, normal, RAY_CAP_M)
    right = world.ray_distance(tape.xy_m, -normal, RAY_CAP_M)
    return np.asarray(left, dtype=np.float64), np.asarray(right, dtype=np.float64)


def required_lateral_scale(tape: PathTape, *, width_left_m: FloatArray, width_right_m: FloatArray,
                           offsets_m: FloatArray, s_par: FloatArray, safety_radius_m: float) -> FloatArray:
    """s⊥,req(σ) = min(1, (w(σ_i) - r_safe)/|y_i|) over agents at stations σ_i = σ + s∥ x_i (§5.2)."""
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
    """s∥, s⊥ and the certified footprint clearance per station, or the stations that cannot fit.

    Each round certifies (in one batch) only the stations whose scales changed, repairs the failing
    ones by bisection (also batched), writes the repaired scales back as caps and re-smooths.
    """
    # pairs are certified at d_sep + separation margin, and the scale floors are the ones that keep it
    certifier = FootprintCertifier(world, tape.xy_m, offsets_m, config.safety_radius_m,
                                   config.pair_distance_m)
    s_perp_floor, s_par_floor = config.s_perp_floor, config.s_par_floor
    spacing = _spacing(tape)
    heading = np.asarray(tape.heading_rad, dtype=np.float64)
    width_left, width_right = lateral_free_width(world, tape)
    cap_par = np.ones(tape.s_m.shape)
    cap_perp = np.ones(tape.s_m.shape)
    s_par = safe_scale_profile(cap_par, s_par_floor, motion, spacing)
    clearance = np.full(tape.s_m.shape, -1.0)
    checked_par = np.full(tape.s_m.shape, np.nan)
    checked_perp = np.full(tape.s_m.shape, np.nan)
    for _ in range(_MAX_REPAIR_ROUNDS):
        geometric = required_lateral_scale(tape, width_left_m=width_left, width_right_m=width_right,
                                           offsets_m=offsets_m, s_par=s_par,
                                           safety_radius_m=config.safety_radius_m)
        s_perp = safe_scale_profile(np.minimum(geometric, cap_perp), s_perp_floor, motion, spacing)
        s_par = safe_scale_profile(cap_par, s_par_floor, motion, spacing)
        changed = np.flatnonzero((s_par != checked_par) | (s_perp != checked_perp))
        checked_par[changed], checked_perp[changed] = s_par[changed], s_perp[changed]
        clearance[changed] = certifier.clearance(changed, heading[changed], s_par[changed], s_perp[changed])
        ok = certifier.passes(changed, heading[changed], s_par[changed], s_perp[changed], clearance[changed])
        failing = changed[~ok]
        if failing.size == 0:
            return s_par, s_perp, clearance
        fixed_par, fixed_perp, feasible = certifier.repair(
            failing, heading[failing], s_par[failing], s_perp[failing], s_par_min=s_par_floor,
            s_perp_min=s_perp_floor)
        if not np.all(feasible):
            return _replan_request(tape, failing[~feasible].tolist())
        cap_par[failing] = np.minimum(cap_par[failing], fixed_par)
        cap_perp[failing] = np.minimum(cap_perp[failing], fixed_perp)
    everywhere = np.arange(tape.s_m.size)
    stuck = everywhere[~certifier.passes(everywhere, heading, s_par, s_perp)]
    return _replan_request(tape, stuck.tolist())


def paper_scale_floor(shape: FormationShape, config: FormationConfig) -> float:
    """Smallest uniform scale of the paper mode: max(sc_min, the scale keeping every pair >= d_sep + margin).

    The spec's sc_min = 0.375 is the *lateral* separation limit of §4.4 (the 4 m pairs); a uniform scale
    also shrinks the 2 m pairs, which at 0.375 would be 0.75 m apart, half of d_sep. The separation floor
    (0.80 for §4.4, the same pair distance corridor mode certifies) wins, so the paper-faithful mode
    keeps the vehicles apart even though its obstacle clearance is not certified.
    """
    return max(config.sc_min, config.pair_distance_m / shape.min_separation_m())


def _paper_profiles(world: World, tape: PathTape, shape: FormationShape, config: FormationConfig,
                    motion: MotionConfig) -> tuple[FloatArray, FloatArray]:
    """θ from the look-ahead chord (held when short) and the uniform scale clip(d/kd_max, floor, 1)."""
    ahead = tape.position_at(tape.s_m + LOOKAHEAD_M)
    chord = ahead - tape.xy_m
    theta = np.array(tape.heading_rad, copy=True)
    for k in range(tape.s_m.size):
        if np.hypot(*chord[k]) >= 0.2:
            theta[k] = np.arctan2(chord[k, 1], chord[k, 0])
        elif k > 0:
            theta[k] = theta[k - 1]
    theta = np.unwrap(theta)
    floor = paper_scale_floor(shape, config)
    required = np.clip(world.distance(tape.xy_m) / config.kd_max_m, floor, 1.0)
    scale = safe_scale_profile(required, floor, motion, _spacing(tape))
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
        theta, scale = _paper_profiles(world, tape, shape, config, motion)
        s_par = s_perp = scale
        certifier = FootprintCertifier(world, tape.xy_m, offsets, config.safety_radius_m,
                                       config.pair_distance_m)
        clearance = certifier.clearance(np.arange(tape.s_m.size), theta, s_par, s_perp)
    rotation_rate = np.abs(np.gradient(theta, tape.s_m))
    scale_rate = np.maximum(np.abs(np.gradient(s_par, tape.s_m)), np.abs(np.gradient(s_perp, tape.s_m)))
    speed = speed_profile(tape.s_m, tape.curvature_1_m, rotation_rate, scale_rate, motion)
    return Maneuver(shape_mode=config.shape_mode, sigma_m=tape.s_m, center_m=tape.xy_m, theta_rad=theta,
                    s_par=s_par, s_perp=s_perp, offsets_m=offsets, speed_m_s=speed,
                    time_s=time_table(tape.s_m, speed), footprint_clearance_m=clearance,
                    separation_m=pairwise_separation(offsets, s_par, s_perp),
                    safety_radius_m=config.safety_radius_m)
