"""Validated settings of the pure core, with the defaults of docs/algorithms.md §8.1.

`mission.py` builds these from a TOML file (which names the file and key of every bad value); the
planner, the formation engine and the runtime take them as arguments. Each dataclass checks its own
invariants in `__post_init__` and raises ValueError naming the field, which mission.py re-raises as a
MissionError with the key path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

PlannerName = Literal["bi-apf-rrt", "bi-rrt", "apf"]
ConnectMode = Literal["greedy", "single", "threshold"]
SmoothingMode = Literal["approx", "interp", "none"]
ShapeMode = Literal["corridor", "paper"]
LaplacianKind = Literal["stress", "directed_barycentric"]
FollowerLaw = Literal["consensus", "feedforward", "target", "planned"]

PLANNER_NAMES: tuple[PlannerName, ...] = ("bi-apf-rrt", "bi-rrt", "apf")
FOLLOWER_LAWS: tuple[FollowerLaw, ...] = ("consensus", "feedforward", "target", "planned")
SHAPE_MODES: tuple[ShapeMode, ...] = ("corridor", "paper")


MIN_OFFBOARD_RATE_HZ = 2.0  # PX4: setpoints must stream faster than 2 Hz before and during OFFBOARD


def _positive(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{owner}.{name}: must be a finite number > 0 (got {value!r})")


def _in_unit(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise ValueError(f"{owner}.{name}: must lie in [0, 1] (got {value!r})")


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    """Centroid planner settings (§2, §3). Lengths in metres; `bi-rrt` ignores goal_bias and the APF terms."""

    algorithm: PlannerName = "bi-apf-rrt"
    step_m: float = 2.0
    goal_bias: float = 0.10
    k_att: float = 1.0
    attraction_cap_m: float = 10.0  # d*: quadratic -> conic attraction
    k_rep: float = 100.0  # m^3
    influence_m: float = 5.0  # rho0
    perturb_threshold_m: float = 3.0  # epsilon: perturb when clearance < this
    perturb_gain: float = 1.0  # kappa_r
    perturb_floor: float = 1.0  # F_floor
    weight_random: float = 1.0  # w_r
    weight_force: float = 1.0  # w_f
    max_iterations: int = 5000
    time_limit_s: float = 10.0
    seed: int = 0
    connect_mode: ConnectMode = "greedy"
    connect_distance_m: float | None = None  # threshold mode; None = step_m
    apf_step_m: float = 0.2  # baseline A gradient step eta
    apf_window: int = 100
    apf_stall_m: float = 0.5
    apf_max_steps: int = 5000
    apf_goal_tolerance_m: float = 0.5
    prune: bool = True
    smoothing: SmoothingMode = "approx"
    control_spacing_m: float = 2.0  # Δ_cp
    tape_spacing_m: float = 0.10  # Δs_tape

    def __post_init__(self) -> None:
        own = "planner"
        if self.algorithm not in PLANNER_NAMES:
            raise ValueError(f"{own}.algorithm: must be one of {PLANNER_NAMES} (got {self.algorithm!r})")
        _positive(own, step_m=self.step_m, k_att=self.k_att, attraction_cap_m=self.attraction_cap_m,
                  influence_m=self.influence_m, time_limit_s=self.time_limit_s, apf_step_m=self.apf_step_m,
                  apf_stall_m=self.apf_stall_m, apf_goal_tolerance_m=self.apf_goal_tolerance_m,
                  control_spacing_m=self.control_spacing_m, tape_spacing_m=self.tape_spacing_m)
        _in_unit(own, goal_bias=self.goal_bias)
        for name in ("k_rep", "perturb_threshold_m", "perturb_gain", "perturb_floor",
                     "weight_random", "weight_force"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{own}.{name}: must be a finite number >= 0 (got {value!r})")
        if self.perturb_threshold_m >= self.influence_m:
            raise ValueError(f"{own}.perturb_threshold_m: must be < influence_m ({self.influence_m})"
                             f" (got {self.perturb_threshold_m!r})")
        if self.seed < 0:  # numpy's default_rng refuses negative seeds
            raise ValueError(f"{own}.seed: must be >= 0 (got {self.seed!r})")
        for name in ("max_iterations", "apf_window", "apf_max_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{own}.{name}: must be >= 1 (got {getattr(self, name)!r})")
        if self.connect_distance_m is not None:
            _positive(own, connect_distance_m=self.connect_distance_m)


@dataclass(frozen=True, slots=True)
class FormationConfig:
    """Nominal formation design (§4.4) and deformation limits (§5). Indices are 0-based here.

    positions_m: (N, 2) nominal positions in the body frame (x forward, y left).
    """

    positions_m: FloatArray
    # empty = chosen by `formation.design.complete_design` (the mission reader does it): the three
    # vehicles spanning the largest triangle, and a generated graph that admits the stress
    leaders: tuple[int, ...] = ()
    edges: tuple[tuple[int, int], ...] = ()
    vehicle_radius_m: float = 0.30  # r_a
    tracking_margin_m: float = 0.30  # m_track
    clearance_margin_m: float = 0.20  # m_s
    separation_m: float = 1.5  # d_sep
    # Tracking allowance for pairs (the pairwise analogue of m_track): the maneuver certifies target
    # distances >= d_sep + this, so vehicles that lag their targets still keep d_sep from each other.
    separation_margin_m: float = 0.10
    s_perp_min: float = 0.375  # user-set hard floors; the effective floors also respect the separation
    s_par_min: float = 0.75
    shape_mode: ShapeMode = "corridor"
    laplacian: LaplacianKind = "stress"
    kd_max_m: float = 8.0  # paper mode
    sc_min: float = 0.375  # paper mode

    def __post_init__(self) -> None:
        own = "formation"
        pos = np.array(self.positions_m, dtype=np.float64, copy=True)
        if pos.ndim != 2 or pos.shape[1] != 2 or pos.shape[0] < 3:
            raise ValueError(f"{own}.positions: expected N >= 3 rows of [x, y] (got shape {pos.shape})")
        if not np.all(np.isfinite(pos)):
            raise ValueError(f"{own}.positions: non-finite coordinate")
        pos.setflags(write=False)
        object.__setattr__(self, "positions_m", pos)
        n = pos.shape[0]
        for i in (*self.leaders, *(v for e in self.edges for v in e)):
            if not 0 <= i < n:
                raise ValueError(f"{own}: vehicle index {i + 1} out of range 1..{n}")
        if len(set(self.leaders)) != len(self.leaders):
            raise ValueError(f"{own}.leaders: duplicate leader (got {[i + 1 for i in self.leaders]})")
        _positive(own, vehicle_radius_m=self.vehicle_radius_m, separation_m=self.separation_m,
                  kd_max_m=self.kd_max_m)
        if not (math.isfinite(self.separation_margin_m) and self.separation_margin_m >= 0.0):
            raise ValueError(f"{own}.separation_margin_m: must be a finite number >= 0 "
                             f"(got {self.separation_margin_m!r})")
        _in_unit(own, s_perp_min=self.s_perp_min, s_par_min=self.s_par_min, sc_min=self.sc_min)

    @property
    def count(self) -> int:
        return int(self.positions_m.shape[0])

    @property
    def followers(self) -> tuple[int, ...]:
        return tuple(i for i in range(self.count) if i not in self.leaders)

    @property
    def safety_radius_m(self) -> float:
        """r_safe = r_a + m_track + m_s (0.80 m by default)."""
        return self.vehicle_radius_m + self.tracking_margin_m + self.clearance_margin_m

    @property
    def pair_distance_m(self) -> float:
        """The certified pairwise target distance d_sep + separation margin (1.60 m by default).

        Certifying exactly d_sep leaves nothing for tracking error: the binding pairs of §4.4 then fly
        below d_sep (1.48 m measured on ideal vehicles in random_dense).
        """
        return self.separation_m + self.separation_margin_m

    @property
    def s_perp_floor(self) -> float:
        """Effective smallest lateral scale: max(s_perp_min, the s⊥ keeping every pair >= pair_distance_m
        at s∥ = 1). 0.40 for the §4.4 design (pairs 2-3, 4-5, 6-7 are 4 m apart across the path)."""
        return scale_floors(self.positions_m, self.pair_distance_m, self.s_par_min, self.s_perp_min)[1]

    @property
    def s_par_floor(self) -> float:
        """Effective smallest longitudinal scale: max(s_par_min, the s∥ keeping every pair >=
        pair_distance_m at s⊥ = s_perp_floor). 0.80 for the §4.4 design (pairs 2 m apart along it)."""
        return scale_floors(self.positions_m, self.pair_distance_m, self.s_par_min, self.s_perp_min)[0]


@dataclass(frozen=True, slots=True)
class MotionConfig:
    """Speed-profile limits along the tape (§5.5)."""

    cruise_speed_m_s: float = 1.5  # v_ref
    max_accel_m_s2: float = 1.0
    max_lateral_accel_m_s2: float = 1.0
    max_rotation_rate_rad_s: float = 0.5
    max_scale_rate_1_s: float = 0.2

    def __post_init__(self) -> None:
        _positive("motion", cruise_speed_m_s=self.cruise_speed_m_s, max_accel_m_s2=self.max_accel_m_s2,
                  max_lateral_accel_m_s2=self.max_lateral_accel_m_s2,
                  max_rotation_rate_rad_s=self.max_rotation_rate_rad_s,
                  max_scale_rate_1_s=self.max_scale_rate_1_s)


@dataclass(frozen=True, slots=True)
class ControlConfig:
    """Formation control loop (§6.1, §6.2). Gains in s^-2 (k_p) and s^-1 (k_v)."""

    follower_law: FollowerLaw = "target"
    rate_hz: float = 20.0  # control loop and setpoint stream rate
    integration_dt_s: float = 0.01  # inner step of the formation laws (<= 0.02 s, §6.3)
    leader_kp: float = 1.0
    leader_kv: float = 2.0
    follower_kp: float = 1.0
    follower_kv: float = 2.0
    # Age of the neighbours' telemetry in control ticks: the stability check and the target law's
    # prediction assume it (one tick over a 20 Hz link).
    measurement_delay_ticks: int = 1

    def __post_init__(self) -> None:
        if self.measurement_delay_ticks < 0:
            raise ValueError(
                f"control.measurement_delay_ticks: must be >= 0 (got {self.measurement_delay_ticks!r})"
            )
        if self.follower_law not in FOLLOWER_LAWS:
            raise ValueError(
                f"control.follower_law: must be one of {FOLLOWER_LAWS} (got {self.follower_law!r})"
            )
        _positive("control", rate_hz=self.rate_hz, integration_dt_s=self.integration_dt_s,
                  leader_kp=self.leader_kp, leader_kv=self.leader_kv, follower_kp=self.follower_kp,
                  follower_kv=self.follower_kv)
        if self.rate_hz <= MIN_OFFBOARD_RATE_HZ:  # PX4 leaves OFFBOARD below it (docs/mavlink.md §2.7)
            raise ValueError(f"control.rate_hz: must be > {MIN_OFFBOARD_RATE_HZ:g} Hz, the offboard "
                             f"setpoint minimum (got {self.rate_hz!r})")


@dataclass(frozen=True, slots=True)
class VehiclesConfig:
    """Where and how high the fleet flies. sysids[i] is the MAVLink system id of formation vehicle i."""

    altitude_m: float = 10.0  # flight altitude above home
    home_lat_deg: float = 47.397742  # PX4 SITL's default home
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0
    sysids: tuple[int, ...] = field(default_factory=tuple)  # empty = 1..N

    def __post_init__(self) -> None:
        _positive("vehicles", altitude_m=self.altitude_m)
        if not (-90.0 <= self.home_lat_deg <= 90.0):
            raise ValueError(f"vehicles.home_lat_deg: must lie in [-90, 90] (got {self.home_lat_deg!r})")
        if not (-180.0 <= self.home_lon_deg <= 180.0):
            raise ValueError(f"vehicles.home_lon_deg: must lie in [-180, 180] (got {self.home_lon_deg!r})")
        if not math.isfinite(self.home_alt_m):
            raise ValueError(f"vehicles.home_alt_m: must be finite (got {self.home_alt_m!r})")
        for sysid in self.sysids:
            if not 1 <= sysid <= 254:
                raise ValueError(f"vehicles.sysids: {sysid} is not a valid MAVLink system id (1..254)")
        if len(set(self.sysids)) != len(self.sysids):
            raise ValueError(f"vehicles.sysids: duplicate system id (got {list(self.sysids)})")

    def sysid_of(self, index: int) -> int:
        return self.sysids[index] if self.sysids else index + 1

    @property
    def home(self) -> tuple[float, float, float]:
        return (self.home_lat_deg, self.home_lon_deg, self.home_alt_m)


def scale_floors(positions_m: FloatArray, pair_distance_m: float, s_par_min: float, s_perp_min: float
                 ) -> tuple[float, float]:
    """(s∥ floor, s⊥ floor): the smallest scales with min_{i<j} ‖diag(s∥, s⊥)(r_i - r_j)‖ >= pair distance
    (§4.4, computed in closed form per pair), never below the user's hard floors.

    The lateral floor is taken at s∥ = 1, the longitudinal one at that lateral floor, so every scale pair
    in [s∥ floor, 1] x [s⊥ floor, 1] keeps the distance (it grows with both scales). ValueError if the
    nominal formation itself has a pair closer than the distance along one axis.
    """
    i, j = np.triu_indices(positions_m.shape[0], k=1)
    dx = np.abs(positions_m[i, 0] - positions_m[j, 0])
    dy = np.abs(positions_m[i, 1] - positions_m[j, 1])
    d2 = pair_distance_m**2

    def floor(along: FloatArray, across: FloatArray, minimum: float, axis: str) -> float:
        """Smallest scale of `along` with (scale·along)² + across² >= d² for every pair."""
        need = d2 - across**2
        binding = need > 0.0
        if np.any(binding & (along == 0.0)) or np.any(need[binding] > along[binding] ** 2 * (1.0 + 1e-12)):
            k = int(np.argmax(np.where(binding, need - along**2, -np.inf)))
            raise ValueError(f"formation: vehicles {i[k] + 1} and {j[k] + 1} are closer than separation_m + "
                             f"separation_margin_m = {pair_distance_m:.3f} m even at the nominal scale "
                             f"(finding the {axis} floor)")
        required = np.sqrt(need[binding]) / along[binding] if np.any(binding) else np.zeros(1)
        return max(minimum, float(np.max(required)))

    s_perp = floor(dy, dx, s_perp_min, "lateral")
    s_par = floor(dx, s_perp * dy, s_par_min, "longitudinal")
    return s_par, s_perp


def nominal_reference_point(formation: FormationConfig) -> FloatArray:
    """r_c: the centre of the nominal bounding box, so the footprint is centred on the path (§5.1)."""
    pos = formation.positions_m
    return np.asarray((pos.min(axis=0) + pos.max(axis=0)) / 2.0, dtype=np.float64)


def planner_inflation_m(formation: FormationConfig) -> float:
    """ρ_infl of §1: obstacle inflation for the centroid planner.

    Corridor mode: s⊥,floor · h_lat + r_safe, where h_lat is the largest lateral offset from r_c and
    s⊥,floor the effective lateral floor the maneuver may squeeze to (`FormationConfig.s_perp_floor`,
    which includes the separation margin): 0.40 · 2 + 0.80 = 1.60 m for the §4.4 design, so a laterally
    squeezed formation always fits normal to the path. Paper mode (uniform scaling): r_safe.
    """
    if formation.shape_mode == "paper":
        return formation.safety_radius_m
    h_lat = float(np.max(np.abs(formation.positions_m[:, 1] - nominal_reference_point(formation)[1])))
    return formation.s_perp_floor * h_lat + formation.safety_radius_m
