"""The standard setpoint programme: what is commanded at time t after its start, relative to a hover point.

Position steps (north, east, up, back diagonally); a velocity ramp north to 3 m/s and back to rest,
flown like the formation's references (the ramp's position with its velocity as feed-forward: PX4 SIH
lets the height drift ~1.5 m under velocity-only setpoints and does not fly a velocity on one axis mixed
with positions on the others, docs/calibration.md); a hold; one lap of a 5 m circle flown the same way;
a final hold. Yaw is held at north throughout, so the heading never couples into the horizontal response.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..dynamics import FloatArray

# SET_POSITION_TARGET_LOCAL_NED type_mask (a set bit ignores the field): acceleration, force and yaw rate
# are never used; position-only and velocity-only additionally ignore the other group
_IGNORE_ACC_RATE = 0b1101_1100_0000
POSITION_MASK = _IGNORE_ACC_RATE | 0b111_000
POSITION_VELOCITY_MASK = _IGNORE_ACC_RATE

RATE_HZ = 20.0  # setpoints per second (PX4 needs > 2 Hz to stay in OFFBOARD)
_STEPS: tuple[tuple[float, tuple[float, float, float]], ...] = (  # (until t, offset N, E, D)
    (2.0, (0.0, 0.0, 0.0)), (10.0, (6.0, 0.0, 0.0)), (18.0, (6.0, 6.0, 0.0)), (24.0, (6.0, 6.0, -3.0)),
    (30.0, (0.0, 0.0, 0.0)),
)
FIRST_STEP_S, FIRST_STEP_NORTH_M = _STEPS[0][0], _STEPS[1][1][0]  # the first step: 6 m north at t = 2 s
RAMP_START_S, RAMP_S, RAMP_HOLD_S, RAMP_SPEED_M_S = 30.0, 6.0, 2.0, 3.0
RAMP_END_S = RAMP_START_S + 2.0 * RAMP_S + RAMP_HOLD_S
RAMP_DISTANCE_M = RAMP_SPEED_M_S * (RAMP_S + RAMP_HOLD_S)  # area under the trapezoid
CIRCLE_START_S = RAMP_END_S + 4.0
CIRCLE_RADIUS_M, CIRCLE_SPEED_M_S = 5.0, 2.0
CIRCLE_END_S = CIRCLE_START_S + 2.0 * math.pi * CIRCLE_RADIUS_M / CIRCLE_SPEED_M_S
DURATION_S = CIRCLE_END_S + 4.0


@dataclass(frozen=True, slots=True)
class Command:
    """One setpoint: type_mask and the NED position / velocity (unused fields are 0, as on the wire)."""

    mask: int
    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray


def _ramp_speed(t: float) -> float:
    u = t - RAMP_START_S
    if u < RAMP_S:
        return RAMP_SPEED_M_S * u / RAMP_S
    if u < RAMP_S + RAMP_HOLD_S:
        return RAMP_SPEED_M_S
    return RAMP_SPEED_M_S * max(0.0, RAMP_END_S - t) / RAMP_S


def _ramp_distance(t: float) -> float:
    """How far north the ramp has gone by t (the integral of `_ramp_speed`)."""
    u = min(max(t - RAMP_START_S, 0.0), 2.0 * RAMP_S + RAMP_HOLD_S)
    up = min(u, RAMP_S)
    cruise = min(max(u - RAMP_S, 0.0), RAMP_HOLD_S)
    down = max(u - RAMP_S - RAMP_HOLD_S, 0.0)
    v = RAMP_SPEED_M_S
    return 0.5 * v * up**2 / RAMP_S + v * cruise + v * down - 0.5 * v * down**2 / RAMP_S


def command_at(t_s: float, start_ned_m: FloatArray) -> Command:
    """The setpoint t_s seconds into the programme, which starts hovering at start_ned_m."""
    zero = np.zeros(3)
    for until, offset in _STEPS:
        if t_s < until:
            return Command(POSITION_MASK, start_ned_m + np.array(offset), zero)
    if t_s < RAMP_END_S:
        pos = start_ned_m + np.array([_ramp_distance(t_s), 0.0, 0.0])
        return Command(POSITION_VELOCITY_MASK, pos, np.array([_ramp_speed(t_s), 0.0, 0.0]))
    hold = start_ned_m + np.array([RAMP_DISTANCE_M, 0.0, 0.0])
    if CIRCLE_START_S <= t_s < CIRCLE_END_S:
        # the circle starts at the hold point, heading east, centred R south of it
        w = CIRCLE_SPEED_M_S / CIRCLE_RADIUS_M
        phase = w * (t_s - CIRCLE_START_S)
        centre = hold - np.array([CIRCLE_RADIUS_M, 0.0, 0.0])
        pos = centre + CIRCLE_RADIUS_M * np.array([math.cos(phase), math.sin(phase), 0.0])
        vel = CIRCLE_SPEED_M_S * np.array([-math.sin(phase), math.cos(phase), 0.0])
        return Command(POSITION_VELOCITY_MASK, pos, vel)
    return Command(POSITION_MASK, hold, zero)
