"""Test-grade in-process fleet of ideal double integrators, for benchmarks and tests of the control laws.

Not the product simulator (that is `sim/`, reached over MAVLink). Each vehicle is a point mass whose
"autopilot" tracks the last received setpoint (p, v, a), propagated through the tick, with the
tracking law of `formation.control.tracking_acceleration` at `substep_s`. The ground controller runs at
the configured loop rate and sees telemetry `delay_ticks` old; with `loss > 0` each telemetry sample
and each setpoint is dropped independently (the receiver keeps the last one it got).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mavformation.formation.control import FormationController, tracking_acceleration
from mavformation.formation.metrics import (
    footprint_clearance_m,
    formation_error_m,
    min_separation_over_m,
    vehicle_clearance_m,
)
from mavformation.world import World

FloatArray = NDArray[np.float64]

HULL_EVERY_TICKS = 4


@dataclass(frozen=True, slots=True)
class FlightResult:
    """Outcome of one ideal flight. δpf statistics cover t > skip_s; min_clearance_m is of vehicle centres."""

    success: bool
    reason: str
    duration_s: float
    max_dpf_m: float
    mean_dpf_m: float
    max_dpf_cmd_m: float
    min_clearance_m: float
    min_footprint_clearance_m: float  # of the vehicles' convex hull, sampled every HULL_EVERY_TICKS
    min_separation_m: float
    max_leader_error_m: float
    goal_error_m: float


def fly_ideal(controller: FormationController, world: World, *, vehicle_radius_m: float,
              delay_ticks: int = 1,
              loss: float = 0.0, rng: np.random.Generator | None = None, skip_s: float = 10.0,
              substep_s: float = 0.01, settle_s: float = 3.0, goal_radius_m: float = 1.0) -> FlightResult:
    """Fly `controller`'s maneuver from rest on its start targets.

    The flight ends `settle_s` after the maneuver once every vehicle is within `goal_radius_m` of its
    final target, or at the time limit 3·T + 60 s (docs/algorithms.md §8.1), which makes it a timeout.
    """
    if loss > 0.0 and rng is None:
        raise ValueError("fly_ideal: loss > 0 needs an rng")
    maneuver, control, graph = controller.maneuver, controller.control, controller.graph
    leaders = list(graph.shape.leaders)
    tick = 1.0 / control.rate_hz
    n_sub = max(1, round(tick / substep_s))
    h = tick / n_sub
    time_limit = 3.0 * maneuver.duration_s + 60.0

    p = np.array(maneuver.reference_at_time(0.0).position_m, copy=True)
    v = np.zeros_like(p)
    history = [(p.copy(), v.copy())] * (delay_ticks + 1)
    seen_p, seen_v = p.copy(), v.copy()
    last_acc = np.zeros_like(p)
    sp_p, sp_v, sp_a, sp_age = p.copy(), v.copy(), np.zeros_like(p), np.zeros(p.shape[0])
    state = controller.initial_state()
    dpf: list[float] = []
    dpf_cmd: list[float] = []
    track: list[FloatArray] = []  # positions after every tick; clearance and separation are batched
    max_lead = 0.0
    t, finished_at, goal_error = 0.0, None, math.inf
    final_targets = maneuver.targets_at(maneuver.length_m)
    while t < time_limit:
        # telemetry: the sample from `delay_ticks` ago, unless it was lost on the way
        old_p, old_v = history[0]
        fresh = _delivered(p.shape[0], loss, rng)
        seen_p[fresh], seen_v[fresh] = old_p[fresh], old_v[fresh]
        state, cmd = controller.step(state, t, seen_p, seen_v, last_acc)
        last_acc = np.array(cmd.acceleration_m_s2, copy=True)
        got = _delivered(p.shape[0], loss, rng)
        sp_p[got], sp_v[got], sp_a[got], sp_age[got] = (cmd.position_m[got], cmd.velocity_m_s[got],
                                                        cmd.acceleration_m_s2[got], 0.0)
        for _ in range(n_sub):
            tau = sp_age[:, None]
            target_p = sp_p + sp_v * tau + 0.5 * sp_a * tau**2
            target_v = sp_v + sp_a * tau
            u = tracking_acceleration(p, v, setpoint_position_m=target_p, setpoint_velocity_m_s=target_v,
                                      setpoint_acceleration_m_s2=sp_a, kp=control.leader_kp,
                                      kv=control.leader_kv)
            v = v + h * u
            p = p + h * v
            sp_age += h
        t += tick
        history = [*history[1:], (p.copy(), v.copy())]
        if not np.all(np.isfinite(p)) or float(np.max(np.abs(p))) > 1e6:
            return _result("diverged", t, (dpf, dpf_cmd), _extremes(world, track, max_lead, math.inf)[:-1],
                           math.inf)
        track.append(p.copy())
        # the leaders' commanded positions are the maneuver's targets at the current progress
        commanded = cmd.position_m[leaders]
        max_lead = max(max_lead, float(np.max(np.hypot(*(p[leaders] - commanded).T))))
        if t > skip_s:
            dpf.append(formation_error_m(graph, p))
            dpf_cmd.append(formation_error_m(graph, p, commanded))
        if finished_at is None and controller.finished(state):
            finished_at = t
        if finished_at is not None:
            # the maneuver is over: settle, then stop as soon as every vehicle is at its goal (a slow law
            # may take longer; only the time limit makes that a timeout)
            goal_error = float(np.max(np.hypot(*(p - final_targets).T)))
            if t >= finished_at + settle_s and goal_error <= goal_radius_m:
                break
    min_clear, min_sep, max_lead, goal_error, hull_clear = _extremes(world, track, max_lead, goal_error)
    if min_clear < vehicle_radius_m:
        reason = "collision"
    elif min_sep < 2.0 * vehicle_radius_m:
        reason = "separation"
    elif goal_error > goal_radius_m:
        reason = "timeout"
    else:
        reason = "ok"
    return _result(reason, t, (dpf, dpf_cmd), (min_clear, min_sep, max_lead, goal_error), hull_clear)


def _extremes(world: World, track: list[FloatArray], max_lead: float, goal_error: float
              ) -> tuple[float, float, float, float, float]:
    """(min vehicle clearance, min separation, max leader error, goal error, min footprint clearance)."""
    if not track:
        return math.inf, math.inf, max_lead, goal_error, math.inf
    positions = np.stack(track)  # (T, N, 2)
    clearance = vehicle_clearance_m(world, positions.reshape(-1, 2))
    separation = min_separation_over_m(positions)
    # the hull test is ~0.5 ms, so it is sampled; it never exceeds the vehicles' own clearance
    hull = min(footprint_clearance_m(world, p) for p in positions[::HULL_EVERY_TICKS])
    return clearance, separation, max_lead, goal_error, hull


def _delivered(count: int, loss: float, rng: np.random.Generator | None) -> NDArray[np.bool_]:
    """Which of `count` messages arrive when each is lost with probability `loss`."""
    if loss <= 0.0 or rng is None:
        return np.ones(count, dtype=bool)
    return np.asarray(rng.random(count) >= loss)


def _result(reason: str, t: float, errors: tuple[list[float], list[float]],
            extremes: tuple[float, float, float, float], footprint_clearance: float) -> FlightResult:
    dpf, dpf_cmd = errors
    min_clear, min_sep, max_lead, goal_error = extremes
    return FlightResult(success=reason == "ok", reason=reason, duration_s=t,
                        max_dpf_m=max(dpf, default=math.nan),
                        mean_dpf_m=float(np.mean(dpf)) if dpf else math.nan,
                        max_dpf_cmd_m=max(dpf_cmd, default=math.nan), min_clearance_m=min_clear,
                        min_footprint_clearance_m=footprint_clearance,
                        min_separation_m=min_sep, max_leader_error_m=max_lead, goal_error_m=goal_error)
