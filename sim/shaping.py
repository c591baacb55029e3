"""ArduCopter's command shaping: the jerk-limited trajectory its position controller flies to a target.

ArduCopter does not chase a GUIDED position (or position + velocity) target directly. Each control step
it moves a *desired* state (position, velocity, acceleration) toward the target with its square-root
controllers (AP_Math/control.cpp `shape_pos_vel_accel`): the position error asks for a velocity (linear
near the target, sqrt(2·a·d) far from it, at most the speed limit) plus the target's velocity; the
velocity error asks for an acceleration (at most the acceleration limit) plus the target's acceleration;
the desired acceleration moves toward that at no more than the jerk limit. A position + velocity target
itself moves on with its velocity between messages. The vehicle's PID cascade then tracks the desired
state with its velocity and acceleration as feed-forward (dynamics.py). Horizontal limits: WPNAV_SPEED,
WPNAV_ACCEL, PSC_JERK_XY; vertical: WPNAV_SPEED_UP / _DN, WPNAV_ACCEL_Z, PSC_JERK_Z (docs/calibration.md).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .flavour import Tuning

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
_XY, _Z = slice(0, 2), slice(2, 3)
CORNER_RATIO = 1.0 / np.sqrt(2.0)  # the share of the limit kept for turning (CORNER_ACCELERATION_RATIO)


def sqrt_controller(error: FloatArray, p: FloatArray, limit: FloatArray, dt_s: float) -> FloatArray:
    """ArduPilot's sqrt_controller on the length of each row of `error` (rows: vehicles), keeping the
    direction: p·e near zero, sqrt(2·limit·(e - limit/(2p²))) beyond limit/p², never more than e/dt."""
    length = np.linalg.norm(error, axis=1)
    linear = limit / np.maximum(p, 1e-9) ** 2
    far = np.sqrt(2.0 * limit * np.maximum(length - 0.5 * linear, 0.0))
    rate = np.minimum(np.where(length > linear, far, p * length), length / dt_s)
    out: FloatArray = error * (rate / np.maximum(length, 1e-12))[:, None]
    return out


def _limit_length(v: FloatArray, limit: FloatArray) -> None:
    """Scale each row of v down to at most `limit` (in place)."""
    v *= np.minimum(1.0, limit / np.maximum(np.linalg.norm(v, axis=1), 1e-12))[:, None]


def _limit_turning(acc: FloatArray, heading: FloatArray, limit: FloatArray) -> None:
    """ArduPilot's acceleration limit along a velocity `heading` (in place): where the acceleration is
    mostly across the heading, its length is limited; where mostly along it, the turning part keeps up
    to CORNER_RATIO of the limit and the along part gets what remains (shape_vel_accel_xy)."""
    norm = np.linalg.norm(heading, axis=1)
    unit = heading / np.maximum(norm, 1e-12)[:, None]
    along = np.sum(unit * acc, axis=1)
    cross = acc - unit * along[:, None]
    mostly_across = (norm <= 1e-12) | (along**2 <= np.sum(cross**2, axis=1))
    _limit_length(cross, CORNER_RATIO * limit)
    room = np.sqrt(np.maximum(limit**2 - np.sum(cross**2, axis=1), 0.0))
    turned = cross + unit * np.clip(along, -room, room)[:, None]
    plain = acc.copy()
    _limit_length(plain, limit)
    acc[:] = np.where(mostly_across[:, None], plain, turned)


class Trajectory:
    """Per-vehicle target and desired state of the shaping, for the vehicles it is active on."""

    def __init__(self, n: int) -> None:
        self.active: BoolArray = np.zeros(n, dtype=bool)
        self.target_pos: FloatArray = np.zeros((n, 3))
        self.target_vel: FloatArray = np.zeros((n, 3))
        self.target_acc: FloatArray = np.zeros((n, 3))
        self.position: FloatArray = np.zeros((n, 3))
        self.velocity: FloatArray = np.zeros((n, 3))
        self.acceleration: FloatArray = np.zeros((n, 3))
        self._kind = np.zeros(n, dtype=np.int64)  # which groups the target has (ArduCopter's sub mode)
        self.acc_xy: FloatArray = np.zeros(n)  # 0: the vehicle is not shaped
        self.jerk_xy: FloatArray = np.zeros(n)
        self.acc_z: FloatArray = np.zeros(n)
        self.jerk_z: FloatArray = np.zeros(n)

    def set_limits(self, i: int, tuning: Tuning) -> None:
        self.acc_xy[i], self.jerk_xy[i] = tuning.shape_acc_xy_m_s2, tuning.shape_jerk_xy_m_s3
        self.acc_z[i], self.jerk_z[i] = tuning.shape_acc_z_m_s2, tuning.shape_jerk_z_m_s3

    def aim(self, i: int, pos: FloatArray, vel: FloatArray, acc: FloatArray, *,
            here: FloatArray, velocity: FloatArray, acceleration: FloatArray) -> None:
        """A new target for vehicle i (NaN velocity / acceleration: none). Entering the shaping, or a
        target of another kind (position only vs. with velocity), starts the desired state from the
        vehicle's own, as ArduCopter re-initialises its controller on a GUIDED sub-mode change."""
        if not (self.acc_xy[i] > 0.0 and self.jerk_xy[i] > 0.0):
            self.active[i] = False
            return
        kind = int(np.isfinite(vel).all()) + 2 * int(np.isfinite(acc).all())
        if not self.active[i] or kind != self._kind[i]:
            self.position[i], self.velocity[i], self.acceleration[i] = here, velocity, acceleration
        self.active[i], self._kind[i] = True, kind
        self.target_pos[i] = pos
        self.target_vel[i] = np.nan_to_num(vel)
        self.target_acc[i] = np.nan_to_num(acc)

    def release(self, i: int) -> None:
        self.active[i] = False

    def step(self, dt_s: float, speed_xy: FloatArray, speed_up: FloatArray, speed_down: FloatArray) -> None:
        """Advance the active trajectories by dt_s (speed limits per vehicle, m/s, NED)."""
        on = self.active
        p, v, a = self.position[on], self.velocity[on], self.acceleration[on]
        p += v * dt_s + 0.5 * a * dt_s**2
        v += a * dt_s
        tp, tv, ta = self.target_pos[on], self.target_vel[on], self.target_acc[on]
        tp += tv * dt_s + 0.5 * ta * dt_s**2
        tv += ta * dt_s
        for axes, acc_limit, jerk_limit, up, down in (
            (_XY, self.acc_xy[on], self.jerk_xy[on], speed_xy[on], speed_xy[on]),
            (_Z, self.acc_z[on], self.jerk_z[on], speed_up[on], speed_down[on]),
        ):
            acc_max, jerk = np.maximum(acc_limit, 1e-6), np.maximum(jerk_limit, 1e-6)
            vel_want = sqrt_controller(tp[:, axes] - p[:, axes], 0.5 * jerk / acc_max, 0.5 * acc_max, dt_s)
            if axes == _Z:  # NED: up is negative z
                vel_want[:, 0] = np.clip(vel_want[:, 0], -up, down)
            else:
                _limit_length(vel_want, up)
            vel_want += tv[:, axes]
            acc_want = sqrt_controller(vel_want - v[:, axes], jerk / acc_max, jerk, dt_s)
            _limit_turning(acc_want, vel_want, acc_max)
            acc_want += ta[:, axes]
            change = acc_want - a[:, axes]
            _limit_length(change, jerk * dt_s)
            a[:, axes] += change
        self.position[on], self.velocity[on], self.acceleration[on] = p, v, a
        self.target_pos[on], self.target_vel[on] = tp, tv
