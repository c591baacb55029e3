"""The safety verdict from reported positions: pairs compared at the same vehicle time, a silent vehicle's
last position never used, breaches named with the pair, the time and the depth, clocks of vehicles that
booted apart lined up from arrival times; and the reference slowed (not jumping) after a late tick."""

from __future__ import annotations

import numpy as np
import pytest

from mavformation.geometry import Circle
from mavformation.runtime.control_loop import reference_step
from mavformation.runtime.verdict import MAX_GAP_S, align, clock_offsets, judge
from mavformation.world import Bounds, World

WORLD = World(Bounds(0.0, 100.0, 0.0, 100.0), (Circle(np.array([50.0, 80.0]), 2.0),))


def _track(t: np.ndarray, x: np.ndarray, y: np.ndarray, *, boot_s: float = 0.0, latency_s: float = 0.01
           ) -> np.ndarray:
    """Fleet.tracks rows: (vehicle s, ground s, north, east, down); core x = east, y = north."""
    return np.stack([t + boot_s, t + latency_s, y, x, np.full_like(t, -10.0)], axis=1)


def test_pairs_are_compared_at_the_same_vehicle_time_not_at_their_last_reports() -> None:
    # two vehicles 4 m apart moving east at 2 m/s, reported at different instants (0.04 s apart)
    t_a = np.arange(0.0, 10.0, 0.04)
    t_b = t_a + 0.02
    a = _track(t_a, 10.0 + 2.0 * t_a, np.full_like(t_a, 20.0))
    b = _track(t_b, 10.0 + 2.0 * t_b, np.full_like(t_b, 24.0))
    verdict = judge(align([a, b]), [1, 2], WORLD, vehicle_radius_m=0.3, separation_m=1.5)
    # comparing latest reports would mix positions 0.02 s apart (0.04 m along track): interpolated = 4 m
    assert verdict.min_separation_m == pytest.approx(4.0, abs=1e-9)
    assert verdict.safe and verdict.unobserved == ()
    assert verdict.samples == t_a.size + t_b.size


def test_a_silent_vehicles_last_position_is_not_a_position() -> None:
    t = np.arange(0.0, 20.0, 0.04)
    a = _track(t, 10.0 + 2.0 * t, np.full_like(t, 20.0))
    # vehicle 2 flies 3 m beside vehicle 1 but is silent from 5 to 12 s; its last report is (20, 23).
    # Vehicle 3 flies north through exactly that point at t = 8 s, when vehicle 2 is really at (26, 23):
    # judged with the stale position it would be a 0 m "breach"
    heard = (t < 5.0) | (t > 12.0)
    b = _track(t[heard], 10.0 + 2.0 * t[heard], np.full(heard.sum(), 23.0))
    c = _track(t, np.full_like(t, 20.0), 23.0 + 2.0 * (t - 8.0))
    verdict = judge(align([a, b, c]), [1, 2, 3], WORLD, vehicle_radius_m=0.3, separation_m=1.5)
    # the real closest pair: vehicles 1 and 3 at t = 5.75 s, 1.5·√2 m apart
    assert verdict.min_separation_m == pytest.approx(1.5 * np.sqrt(2.0), abs=1e-3)  # on the 25 Hz grid
    assert verdict.separation_at is not None and verdict.separation_at[1:] == (1, 3)
    assert verdict.safe
    (sysid, start, end), = verdict.unobserved
    assert sysid == 2 and start == pytest.approx(t[heard][t[heard] < 5.0][-1]) and end > 12.0


def test_a_separation_breach_names_the_pair_the_time_and_the_depth() -> None:
    t = np.arange(0.0, 10.0, 0.04)
    a = _track(t, 10.0 + 2.0 * t, np.full_like(t, 20.0))
    gap = 3.0 - 2.0 * np.clip(1.0 - np.abs(t - 6.0), 0.0, 1.0)  # closes to 1.0 m at t = 6 s
    b = _track(t, 10.0 + 2.0 * t, 20.0 + gap)
    verdict = judge(align([a, b]), [4, 7], WORLD, vehicle_radius_m=0.3, separation_m=1.5)
    assert not verdict.safe
    (breach,) = verdict.breaches
    assert breach.kind == "separation" and breach.sysids == (4, 7)
    assert breach.time_s == pytest.approx(6.0, abs=0.04) and breach.value_m == pytest.approx(1.0, abs=0.1)
    assert breach.reason().startswith("separation breach: sysids 4 and 7 1.0") and "0.50 m inside d_sep" \
        in breach.reason()


def test_a_clearance_breach_reports_the_depth_into_the_obstacle() -> None:
    t = np.arange(0.0, 4.0, 0.04)
    # straight at the circle (50, 80) r 2: the centre reaches 1.5 m from its middle at t = 2 s, then back
    y = 80.0 - 1.5 - 3.0 * np.abs(t - 2.0)
    a = _track(t, np.full_like(t, 50.0), y)
    verdict = judge(align([a]), [3], WORLD, vehicle_radius_m=0.3, separation_m=1.5)
    (breach,) = verdict.breaches
    assert breach.kind == "clearance" and breach.sysids == (3,)
    assert breach.depth_m == pytest.approx(0.8, abs=1e-9)  # 0.5 m inside the circle + the 0.3 m disk
    assert breach.time_s == pytest.approx(2.0, abs=0.04)
    assert verdict.clearance_by_vehicle_m[0] == pytest.approx(-0.8, abs=1e-9)
    assert "sysid 3 0.80 m into an obstacle at t = 2.0" in breach.reason()


def test_gaps_longer_than_the_interpolation_limit_are_not_bridged() -> None:
    t = np.array([0.0, 0.04, 0.08, 0.08 + MAX_GAP_S + 0.1, 0.08 + MAX_GAP_S + 0.14])
    a = _track(t, np.zeros_like(t) + 10.0, np.zeros_like(t) + 10.0)
    # vehicle 2 reported only inside vehicle 1's gap: no common observed time, no separation claim
    b = _track(np.array([0.3, 0.34]), np.array([10.5, 10.5]), np.array([10.0, 10.0]))
    verdict = judge(align([a, b]), [1, 2], WORLD, vehicle_radius_m=0.3, separation_m=1.5)
    assert verdict.min_separation_m is None and verdict.safe


def test_clocks_of_vehicles_booted_apart_are_lined_up_by_arrival_time() -> None:
    t = np.arange(0.0, 30.0, 0.04)
    a = _track(t, 10.0 + 2.0 * t, np.full_like(t, 20.0))
    b = _track(t, 10.0 + 2.0 * t, np.full_like(t, 22.0), boot_s=37.25)  # powered up 37.25 s earlier
    offsets = clock_offsets([(a[:, 0], a[:, 1]), (b[:, 0], b[:, 1])])
    np.testing.assert_allclose(offsets[1], 37.25, atol=1e-6)
    verdict = judge(align([a, b]), [1, 2], WORLD, vehicle_radius_m=0.3, separation_m=1.5)
    assert verdict.min_separation_m == pytest.approx(2.0, abs=1e-6)
    # the built-in simulator's one clock is taken as it is
    shared = judge(align([a, b], shared_clock=True), [1, 2], WORLD, vehicle_radius_m=0.3, separation_m=1.5)
    assert shared.min_separation_m is None or shared.min_separation_m > 2.0


def test_clocks_that_drift_apart_are_lined_up_along_the_flight() -> None:
    """ArduCopter SITL under load: each instance's clock runs slower than real time, its own way."""
    g = np.arange(0.0, 140.0, 0.04)  # arrival (ground) times
    a = np.stack([g, g + 0.01, np.full_like(g, 20.0), 10.0 + 2.0 * g, np.full_like(g, -10.0)], axis=1)
    slow = 37.25 + 0.98 * g  # booted earlier, its clock 2 % slow: 2.8 s behind after 140 s
    b = np.stack([slow, g + 0.01, np.full_like(g, 20.0), 12.0 + 2.0 * g, np.full_like(g, -10.0)], axis=1)
    verdict = judge(align([a, b]), [1, 2], WORLD, vehicle_radius_m=0.3, separation_m=1.5)
    # 2 m apart in line at 2 m/s; one constant offset would be 1.4 s off at the ends: 2.0 -+ 2.8 m
    assert verdict.min_separation_m == pytest.approx(2.0, abs=0.01) and verdict.safe


def test_a_late_tick_slows_the_reference_instead_of_letting_the_targets_jump() -> None:
    assert reference_step(0.050, 0.05, 0.25) == (0.050, 0.0)  # on time
    assert reference_step(0.062, 0.05, 0.25) == (0.062, 0.0)  # jitter within a quarter period
    step, late = reference_step(0.350, 0.05, 0.25)  # the ground stalled for 0.3 s
    assert step == 0.05 and late == pytest.approx(0.3)
