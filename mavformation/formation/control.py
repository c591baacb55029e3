"""Formation control step: leader tracking, the three follower laws, and their discrete stability check.

Pure functions of time and a fleet snapshot (core frame, (N, 2) arrays). The runtime calls, each tick,

    state, commands = controller.step(state, t_s, positions_m, velocities_m_s, accelerations_m_s2)

where `accelerations_m_s2` are the accelerations commanded on the previous tick. `Commands` are full
setpoints (position, velocity, acceleration) for an autopilot that tracks them with its own loop,
a = a_sp + k_p (p_sp - p) + k_v (v_sp - v) (`tracking_acceleration`).

* Leaders: (p_l*, v_l*, a_l*) of the maneuver at the progress clock; the autopilot's tracking loop is
  the leader law u_l = a_l* - k_pl (p_l - p_l*) - k_vl (v_l - v_l*) (§6.1).
* `target`: followers get (G p̂_l, G v̂_l, G â_l) from the leaders' telemetry, predicted over the
  telemetry age. No stress feedback is closed over the link.
* `planned`: followers get G applied to the leaders' *planned* motion, the maneuver's own reference,
  like the leaders: nothing read from telemetry at all. A leader's tracking error (a lag, an overshoot,
  GPS wander) is then not copied into its followers' setpoints; on 7 PX4 SIH vehicles the `target` law
  carried a leader's 0.5 m stop overshoot into a follower that closed a pair to 0.65 m.
* `consensus` (eq. 10 with D) and `feedforward` (Zhao's law, neighbours' previous-tick accelerations):
  acceleration laws on the neighbours' telemetry; each follower integrates its own reference model
  (p_ref, v_ref) at `integration_dt_s` and streams (p_ref, v_ref, u) (§6.1).
`closed_loop_spectral_radius` models exactly that discrete loop (semi-implicit Euler, telemetry delayed
by `measurement_delay_ticks`), and `FormationController` refuses an unstable configuration.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from mavformation.arrays import frozen_array
from mavformation.config import ControlConfig, FollowerLaw
from mavformation.errors import StabilityError
from mavformation.formation.stress import FormationGraph
from mavformation.formation.trajectory import Maneuver, ProgressStep

FloatArray = NDArray[np.float64]
Discretisation = Literal["setpoint", "semi_implicit"]


@dataclass(frozen=True, slots=True)
class Commands:
    """Setpoints for every vehicle, each (N, 2): position m, velocity m/s, acceleration m/s²."""

    position_m: FloatArray
    velocity_m_s: FloatArray
    acceleration_m_s2: FloatArray

    def __post_init__(self) -> None:
        for name in ("position_m", "velocity_m_s", "acceleration_m_s2"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), f"Commands.{name}",
                                                        shape_tail=(2,)))


@dataclass(frozen=True, slots=True)
class ControllerState:
    """Explicit controller state between ticks.

    progress: the progress clock and tape state; last_t_s: time of the previous tick (None before the
    first); reference_*: (N, 2) follower reference models of the acceleration laws (None until seeded).
    """

    progress: ProgressStep
    last_t_s: float | None = None
    reference_position_m: FloatArray | None = None
    reference_velocity_m_s: FloatArray | None = None


def tracking_acceleration(position_m: FloatArray, velocity_m_s: FloatArray, *,
                          setpoint_position_m: FloatArray, setpoint_velocity_m_s: FloatArray,
                          setpoint_acceleration_m_s2: FloatArray,
                          kp: float, kv: float) -> FloatArray:
    """The leader/autopilot tracking law a = a_sp - k_p (p - p_sp) - k_v (v - v_sp)."""
    return np.asarray(setpoint_acceleration_m_s2 - kp * (position_m - setpoint_position_m)
                      - kv * (velocity_m_s - setpoint_velocity_m_s), dtype=np.float64)


@dataclass(frozen=True, slots=True)
class _LawMatrices:
    """u_f = -k_p (own ⊙ p_f + off p̂_f + lead p̂_l) - k_v (same for v) + acc_f â_f + acc_l â_l."""

    own: FloatArray  # (N_f,) diagonal acting on the follower's own (reference-model) state
    off: FloatArray  # (N_f, N_f) zero diagonal, on neighbours' telemetry
    lead: FloatArray  # (N_f, N_l)
    acc_f: FloatArray  # (N_f, N_f)
    acc_l: FloatArray  # (N_f, N_l)

    def in_vehicle_order(self, graph: FormationGraph) -> tuple[FloatArray, FloatArray]:
        """(coupling, acceleration) as (N_f, N) matrices on whole-fleet arrays: [off | lead], [acc_f | acc_l].
        """
        n = graph.shape.count
        f, leaders = list(graph.shape.followers), list(graph.shape.leaders)
        coupling, accel = np.zeros((len(f), n)), np.zeros((len(f), n))
        coupling[:, f], coupling[:, leaders] = self.off, self.lead
        accel[:, f], accel[:, leaders] = self.acc_f, self.acc_l
        return coupling, accel


def _law_matrices(graph: FormationGraph, law: FollowerLaw) -> _LawMatrices:
    l_ff, l_fl = graph.l_ff, graph.l_fl
    n_f, n_l = l_fl.shape
    if law == "consensus":
        M = graph.damping[:, None] * l_ff
        lead = graph.damping[:, None] * l_fl
        return _LawMatrices(own=np.diag(M).copy(), off=M - np.diag(np.diag(M)), lead=lead,
                            acc_f=np.zeros((n_f, n_f)), acc_l=np.zeros((n_f, n_l)))
    if law == "feedforward":
        gamma = np.diag(l_ff).copy()
        off = (l_ff - np.diag(gamma)) / gamma[:, None]
        lead = l_fl / gamma[:, None]
        return _LawMatrices(own=np.ones(n_f), off=off, lead=lead, acc_f=-off, acc_l=-lead)
    # `target` / `planned`: the autopilot tracks G p_l (telemetry / plan); only its own loop acts on it.
    return _LawMatrices(own=np.ones(n_f), off=np.zeros((n_f, n_f)), lead=np.zeros((n_f, n_l)),
                        acc_f=np.zeros((n_f, n_f)), acc_l=np.zeros((n_f, n_l)))


def _substeps(loop_dt_s: float, integration_dt_s: float) -> int:
    return max(1, round(loop_dt_s / integration_dt_s))


def law_substeps(mats: _LawMatrices, p: FloatArray, v: FloatArray, p_meas: FloatArray, v_meas: FloatArray,
                 *, a_prev: FloatArray, kp: float, kv: float, h: float, n_sub: int
                 ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One control tick of the follower law integrated in `n_sub` steps of `h`, on the linear maps of the
    own state (p, v), the neighbours' telemetry (p_meas, v_meas) and the held accelerations: (p, v, u)."""
    u = np.zeros_like(p)
    p_new, v_new = p.copy(), v.copy()
    for j in range(n_sub):
        tau = j * h  # neighbours' telemetry is extrapolated through the tick like the own state
        p_nb = p_meas + tau * v_meas + 0.5 * tau**2 * a_prev
        v_nb = v_meas + tau * a_prev
        u = (-kp * (mats.own[:, None] * p_new + mats.off @ p_nb)
             - kv * (mats.own[:, None] * v_new + mats.off @ v_nb) + mats.acc_f @ a_prev)
        v_new = v_new + h * u
        p_new = p_new + h * v_new
    return p_new, v_new, u


def closed_loop_spectral_radius(graph: FormationGraph, law: FollowerLaw, *, kp: float, kv: float,
                                loop_dt_s: float, integration_dt_s: float, delay_ticks: int,
                                discretisation: Discretisation = "setpoint") -> float:
    """Spectral radius of the follower loop per axis, one tick = `loop_dt_s` (< 1 means stable).

    State: follower p, v, previous-tick accelerations, and `delay_ticks` past (p, v) samples. Within a
    tick the law runs at `integration_dt_s` (semi-implicit Euler) on the follower's own fresh state and
    the neighbours' telemetry from `delay_ticks` ago; leaders are exogenous. With one substep and no
    delay, `discretisation="semi_implicit"` is the reference model of docs/algorithms.md §6.3 (its table);
    `"setpoint"` (what `FormationController` does) ends each tick on the position an autopilot reaches by
    propagating the streamed (p, v, mean a), and reports the tick's mean acceleration to the neighbours.
    """
    mats = _law_matrices(graph, law)
    n = mats.own.size
    if n == 0:  # leaders only: no follower loop to destabilise
        return 0.0
    n_sub = _substeps(loop_dt_s, integration_dt_s)
    h = loop_dt_s / n_sub
    dim = n * (3 + 2 * delay_ticks)
    basis = np.eye(dim)
    p, v, a_prev = basis[:n], basis[n:2 * n], basis[2 * n:3 * n]
    history = [(basis[3 * n + 2 * n * k: 4 * n + 2 * n * k], basis[4 * n + 2 * n * k: 5 * n + 2 * n * k])
               for k in range(delay_ticks)]
    p_meas, v_meas = history[-1] if delay_ticks else (p, v)
    # The controller predicts telemetry over its age with the last commanded accelerations.
    age = delay_ticks * loop_dt_s
    p_meas = p_meas + age * v_meas + 0.5 * age**2 * a_prev
    v_meas = v_meas + age * a_prev
    p_new, v_new, u = law_substeps(mats, p, v, p_meas, v_meas, a_prev=a_prev, kp=kp, kv=kv,
                                    h=h, n_sub=n_sub)
    if discretisation == "setpoint":
        u = (v_new - v) / loop_dt_s
        p_new = p + 0.5 * loop_dt_s * (v + v_new)
    rows = [p_new, v_new, u]
    shifted = [(p, v), *history[:-1]] if delay_ticks else []
    for hp, hv in shifted:
        rows += [hp, hv]
    tick = np.vstack(rows)
    return float(np.max(np.abs(np.linalg.eigvals(tick))))


def _configured_radius(graph: FormationGraph, control: ControlConfig) -> float:
    return closed_loop_spectral_radius(graph, control.follower_law, kp=control.follower_kp,
                                       kv=control.follower_kv, loop_dt_s=1.0 / control.rate_hz,
                                       integration_dt_s=control.integration_dt_s,
                                       delay_ticks=control.measurement_delay_ticks)


def check_stability(graph: FormationGraph, control: ControlConfig, law: FollowerLaw | None = None) -> float:
    """Spectral radius of `law` (default: the configured one); StabilityError with the numbers if >= 1."""
    chosen = law or control.follower_law
    rho = _configured_radius(graph, dataclasses.replace(control, follower_law=chosen))
    if not rho < 1.0:
        raise StabilityError(
            f"follower law {chosen!r} is unstable: discrete spectral radius {rho:.4f} >= 1 at "
            f"{control.rate_hz:g} Hz (integration step {control.integration_dt_s:g} s, "
            f"{control.measurement_delay_ticks} tick(s) telemetry delay, k_p={control.follower_kp:g}, "
            f"k_v={control.follower_kv:g}, graph {graph.kind}); raise the rate, lower the gains or use "
            f"follower_law='target'"
        )
    return rho


def derated_gains(graph: FormationGraph, control: ControlConfig, law: FollowerLaw | None = None,
                  steps: int = 3) -> ControlConfig:
    """`control` for `law`, with the follower gains derated if the configured ones fail `check_stability`.

    Candidates are k_p/4^j, k_v/2^k (j, k <= `steps`); the one with the smallest spectral radius (the
    fastest-decaying slowest mode) wins. Derating both together keeps the damping ratio but is needlessly
    slow for `consensus`: its instability at the loop rate comes from k_v λ_max(M) times the tick over
    which the neighbours' telemetry is held, so it only needs a smaller k_v, while its steady error under
    leader acceleration grows as 1/k_p. StabilityError if no candidate is stable.
    """
    chosen = dataclasses.replace(control, follower_law=law or control.follower_law)
    best: tuple[float, ControlConfig] | None = None
    for j in range(steps + 1):
        for k in range(steps + 1):
            trial = dataclasses.replace(chosen, follower_kp=chosen.follower_kp / 4.0**j,
                                        follower_kv=chosen.follower_kv / 2.0**k)
            rho = _configured_radius(graph, trial)
            if j == k == 0 and rho < 1.0:
                return chosen
            if rho < 1.0 and (best is None or rho < best[0]):
                best = (rho, trial)
    if best is None:
        check_stability(graph, chosen)  # raises with the configured numbers
        raise StabilityError(f"no derated gains down to k_p/{4**steps}, k_v/{2**steps} are stable")
    return best[1]


@dataclass(frozen=True, slots=True)
class FormationController:
    """Frozen configuration of one formation flight; `step` is pure (no I/O, no clock).

    Construction runs `check_stability` and raises StabilityError for an unstable configuration.
    """

    graph: FormationGraph
    maneuver: Maneuver
    control: ControlConfig
    spectral_radius: float = field(init=False)
    _mats: _LawMatrices = field(init=False, repr=False)
    _fleet_maps: tuple[FloatArray, FloatArray] = field(init=False, repr=False)  # in_vehicle_order

    def __post_init__(self) -> None:
        if self.maneuver.count != self.graph.shape.count:
            raise ValueError(f"maneuver has {self.maneuver.count} vehicles, graph {self.graph.shape.count}")
        object.__setattr__(self, "spectral_radius", check_stability(self.graph, self.control))
        object.__setattr__(self, "_mats", _law_matrices(self.graph, self.control.follower_law))
        object.__setattr__(self, "_fleet_maps", self._mats.in_vehicle_order(self.graph))

    def initial_state(self) -> ControllerState:
        return ControllerState(progress=self.maneuver.progress(0.0))

    def finished(self, state: ControllerState) -> bool:
        return state.progress.time_s >= self.maneuver.duration_s

    def step(self, state: ControllerState, t_s: float, positions_m: FloatArray, velocities_m_s: FloatArray,
             accelerations_m_s2: FloatArray, *, rate: float = 1.0, rate_dot_1_s: float = 0.0
             ) -> tuple[ControllerState, Commands]:
        """One control tick from telemetry (N, 2) arrays and the previous tick's commanded accelerations;
        `rate` (changing at `rate_dot_1_s`) scales the progress along the tape (`Maneuver.advance`)."""
        p = np.asarray(positions_m, dtype=np.float64)
        v = np.asarray(velocities_m_s, dtype=np.float64)
        a = np.asarray(accelerations_m_s2, dtype=np.float64)
        n = self.graph.shape.count
        for name, arr in (("positions_m", p), ("velocities_m_s", v), ("accelerations_m_s2", a)):
            if arr.shape != (n, 2) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name}: expected finite shape ({n}, 2), got {arr.shape}")
        leaders, followers = list(self.graph.shape.leaders), list(self.graph.shape.followers)
        dt = 0.0 if state.last_t_s is None else max(0.0, t_s - state.last_t_s)
        # Telemetry is `measurement_delay_ticks` old: predict it to now with the commanded accelerations.
        age = self.control.measurement_delay_ticks / self.control.rate_hz
        p = p + v * age + 0.5 * a * age**2
        v = v + a * age
        current = self.maneuver.targets_at(state.progress.sigma_m)[leaders]
        leader_error = float(np.max(np.hypot(*(p[leaders] - current).T)))
        progress = self.maneuver.advance(state.progress, leader_error, dt, rate, rate_dot_1_s)
        ref = self.maneuver.reference(progress.sigma_m, progress.sigma_dot_m_s, progress.sigma_ddot_m_s2)
        pos, vel, acc = (np.array(x, copy=True) for x in (ref.position_m, ref.velocity_m_s,
                                                           ref.acceleration_m_s2))
        ref_p, ref_v = state.reference_position_m, state.reference_velocity_m_s
        law = self.control.follower_law
        if law == "planned":
            pass  # the maneuver's reference is already G applied to the leaders' planned motion
        elif law == "target":
            pos[followers] = self.graph.follower_targets(p[leaders])
            vel[followers] = self.graph.follower_targets(v[leaders])
            acc[followers] = self.graph.follower_targets(a[leaders])
        else:
            start_p = p if ref_p is None else ref_p
            start_v = v if ref_v is None else ref_v
            tick = 1.0 / self.control.rate_hz
            fp, fv = self._integrate(start_p, start_v, (p, v, a), tick)
            # The setpoint is the reference model at the start of the tick with the tick's mean
            # acceleration, so an autopilot propagating it lands on the model's next state.
            pos[followers], vel[followers] = start_p[followers], start_v[followers]
            acc[followers] = (fv[followers] - start_v[followers]) / tick
            ref_p = frozen_array(fp, "reference_position_m", shape_tail=(2,))
            ref_v = frozen_array(fv, "reference_velocity_m_s", shape_tail=(2,))
        new_state = ControllerState(progress=progress, last_t_s=t_s, reference_position_m=ref_p,
                                    reference_velocity_m_s=ref_v)
        return new_state, Commands(position_m=pos, velocity_m_s=vel, acceleration_m_s2=acc)

    def _integrate(self, ref_p: FloatArray, ref_v: FloatArray,
                   telemetry: tuple[FloatArray, FloatArray, FloatArray],
                   tick_s: float) -> tuple[FloatArray, FloatArray]:
        """Advance the followers' reference models over one tick with the acceleration law."""
        m = self._mats
        p, v, a = telemetry
        coupling, accel_map = self._fleet_maps
        followers = list(self.graph.shape.followers)
        kp, kv = self.control.follower_kp, self.control.follower_kv
        n_sub = _substeps(tick_s, self.control.integration_dt_s)
        h = tick_s / n_sub
        accel = accel_map @ a
        # Neighbours' telemetry is extrapolated through the tick with their last accelerations (a frozen
        # value would bias every follower backwards by about v·tick/2, amplified by Ω_ff⁻¹Γ); the coupling
        # is linear, so it is applied once to p, v and a and the substeps only combine the three.
        wp, wv, wa = coupling @ p, coupling @ v, coupling @ a
        own = m.own[:, None]
        pf, vf = np.array(ref_p[followers], copy=True), np.array(ref_v[followers], copy=True)
        for j in range(n_sub):
            tau = j * h
            u = (-kp * (wp + tau * wv + 0.5 * tau**2 * wa) - kv * (wv + tau * wa) + accel
                 - kp * own * pf - kv * own * vf)
            vf += h * u
            pf += h * vf
        out_p, out_v = np.array(ref_p, copy=True), np.array(ref_v, copy=True)
        out_v[followers] = vf
        # An autopilot propagating (p, v, mean a) over the tick ends on the trapezoid position; keep the
        # reference model there so model and vehicle agree (and the stability model is exact).
        out_p[followers] = ref_p[followers] + 0.5 * tick_s * (ref_v[followers] + out_v[followers])
        return out_p, out_v
