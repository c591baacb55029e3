"""Decoding SET_POSITION_TARGET_LOCAL_NED the way PX4 (or ArduPilot) does, into a setpoint or a refusal.

type_mask bits (set = ignore): 0-2 position, 3-5 velocity, 6-8 acceleration, 9 force, 10 yaw, 11 yaw
rate. PX4 accepts frames LOCAL_NED and BODY_NED (velocity/acceleration rotated by the current heading,
position ignored) and rejects the OFFSET frames; ArduPilot also takes LOCAL_OFFSET_NED / BODY_OFFSET_NED
and wants every group either complete (all three axes) or absent. A setpoint that ignores position,
velocity and acceleration alike, or that carries NaN/inf in a field it uses, is refused — and is not
offboard proof-of-life.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .dynamics import FloatArray, PointMassFleet
from .flavour import FRAME_BODY_NED, FRAME_BODY_OFFSET_NED, FRAME_LOCAL_OFFSET_NED, Flavour, Tuning

FORCE_BIT = 1 << 9
YAW_BIT, YAW_RATE_BIT = 1 << 10, 1 << 11


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A decoded setpoint in LOCAL_NED: per-axis NaN where not commanded; yaw / yaw rate NaN if unused."""

    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    acceleration_ned_m_s2: FloatArray
    yaw_rad: float
    yaw_rate_rad_s: float

    @property
    def has_motion(self) -> bool:
        """Velocity or acceleration commanded (ArduPilot times those out after GUID_TIMEOUT)."""
        return bool(np.isfinite(self.velocity_ned_m_s).any() or np.isfinite(self.acceleration_ned_m_s2).any())


def _used(mask: int, first_bit: int) -> np.ndarray:
    return np.array([not mask & (1 << b) for b in range(first_bit, first_bit + 3)])


def decode_setpoint(msg: Any, flavour: Flavour, yaw_now_rad: float, here_ned_m: FloatArray,
                    local_origin_ned_m: FloatArray | None = None) -> Setpoint | str:
    """The setpoint in the fleet frame, or the counter name of the reason it is refused.

    LOCAL_NED positions are relative to the vehicle's own EKF origin, at ``local_origin_ned_m`` in the
    fleet frame; the offset frames are relative to ``here_ned_m`` (fleet frame) already.
    """
    frame, mask = int(msg.coordinate_frame), int(msg.type_mask)
    if frame not in flavour.setpoint_frames:
        return "unsupported_frame"
    use_pos, use_vel, use_acc = _used(mask, 0), _used(mask, 3), _used(mask, 6)
    if use_acc.any() and mask & FORCE_BIT:
        return "invalid_setpoint"  # force setpoints are not supported (PX4 rejects them)
    if flavour.name == "ardupilot" and any(u.any() and not u.all() for u in (use_pos, use_vel, use_acc)):
        return "invalid_setpoint"
    if frame == FRAME_BODY_NED and flavour.name == "px4":
        use_pos[:] = False  # PX4 ignores positions in BODY_NED
    if not (use_pos.any() or use_vel.any() or use_acc.any()):
        return "invalid_setpoint"
    pos = np.array([msg.x, msg.y, msg.z], dtype=np.float64)
    vel = np.array([msg.vx, msg.vy, msg.vz], dtype=np.float64)
    acc = np.array([msg.afx, msg.afy, msg.afz], dtype=np.float64)
    use_yaw, use_rate = not mask & YAW_BIT, not mask & YAW_RATE_BIT
    angles = [msg.yaw] if use_yaw else []
    angles += [msg.yaw_rate] if use_rate else []
    if not (
        np.isfinite(pos[use_pos]).all()
        and np.isfinite(vel[use_vel]).all()
        and np.isfinite(acc[use_acc]).all()
        and all(math.isfinite(a) for a in angles)
    ):
        return "nan_setpoint"
    c, s = math.cos(yaw_now_rad), math.sin(yaw_now_rad)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    if frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED):
        vel, acc = rot @ vel, rot @ acc
    if frame == FRAME_BODY_OFFSET_NED:
        pos = rot @ pos + here_ned_m
    elif frame == FRAME_LOCAL_OFFSET_NED:
        pos = pos + here_ned_m
    elif local_origin_ned_m is not None:
        pos = pos + local_origin_ned_m
    return Setpoint(
        np.where(use_pos, pos, np.nan),
        np.where(use_vel, vel, np.nan),
        np.where(use_acc, acc, np.nan),
        float(msg.yaw) if use_yaw else math.nan,
        float(msg.yaw_rate) if use_rate and not use_yaw else math.nan,
    )


def fly_setpoint(fleet: PointMassFleet, index: int, tuning: Tuning, sp: Setpoint) -> None:
    """Vehicle `index` follows an accepted external setpoint, within the OFFBOARD / GUIDED limits."""
    fleet.set_limits(index, tuning, tuning.offboard_xy_m_s, acc_xy_m_s2=tuning.offboard_acc_xy_m_s2)
    fleet.set_guidance(
        index,
        sp.position_ned_m,
        sp.velocity_ned_m_s,
        sp.acceleration_ned_m_s2,
        yaw_sp=sp.yaw_rad,
        yaw_rate_sp=sp.yaw_rate_rad_s,
        shaped=tuning.shape_jerk_xy_m_s3 > 0.0,
    )
