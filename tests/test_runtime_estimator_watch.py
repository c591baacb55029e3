"""The estimator watch: a vehicle whose reported velocities its own positions deny stops the flight."""

from __future__ import annotations

import numpy as np

from mavformation.runtime.estimator_watch import MAX_GAP_S, MAX_MISMATCH_M, WINDOW_S, EstimatorWatch

TICK_S = 0.05


def _feed(watch: EstimatorWatch, t: np.ndarray, xy: np.ndarray, vel: np.ndarray
          ) -> tuple[float, tuple[int, float, float]] | None:
    """Tick by tick, one report per vehicle per tick; (time, fault) of the first fault."""
    for k in range(t.shape[0]):
        fault = watch.observe(t[k], xy[k], vel[k])
        if fault is not None:
            return float(t[k, fault[0]]), fault
    return None


def test_a_velocity_its_positions_deny_is_a_fault_and_gps_wander_is_not() -> None:
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 60.0, TICK_S)
    n = t.size
    # vehicle 0 flies 1 m/s east and reports it, with GPS-grade wander: positions off by up to 0.3 m (a
    # random walk squashed into that bound, like an EKF's corrections), velocity noise 0.15 m/s
    wander = np.cumsum(rng.normal(0.0, 0.02, (n, 2)), axis=0)
    healthy_xy = np.stack([t, np.zeros(n)], axis=1) + 0.3 * np.tanh(wander)
    healthy_vel = np.stack([np.ones(n), np.zeros(n)], axis=1) + rng.normal(0.0, 0.15, (n, 2))
    # vehicle 1 hovers (its positions drift 0.04 m/s south) but from t = 20 s reports 1.1 m/s north
    faulty_xy = np.stack([np.full(n, 5.0), 10.0 - 0.04 * t], axis=1)
    faulty_vel = np.zeros((n, 2))
    faulty_vel[t >= 20.0, 1] = 1.1
    stamps = np.stack([t, t + 3.7], axis=1)  # booted apart: each on its own clock
    got = _feed(EstimatorWatch(2), stamps, np.stack([healthy_xy, faulty_xy], axis=1),
                np.stack([healthy_vel, faulty_vel], axis=1))
    assert got is not None
    when, (index, mismatch, span) = got
    assert index == 1 and mismatch > MAX_MISMATCH_M and span <= WINDOW_S
    # 1.14 m/s apart: past 8 m about 7 s after the fault began
    assert 20.0 + 3.7 + 6.0 < when < 20.0 + 3.7 + 8.0
    # the healthy vehicle alone, the whole minute: no fault
    assert _feed(EstimatorWatch(1), stamps[:, :1], healthy_xy[:, None], healthy_vel[:, None]) is None


def test_an_outage_starts_the_window_again() -> None:
    t = np.arange(0.0, 30.0, TICK_S)
    xy = np.zeros((t.size, 1, 2))
    vel = np.zeros((t.size, 1, 2))
    vel[:, 0, 0] = 0.9  # 0.9 m/s reported, not flown: 9 m over a full window
    silent = (t > 6.0) & (t < 6.0 + 2 * MAX_GAP_S)  # every 6.5 s a 1 s outage keeps the window short
    silent |= (t > 12.5) & (t < 13.5)
    silent |= (t > 19.0) & (t < 20.0)
    stamps = np.where(silent, np.nan, t)[:, None]
    got = _feed(EstimatorWatch(1), stamps, xy, vel)
    assert got is not None and got[0] > 20.0 + 8.0  # only the last, uninterrupted stretch is judged
