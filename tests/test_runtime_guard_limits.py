"""The pure parts of flying real autopilots: the follower loop through a lagging position controller,
the progress factor from the vehicles' limits, the separation guard's prediction and its rate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavformation.config import ControlConfig
from mavformation.errors import StabilityError
from mavformation.formation.control import check_stability, derated_gains
from mavformation.formation.tracking import (
    PX4_TAU_S,
    TRACKING_MARGIN,
    check_tracking,
    lag_tau_s,
    lagged_spectral_radius,
)
from mavformation.runtime.guard import (
    HOLD_GIVE_UP_S,
    VELOCITY_ERROR_S,
    SeparationGuard,
    guard_margin_m,
    horizon_s,
    predicted_min_distance,
)
from mavformation.runtime.limits import VehicleLimits, progress_factor, required_motion
from tests.test_formation_control import GRAPH, MANEUVER


def test_target_law_never_feeds_the_followers_lag_back() -> None:
    control = ControlConfig()  # follower_law = target
    ground = check_stability(GRAPH, control)
    for tau in (PX4_TAU_S, lag_tau_s("ardupilot", 2.5, 5.0), 1.0):
        # the lag only adds its own decaying mode e^{-dt/τ}: the loop is the ground's
        expected = max(ground, math.exp(-1.0 / control.rate_hz / tau))
        assert lagged_spectral_radius(GRAPH, control, tau) == pytest.approx(expected, abs=1e-9)
        assert check_tracking(GRAPH, control, tau) <= 1.0 - TRACKING_MARGIN


@pytest.mark.parametrize("law", ["consensus", "feedforward"])
def test_laws_that_read_the_followers_telemetry_are_refused_on_lagging_vehicles(law: str) -> None:
    control = derated_gains(GRAPH, ControlConfig(), law)  # stable where vehicles land on the setpoints
    assert check_stability(GRAPH, control) < 1.0
    assert lagged_spectral_radius(GRAPH, control, PX4_TAU_S) > 1.0
    with pytest.raises(StabilityError, match=r"τ = 0.20 s.*follower_law='target'"):
        check_tracking(GRAPH, control, PX4_TAU_S)


def test_lag_of_each_flavour() -> None:
    assert lag_tau_s("px4", 3.0, 4.0) == PX4_TAU_S
    assert lag_tau_s("ardupilot", 2.5, 5.0) == pytest.approx(0.5)  # WPNAV_ACCEL 250 cm/s², PSC_JERK_XY 5
    assert lag_tau_s("ardupilot", 1.0, 5.0) == pytest.approx(0.2)


def _limits(speed: float, accel: float) -> VehicleLimits:
    return VehicleLimits("px4", speed, accel, 4.0, ("test",))


def test_progress_factor_keeps_every_vehicle_within_the_margin_of_the_slowest() -> None:
    speed, accel = required_motion(MANEUVER)
    assert speed > 0.0 and accel > 0.0
    fast = progress_factor(MANEUVER, [_limits(100.0, 100.0)] * 3)
    assert fast.factor == 1.0
    slow = progress_factor(MANEUVER, [_limits(100.0, 100.0), _limits(speed / 2, 100.0)], margin=0.7)
    assert slow.factor == pytest.approx(0.35)  # speed scales with k: 0.7 * (v/2) / v
    weak = progress_factor(MANEUVER, [_limits(100.0, accel / 4)], margin=0.7)
    assert weak.factor == pytest.approx(math.sqrt(0.7 / 4))  # acceleration scales with k²
    assert weak.factor**2 * accel <= 0.7 * accel / 4 + 1e-12


def _planned(xy: np.ndarray, vel: np.ndarray, times: np.ndarray) -> np.ndarray:
    return xy[None] + vel[None] * times[:, None, None]


def test_prediction_follows_the_plan_and_only_tracking_errors_count() -> None:
    times = horizon_s()
    xy = np.array([[0.0, 0.0], [3.0, 0.0]])
    closing = np.array([[0.25, 0.0], [-0.25, 0.0]])  # the plan closes the pair at 0.5 m/s
    planned = _planned(xy, closing, times)
    d, _, _ = predicted_min_distance(xy, closing, planned, times)
    assert d == pytest.approx(3.0 - 0.5 * times[-1])  # on the plan: exactly the plan's distance
    parallel = _planned(xy, np.zeros_like(xy), times)
    d, _, _ = predicted_min_distance(xy, closing, parallel, times)  # the plan holds, the vehicles close
    assert d == pytest.approx(3.0 - 0.5 * VELOCITY_ERROR_S)  # the velocity error carried that long


def test_a_pair_whose_tracking_errors_differ_is_predicted_closer_by_twice_that_difference() -> None:
    times = horizon_s()
    targets = np.array([[0.0, 0.0], [3.0, 0.0]])
    planned = _planned(targets, np.zeros_like(targets), times)
    lagging = targets + np.array([[0.0, 0.2], [0.0, -0.2]])  # 0.4 m apart in error, not closing now
    still = np.zeros_like(targets)
    d, _, _ = predicted_min_distance(lagging, still, planned, times)
    assert d == pytest.approx(math.hypot(3.0, 0.4))  # the current errors carried on: no closer
    d, _, _ = predicted_min_distance(lagging, still, planned, times, overshoot=2.0)
    assert d == pytest.approx(3.0 - 2.0 * 0.4)  # they may swap sides (an integrator's overshoot)
    same = targets + 0.3  # a common error: a shifted formation, no closer at all
    d, _, _ = predicted_min_distance(same, still, planned, times, overshoot=2.0)
    assert d == pytest.approx(3.0)


def test_a_shortfall_within_the_vehicles_stated_accuracy_does_not_count() -> None:
    """GPS-grade vehicles (PX4 SIH states 0.29 m) at rest on their targets wander by about that much:
    holding the formation cannot shrink it, so only what lies beyond a_i + a_j counts."""
    times = horizon_s()
    targets = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 5.0]])
    planned = _planned(targets, np.zeros_like(targets), times)
    still = np.zeros_like(targets)
    accuracy = np.array([0.29, 0.29, 0.29])
    wander = targets + np.array([[0.25, 0.0], [-0.25, 0.0], [0.0, 0.0]])  # the pair 0.5 m closer than planned
    d, _, _ = predicted_min_distance(wander, still, planned, times, overshoot=2.0)
    assert d == pytest.approx(2.0 - 2.0 * 0.5)  # counted as tracking error: 1.0 m, a hold that never ends
    d, _, _ = predicted_min_distance(wander, still, planned, times, overshoot=2.0, accuracy_m=accuracy)
    assert d == pytest.approx(2.0)  # within 0.58 m: what the two positions are known to
    far = targets + np.array([[0.6, 0.0], [-0.6, 0.0], [0.0, 0.0]])  # 1.2 m closer: beyond the accuracy
    d, _, _ = predicted_min_distance(far, still, planned, times, overshoot=2.0, accuracy_m=accuracy)
    assert d == pytest.approx(2.0 - 2.0 * (1.2 - 0.58))  # the shortfall beyond it, overshoot and all
    apart = targets + np.array([[-0.3, 0.0], [0.3, 0.0], [0.0, 0.0]])  # farther apart than planned
    d, a, b = predicted_min_distance(apart, still, planned, times, overshoot=2.0, accuracy_m=accuracy)
    assert (a, b) == (0, 1) and d == pytest.approx(2.0 - 2.0 * (0.6 - 0.58))  # an overshoot may swing back


@pytest.mark.parametrize(("offset_m", "resumes"), [(0.25, True), (0.6, False)])
def test_a_hold_ends_when_what_is_left_is_within_the_vehicles_accuracy(offset_m: float,
                                                                        resumes: bool) -> None:
    """Held at rest, a pair 0.5 m short of its plan (GPS wander of two 0.29 m vehicles) is let go, at a
    rate that gives the allowance back as it rises; 1.2 m short (beyond 0.58 m) stays held."""
    times = horizon_s()
    targets = np.array([[0.0, 0.0], [2.0, 0.0]])
    planned = _planned(targets, np.zeros_like(targets), times)
    xy = targets + np.array([[offset_m, 0.0], [-offset_m, 0.0]])
    still = np.zeros_like(targets)
    guard = SeparationGuard(1.0, guard_margin_m(1.0, 1.6), (1, 2), lambda *_a, **_k: None,
                            accuracy_m=np.array([0.29, 0.29]))
    guard.hold()
    t = 0.0
    for _ in range(round(1.2 * HOLD_GIVE_UP_S / 0.05)):
        guard.rate(xy, still, planned, times, now_s=t, dt_s=0.05)
        t += 0.05
    assert (guard.current > 0.2) is resumes and (guard.current < 1.0)  # never free while 0.5 m short
    assert (guard.stuck(t) is None) is resumes


def _rotating(xy: np.ndarray, rate_rad_s: float, times: np.ndarray) -> np.ndarray:
    """Targets turning rigidly about the origin: every pair keeps its distance."""
    c, s = np.cos(rate_rad_s * times)[:, None], np.sin(rate_rad_s * times)[:, None]
    x, y = xy[None, :, 0], xy[None, :, 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def test_a_fleet_held_at_rest_on_a_turning_plan_is_predicted_on_the_plan_and_resumes() -> None:
    times = horizon_s()
    pair = np.array([[-3.0, 0.8], [-3.0, -0.8]])  # the rear pair at the lateral floor, 1.6 m apart
    turning = _rotating(pair, 0.5, times)
    still = np.zeros_like(pair)
    d, _, _ = predicted_min_distance(pair, still, turning, times, 0.0)  # held: the targets stand still
    assert d == pytest.approx(1.6)
    d, _, _ = predicted_min_distance(pair, still, turning, times)  # flying: at rest is a velocity error
    assert d < 1.5
    guard = SeparationGuard(1.5, guard_margin_m(1.5, 1.6), (6, 7), lambda *_a, **_k: None)
    guard.hold()
    t = 0.0
    for _ in range(40):  # the horizon is taken at the prediction rate, the fleet rests on its targets
        guard.rate(pair, still, _rotating(pair, 0.5 * guard.predict_rate, times), times, now_s=t, dt_s=0.05)
        t += 0.05
    assert guard.current > 0.0 and guard.stuck(t) is None


def test_guard_slows_holds_and_resumes_with_one_event_per_change() -> None:
    events: list[str] = []
    guard = SeparationGuard(1.5, guard_margin_m(1.5, 2.5), (1, 2), lambda _s, text, **_k: events.append(text))
    assert guard.margin_m == 0.3
    times = horizon_s()
    still = np.zeros((2, 2))
    near = np.array([[0.0, 0.0], [1.4, 0.0]])
    rates = [guard.rate(near, still, _planned(near, still, times), times, now_s=0.05 * k, dt_s=0.05)
             for k in range(40)]
    assert rates[0] < 1.0 and rates[-1] == 0.0 and np.all(np.diff(rates) <= 0.0)
    assert rates[0] == pytest.approx(1.0 - 1.0 * 0.05)  # braking below d_sep: 1.0 per second
    far = np.array([[0.0, 0.0], [2.5, 0.0]])
    for k in range(200):
        guard.rate(far, still, _planned(far, still, times), times, now_s=2.0 + 0.05 * k, dt_s=0.05)
    assert guard.current == 1.0
    assert [e.split(" (")[0] for e in events] == ["separation guard: progress slowed",
                                                 "separation guard: progress held",
                                                 "separation guard: progress slowed",
                                                 "separation guard: recovered, progress free"]
    summary = guard.as_dict()
    assert summary["interventions"] == 1 and summary["holds"] == 1 and summary["min_rate"] == 0.0


def test_a_hold_that_does_not_recover_gives_up_after_its_bound() -> None:
    guard = SeparationGuard(1.5, guard_margin_m(1.5, 2.5), (4, 5), lambda *_a, **_k: None)
    times = horizon_s()
    still = np.zeros((2, 2))
    near = np.array([[0.0, 0.0], [1.45, 0.0]])  # the plan itself keeps the pair inside the band
    t = 0.0
    while guard.state != "hold":
        guard.rate(near, still, _planned(near, still, times), times, now_s=t, dt_s=0.05)
        t += 0.05
    held_at = t - 0.05
    assert guard.stuck(held_at + HOLD_GIVE_UP_S - 0.1) is None
    for _ in range(int(HOLD_GIVE_UP_S / 0.05) + 1):
        guard.rate(near, still, _planned(near, still, times), times, now_s=t, dt_s=0.05)
        t += 0.05
    why = guard.stuck(t - 0.05)
    assert why is not None and why.startswith("separation guard: held 20 s without recovering (sysids 4-5")
    far = np.array([[0.0, 0.0], [2.5, 0.0]])
    guard.rate(far, still, _planned(far, still, times), times, now_s=t, dt_s=0.05)
    assert guard.stuck(t) is None  # winding up again: no longer a hold
