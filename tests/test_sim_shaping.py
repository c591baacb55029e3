"""ArduCopter's command shaping in the sim (sim/shaping.py): the trajectory to a position step keeps its
acceleration and jerk limits and settles on the target (ArduPilot's shaping itself overshoots a 6 m step
by ~0.16 m at the default limits; the recorded ArduCopter SITL track by 0.28 m), and a lower WPNAV_ACCEL
arrives later."""

from __future__ import annotations

import numpy as np
from mavformation_sim.dynamics import PHYSICS_DT_S
from mavformation_sim.flavour import flavour_named
from mavformation_sim.shaping import Trajectory

STEP_M = 6.0


def _fly_step(wpnav_accel_cm_s2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions north, accelerations (N, 2), arrival time) of the shaped trajectory to a 6 m step."""
    flavour = flavour_named("ardupilot")
    params = flavour.new_params(1)
    params.set("WPNAV_ACCEL", wpnav_accel_cm_s2)
    tuning = flavour.tuning(params, "calibrated")
    shaper = Trajectory(1)
    shaper.set_limits(0, tuning)
    zero = np.zeros(3)
    shaper.aim(0, np.array([STEP_M, 0.0, -5.0]), np.full(3, np.nan), np.full(3, np.nan),
               here=np.array([0.0, 0.0, -5.0]), velocity=zero, acceleration=zero)
    speed = np.full(1, tuning.offboard_xy_m_s)
    north, acc = [], []
    for _ in range(int(20.0 / PHYSICS_DT_S)):
        shaper.step(PHYSICS_DT_S, speed, np.full(1, tuning.z_up_m_s), np.full(1, tuning.z_down_m_s))
        north.append(shaper.position[0, 0])
        acc.append(shaper.acceleration[0, :2].copy())
    track = np.array(north)
    arrived = np.argmax(track >= STEP_M - 0.05) * PHYSICS_DT_S
    return track, np.array(acc), np.array(arrived)


def test_a_shaped_step_keeps_its_limits_and_settles_on_the_target() -> None:
    track, acc, _ = _fly_step(250.0)
    assert np.max(np.linalg.norm(acc, axis=1)) <= 2.5 + 1e-6  # WPNAV_ACCEL
    jerk = np.linalg.norm(np.diff(acc, axis=0), axis=1) / PHYSICS_DT_S
    assert np.max(jerk) <= 5.0 + 1e-6  # PSC_JERK_XY
    assert np.max(track) <= 1.05 * STEP_M and abs(track[-1] - STEP_M) < 0.01


def test_a_lower_wpnav_accel_arrives_later() -> None:
    _, _, fast = _fly_step(250.0)
    _, acc_slow, slow = _fly_step(100.0)
    assert np.max(np.linalg.norm(acc_slow, axis=1)) <= 1.0 + 1e-6
    assert slow > fast + 0.5
