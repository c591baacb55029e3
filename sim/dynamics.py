"""Vectorized point-mass dynamics for N vehicles with PX4-like cascaded setpoint tracking.

State (all in the shared local NED frame, metres / seconds / radians): ``position_ned_m`` (N, 3),
``velocity_ned_m_s`` (N, 3), ``yaw_rad`` (N,). Guidance per vehicle is a position, velocity and
acceleration setpoint per axis (NaN = that axis is not commanded at that level), a yaw or yaw-rate
setpoint, and limits. The cascade mirrors PX4's multicopter position controller: a P loop on position
gives a velocity demand (plus the velocity feed-forward), saturated to the horizontal / up / down speed
limits; a PID loop on velocity (with PX4's anti-windup) gives an acceleration demand (plus the
acceleration feed-forward), saturated to the horizontal / up / down acceleration limits. The vehicle
produces that acceleration through a first-order lag per axis (tilting takes time) and loses a linear
drag on its velocity, which the integrator takes back. An axis with no setpoint brakes to zero velocity.
The gains, lags and drag come from the flavour's tuning (docs/calibration.md: fitted to PX4 SITL).
A vehicle whose tuning has a shaping jerk (ArduCopter's position controller) does not chase an external
setpoint directly: a jerk-limited trajectory (`shaping.py`, within its speed, acceleration and jerk
limits) moves from where it is toward the setpoint, and the cascade tracks that trajectory with its
velocity and acceleration as feed-forward.
Disarmed vehicles fall; the ground is the plane z = 0 (home altitude); vehicles on it do not slide.
Roll and pitch follow from the acceleration (a multicopter tilts to accelerate), computed on demand.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .flavour import GRAVITY_M_S2, Tuning
from .shaping import Trajectory

YAW_GAIN_1_S = 2.8
YAW_RATE_MAX_RAD_S = np.radians(60.0)
GROUND_EPS_M = 0.02
PHYSICS_DT_S = 0.02  # the simulator steps its physics in fixed 20 ms steps (50 Hz)
_FREE_FALL = np.array([0.0, 0.0, GRAVITY_M_S2])

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def wrap_pi(angle: FloatArray) -> FloatArray:
    wrapped: FloatArray = (angle + np.pi) % (2.0 * np.pi) - np.pi
    return wrapped


def _clip_xy(a: FloatArray, limit: FloatArray) -> None:
    """Scale each row's horizontal part down to at most `limit` (in place)."""
    a[:, :2] *= np.minimum(1.0, limit / np.maximum(np.hypot(a[:, 0], a[:, 1]), 1e-9))[:, None]


class PointMassFleet:
    """N point masses stepped together; guidance arrays are written by the autopilots on change."""

    def __init__(self, position_ned_m: FloatArray, yaw_rad: FloatArray) -> None:
        pos = np.array(position_ned_m, dtype=np.float64).reshape(-1, 3)
        n = pos.shape[0]
        self.count = n
        self.position_ned_m: FloatArray = pos
        self.velocity_ned_m_s: FloatArray = np.zeros((n, 3))
        self.acceleration_ned_m_s2: FloatArray = np.zeros((n, 3))
        self.yaw_rad: FloatArray = np.array(yaw_rad, dtype=np.float64).reshape(n)
        self.yaw_rate_rad_s: FloatArray = np.zeros(n)
        self.armed: BoolArray = np.zeros(n, dtype=bool)
        self.on_ground: BoolArray = pos[:, 2] >= -GROUND_EPS_M
        self.battery_fraction: FloatArray = np.ones(n)
        # guidance
        self.pos_sp: FloatArray = np.full((n, 3), np.nan)
        self.vel_sp: FloatArray = np.full((n, 3), np.nan)
        self.acc_sp: FloatArray = np.full((n, 3), np.nan)
        self.yaw_sp: FloatArray = np.full(n, np.nan)
        self.yaw_rate_sp: FloatArray = np.full(n, np.nan)
        self._has_yaw: BoolArray = np.zeros(n, dtype=bool)
        self._yaw_rate0: FloatArray = np.zeros(n)
        self._dirty = True
        # limits and gains (per vehicle, from its parameters)
        self.max_xy_m_s: FloatArray = np.full(n, 5.0)
        self.max_up_m_s: FloatArray = np.full(n, 3.0)
        self.max_down_m_s: FloatArray = np.full(n, 1.5)
        self.max_acc_xy_m_s2: FloatArray = np.full(n, 3.0)
        self.max_tilt_acc_xy_m_s2: FloatArray = np.full(n, 3.0)  # what the tilt limit allows at all
        self.max_acc_up_m_s2: FloatArray = np.full(n, 4.0)
        self.max_acc_down_m_s2: FloatArray = np.full(n, 3.0)
        self.kp: FloatArray = np.tile([0.95, 0.95, 1.0], (n, 1))
        self.kv: FloatArray = np.tile([1.8, 1.8, 4.0], (n, 1))
        self.ki: FloatArray = np.zeros((n, 3))
        self.kd: FloatArray = np.zeros((n, 3))
        self.lag_s: FloatArray = np.zeros((n, 3))
        self.drag_1_s: FloatArray = np.zeros(n)
        self.vel_int: FloatArray = np.zeros((n, 3))  # the velocity loop's integrator (m/s²)
        self.thrust_acc: FloatArray = np.zeros((n, 3))  # the acceleration the attitude produces now
        self.drain_per_s: FloatArray = np.full(n, 0.5 / 60.0)
        self.min_fraction: FloatArray = np.full(n, 0.5)
        self.trajectory = Trajectory(n)

    def set_guidance(
        self,
        i: int,
        pos_sp: FloatArray | None = None,
        vel_sp: FloatArray | None = None,
        acc_sp: FloatArray | None = None,
        *,
        yaw_sp: float = float("nan"),
        yaw_rate_sp: float = float("nan"),
        shaped: bool = False,
    ) -> None:
        """Replace vehicle i's setpoints; None leaves a level uncommanded on every axis. `shaped`: reach
        a full position setpoint along the jerk-limited trajectory of the vehicle's shaping limits."""
        self.pos_sp[i] = np.nan if pos_sp is None else pos_sp
        self.vel_sp[i] = np.nan if vel_sp is None else vel_sp
        self.acc_sp[i] = np.nan if acc_sp is None else acc_sp
        if shaped and np.isfinite(self.pos_sp[i]).all():
            self.trajectory.aim(i, self.pos_sp[i], self.vel_sp[i], self.acc_sp[i],
                                here=self.position_ned_m[i], velocity=self.velocity_ned_m_s[i],
                                acceleration=self.thrust_acc[i])
        else:
            self.trajectory.release(i)
        self.yaw_sp[i] = yaw_sp
        self.yaw_rate_sp[i] = yaw_rate_sp
        self._has_yaw[i] = np.isfinite(yaw_sp)
        self._yaw_rate0[i] = yaw_rate_sp if np.isfinite(yaw_rate_sp) else 0.0
        self._dirty = True

    def set_limits(
        self,
        i: int,
        tuning: Tuning,
        xy_speed_m_s: float,
        up_m_s: float | None = None,
        acc_xy_m_s2: float | None = None,
    ) -> None:
        """Limits for vehicle i: horizontal speed as given, vertical and acceleration from its tuning."""
        self.max_xy_m_s[i] = xy_speed_m_s
        self.max_up_m_s[i] = tuning.z_up_m_s if up_m_s is None else up_m_s
        self.max_down_m_s[i] = tuning.z_down_m_s
        self.max_acc_xy_m_s2[i] = tuning.acc_xy_m_s2 if acc_xy_m_s2 is None else acc_xy_m_s2
        self.max_tilt_acc_xy_m_s2[i] = max(tuning.offboard_acc_xy_m_s2, self.max_acc_xy_m_s2[i])
        self.max_acc_up_m_s2[i] = tuning.acc_up_m_s2
        self.max_acc_down_m_s2[i] = tuning.acc_down_m_s2
        self.kp[i] = (tuning.kp_xy, tuning.kp_xy, tuning.kp_z)
        self.kv[i] = (tuning.kv_xy, tuning.kv_xy, tuning.kv_z)
        self.ki[i] = (tuning.ki_xy, tuning.ki_xy, tuning.ki_z)
        self.kd[i] = (tuning.kd_xy, tuning.kd_xy, tuning.kd_z)
        self.lag_s[i] = (tuning.lag_xy_s, tuning.lag_xy_s, tuning.lag_z_s)
        self.drag_1_s[i] = tuning.drag_1_s
        self.drain_per_s[i] = (1.0 - tuning.battery_min_fraction) / max(tuning.battery_drain_s, 1e-3)
        self.min_fraction[i] = tuning.battery_min_fraction
        self.trajectory.set_limits(i, tuning)

    def _prepare(self) -> None:
        """Cache what only changes with the guidance: masks and NaN-free setpoints."""
        has_p = np.isfinite(self.pos_sp)
        has_v = np.isfinite(self.vel_sp)
        has_a = np.isfinite(self.acc_sp)
        vel_ctl = has_p | has_v
        self._p0 = np.where(has_p, self.pos_sp, 0.0)
        self._p_gain = np.where(has_p, 1.0, 0.0)
        self._v_term = np.where(has_v, self.vel_sp, 0.0)
        self._acc_ff = np.where(has_a, self.acc_sp, 0.0)
        # velocity loop active where a velocity is demanded, or as a brake on axes with no setpoint at all
        self._v_gain = np.where(vel_ctl | ~has_a, 1.0, 0.0)
        self._dirty = False

    def step(self, dt_s: float) -> None:
        """Advance every vehicle by dt_s (semi-implicit Euler)."""
        if self._dirty:
            self._prepare()
        if self.trajectory.active.any():
            self._follow_trajectory(dt_s)
        p, v = self.position_ned_m, self.velocity_ned_m_s
        v_cmd = self.kp * self._p_gain * (self._p0 - p) + self._v_term
        scale = np.minimum(1.0, self.max_xy_m_s / np.maximum(np.hypot(v_cmd[:, 0], v_cmd[:, 1]), 1e-9))
        v_cmd[:, :2] *= scale[:, None]
        np.clip(v_cmd[:, 2], -self.max_up_m_s, self.max_down_m_s, out=v_cmd[:, 2])
        err = v_cmd - v
        a = self._v_gain * (self.kv * err - self.kd * self.acceleration_ned_m_s2) + self._acc_ff
        # the manoeuvre's own limit (PX4's auto modes: MPC_ACC_HOR) where it is below the tilt limit
        _clip_xy(a, np.where(self.max_acc_xy_m_s2 < self.max_tilt_acc_xy_m_s2, self.max_acc_xy_m_s2, np.inf))
        np.clip(a[:, 2], -self.max_acc_up_m_s2, self.max_acc_down_m_s2, out=a[:, 2])
        # the integrator (the drag it takes back) comes on top of the manoeuvre's limit, within the tilt
        demand = a + self._v_gain * self.vel_int
        a = demand.copy()
        _clip_xy(a, self.max_tilt_acc_xy_m_s2)
        self._integrate(err, demand, a, dt_s)
        alpha = 1.0 - np.exp(-dt_s / np.maximum(self.lag_s, 1e-9))
        self.thrust_acc = np.where(self.lag_s > 0.0, self.thrust_acc + alpha * (a - self.thrust_acc), a)
        # disarmed: no thrust, gravity only
        a = np.where(self.armed[:, None], self.thrust_acc - self.drag_1_s[:, None] * v, _FREE_FALL)
        v += a * dt_s
        p += v * dt_s
        grounded = p[:, 2] >= 0.0
        if grounded.any():
            p[grounded, 2] = 0.0
            # on the ground nothing slides; it only leaves the ground by climbing
            resting = grounded & (v[:, 2] >= 0.0)
            v[resting] = 0.0
            a[resting] = 0.0
            self.vel_int[resting] = 0.0
            self.thrust_acc[resting] = 0.0
        else:
            resting = grounded
        self.on_ground = p[:, 2] >= -GROUND_EPS_M
        self.acceleration_ned_m_s2 = a
        self._step_yaw(dt_s, resting)
        drain = self.armed * self.drain_per_s * dt_s
        self.battery_fraction = np.maximum(self.min_fraction, self.battery_fraction - drain)

    def _follow_trajectory(self, dt_s: float) -> None:
        """Shaped vehicles: advance their trajectories and track them (position, velocity feed-forward,
        acceleration feed-forward) instead of the raw setpoint."""
        on = self.trajectory.active
        self.trajectory.step(dt_s, self.max_xy_m_s, self.max_up_m_s, self.max_down_m_s)
        self._p0[on] = self.trajectory.position[on]
        self._v_term[on] = self.trajectory.velocity[on]
        self._acc_ff[on] = self.trajectory.acceleration[on]

    def _integrate(self, err: FloatArray, demand: FloatArray, produced: FloatArray, dt_s: float) -> None:
        """PX4's velocity integrator: horizontally, the error less 2/k_v times the acceleration the limits
        cut off (anti-windup); vertically clamped to ±g; reset while disarmed."""
        err = err.copy()
        cut = demand[:, :2] - produced[:, :2]
        err[:, :2] -= 2.0 / np.maximum(self.kv[:, :2], 1e-9) * cut
        self.vel_int += self._v_gain * self.ki * err * dt_s
        np.clip(self.vel_int[:, 2], -GRAVITY_M_S2, GRAVITY_M_S2, out=self.vel_int[:, 2])
        self.vel_int[~self.armed] = 0.0
        self.thrust_acc[~self.armed] = 0.0

    def _step_yaw(self, dt_s: float, resting: BoolArray) -> None:
        err = wrap_pi(self._yaw_target() - self.yaw_rad)
        rate = np.where(self._has_yaw, YAW_GAIN_1_S * err, self._yaw_rate0)
        np.clip(rate, -YAW_RATE_MAX_RAD_S, YAW_RATE_MAX_RAD_S, out=rate)
        rate[resting & ~self.armed] = 0.0
        self.yaw_rate_rad_s = rate
        self.yaw_rad = wrap_pi(self.yaw_rad + rate * dt_s)

    def _yaw_target(self) -> FloatArray:
        target: FloatArray = np.where(self._has_yaw, self.yaw_sp, self.yaw_rad)
        return target

    def attitude(self, vehicles: npt.NDArray[np.int64]) -> tuple[FloatArray, FloatArray]:
        """Roll and pitch (rad) of some vehicles: a multicopter tilts to produce its acceleration."""
        a = self.thrust_acc[vehicles]
        yaw = self.yaw_rad[vehicles]
        c, s = np.cos(yaw), np.sin(yaw)
        forward = c * a[:, 0] + s * a[:, 1]
        right = -s * a[:, 0] + c * a[:, 1]
        lift = np.maximum(GRAVITY_M_S2 - a[:, 2], 0.1)
        armed = self.armed[vehicles]
        return np.where(armed, np.arctan2(right, lift), 0.0), np.where(armed, -np.arctan2(forward, lift), 0.0)
