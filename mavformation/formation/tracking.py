"""The stability check against the vehicles' own position controllers: a first-order lag.

`control.closed_loop_spectral_radius` models the vehicles as landing exactly on the setpoints streamed.
A real position controller does not: PX4's multicopter position loop follows a position/velocity
setpoint with a time constant of about 0.2 s (P gain ~1 on position through a velocity loop), and
ArduCopter's jerk-limited controller needs about WPNAV_ACCEL / PSC_JERK_XY seconds to build its full
acceleration (the kinematic shaping of AC_PosControl), which lags the target by that long. The minimum
model of both is a first-order lag per axis,

    ẋ = (p - x) / τ        (x: the vehicle, p: its reference; telemetry reports x and ẋ)

and this module closes the follower loop through it: the neighbours' telemetry the laws read is the
*lagged* vehicle, so a law that feeds a follower's telemetry into its neighbours (consensus,
feedforward) feeds the followers' own lag back into the formation, and its spectral radius shows
whether that loop still decays. The `target` law reads the leaders' telemetry only — the followers'
own lag never re-enters — so the lag just adds the stable mode e^{-dt/τ}. `check_tracking` requires
ρ <= 1 - `TRACKING_MARGIN` for the vehicles' τ (docs/algorithms.md, "Tracking lag").
"""

from __future__ import annotations

import math

import numpy as np

from mavformation.config import ControlConfig
from mavformation.errors import StabilityError
from mavformation.formation.control import _law_matrices, _substeps, law_substeps
from mavformation.formation.stress import FormationGraph

PX4_TAU_S = 0.2
MIN_TAU_S = 0.05
TRACKING_MARGIN = 0.02  # the lagged loop must decay by at least 2 % per tick


def lag_tau_s(flavour: str, accel_m_s2: float, jerk_m_s3: float) -> float:
    """The first-order lag of one vehicle's position controller (s): PX4 ~0.2 s; ArduPilot a_max / j_max."""
    if flavour == "ardupilot" and jerk_m_s3 > 0.0:
        return max(MIN_TAU_S, accel_m_s2 / jerk_m_s3)
    return PX4_TAU_S


def lagged_spectral_radius(graph: FormationGraph, control: ControlConfig, tau_s: float) -> float:
    """Spectral radius per tick of the follower loop closed through vehicles that lag their references.

    State: follower reference models (p, v), previous-tick accelerations, the vehicles x, and
    `measurement_delay_ticks` past telemetry samples (x, ẋ). Leaders are exogenous (zero).
    """
    mats = _law_matrices(graph, control.follower_law)
    n = mats.own.size
    if n == 0:
        return 0.0
    dt = 1.0 / control.rate_hz
    delay = control.measurement_delay_ticks
    n_sub = _substeps(dt, control.integration_dt_s)
    h = dt / n_sub
    kp, kv = control.follower_kp, control.follower_kv
    dim = n * (4 + 2 * delay)
    basis = np.eye(dim)
    p, v, a_prev, x = (basis[k * n:(k + 1) * n] for k in range(4))
    x_dot = (p - x) / tau_s
    history = [(basis[(4 + 2 * k) * n:(5 + 2 * k) * n], basis[(5 + 2 * k) * n:(6 + 2 * k) * n])
               for k in range(delay)]
    p_meas, v_meas = history[-1] if delay else (x, x_dot)
    age = delay * dt
    p_meas = p_meas + age * v_meas + 0.5 * age**2 * a_prev
    v_meas = v_meas + age * a_prev
    _, v_new, _ = law_substeps(mats, p, v, p_meas, v_meas, a_prev=a_prev, kp=kp, kv=kv, h=h, n_sub=n_sub)
    u = (v_new - v) / dt
    p_new = p + 0.5 * dt * (v + v_new)
    x_new = x + (1.0 - math.exp(-dt / tau_s)) * (p - x)
    rows = [p_new, v_new, u, x_new]
    for hp, hv in [(x, x_dot), *history[:-1]] if delay else []:
        rows += [hp, hv]
    return float(np.max(np.abs(np.linalg.eigvals(np.vstack(rows)))))


def check_tracking(graph: FormationGraph, control: ControlConfig, tau_s: float,
                   margin: float = TRACKING_MARGIN) -> float:
    """The lagged loop's spectral radius; StabilityError naming τ and the law if it exceeds 1 - margin."""
    rho = lagged_spectral_radius(graph, control, tau_s)
    if rho > 1.0 - margin:
        raise StabilityError(
            f"follower law {control.follower_law!r} does not decay on vehicles that lag their setpoints by "
            f"τ = {tau_s:.2f} s: spectral radius {rho:.4f} > {1.0 - margin:g} (margin {margin:g}) at "
            f"{control.rate_hz:g} Hz, k_p={control.follower_kp:g}, k_v={control.follower_kv:g}; use "
            f"follower_law='target', whose followers never feed their own lag back")
    return rho
