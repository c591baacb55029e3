"""Properties of the sim's vectorized point-mass dynamics (PX4-like cascaded tracking with limits)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from mavformation_sim.dynamics import PointMassFleet
from mavformation_sim.flavour import PX4

TUNING = PX4().tuning(PX4().new_params(1))
DT = 0.02

coordinate = st.floats(-40.0, 40.0, allow_nan=False)
altitude = st.floats(-30.0, -1.0, allow_nan=False)
target = st.tuples(coordinate, coordinate, altitude)


def _fleet(n: int, z: float = -5.0) -> PointMassFleet:
    fleet = PointMassFleet(np.tile([0.0, 0.0, z], (n, 1)), np.zeros(n))
    fleet.armed[:] = True
    fleet.on_ground[:] = False
    for i in range(n):
        fleet.set_limits(i, TUNING, TUNING.xy_cruise_m_s)
    return fleet


@settings(max_examples=10, deadline=None)
@given(st.lists(target, min_size=1, max_size=6))
def test_position_setpoints_converge_within_the_limits(targets: list[tuple[float, float, float]]) -> None:
    fleet = _fleet(len(targets))
    for i, t in enumerate(targets):
        fleet.set_guidance(i, np.array(t), yaw_sp=0.5)
    peak_xy, peak_up, peak_down, peak_acc = 0.0, 0.0, 0.0, 0.0
    for _ in range(int(30.0 / DT)):
        fleet.step(DT)
        v, a = fleet.velocity_ned_m_s, fleet.acceleration_ned_m_s2
        peak_xy = max(peak_xy, float(np.hypot(v[:, 0], v[:, 1]).max()))
        peak_up = max(peak_up, float(-v[:, 2].min()))
        peak_down = max(peak_down, float(v[:, 2].max()))
        peak_acc = max(peak_acc, float(np.hypot(a[:, 0], a[:, 1]).max()))
    assert np.allclose(fleet.position_ned_m, np.array(targets), atol=0.05)
    assert np.allclose(fleet.yaw_rad, 0.5, atol=1e-3)
    assert peak_xy <= TUNING.xy_cruise_m_s * 1.05
    assert peak_up <= TUNING.z_up_m_s * 1.05 and peak_down <= TUNING.z_down_m_s * 1.05
    assert peak_acc <= TUNING.acc_xy_m_s2 + 1e-9


@settings(max_examples=15, deadline=None)
@given(st.tuples(st.floats(-4, 4), st.floats(-4, 4), st.floats(-1, 1)))
def test_velocity_setpoints_are_tracked_per_vehicle(vel: tuple[float, float, float]) -> None:
    fleet = _fleet(2, z=-20.0)
    fleet.set_guidance(0, None, np.array(vel))
    fleet.set_guidance(1, np.array([0.0, 0.0, -20.0]))
    for _ in range(int(6.0 / DT)):  # short enough not to reach the ground from 20 m at 1 m/s
        fleet.step(DT)
    horizontal = float(np.hypot(vel[0], vel[1]))
    scale = min(1.0, TUNING.xy_cruise_m_s / horizontal) if horizontal > 0 else 1.0
    expected = (vel[0] * scale, vel[1] * scale, min(max(vel[2], -TUNING.z_up_m_s), TUNING.z_down_m_s))
    assert np.allclose(fleet.velocity_ned_m_s[0], expected, atol=0.02)  # saturated at the speed limits
    assert np.allclose(fleet.position_ned_m[1], (0.0, 0.0, -20.0), atol=1e-6)  # the other one holds


def test_disarmed_vehicle_falls_and_rests_on_the_ground() -> None:
    fleet = _fleet(1)
    fleet.armed[0] = False
    for _ in range(int(3.0 / DT)):
        fleet.step(DT)
    assert fleet.position_ned_m[0, 2] == 0.0 and fleet.on_ground[0]
    assert np.all(fleet.velocity_ned_m_s[0] == 0.0)
