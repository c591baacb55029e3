"""Value types at the bridge seam: what the ground side knows about a vehicle and what it commands.

Frames are MAVLink LOCAL_NED (x north, y east, z down, metres from the vehicle's EKF origin); the
conversion from the planar core frame lives in `frames.py`. Times are on the *vehicle's* clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def vec3(value: object, name: str) -> FloatArray:
    """A read-only float (3,) copy of `value`; raises ValueError naming `name` otherwise."""
    out = np.array(value, dtype=np.float64, copy=True).reshape(-1)
    if out.shape != (3,):
        raise ValueError(f"{name}: expected 3 components, got shape {out.shape}")
    out.setflags(write=False)
    return out


class FlightMode(Enum):
    """Flavour-neutral flight modes; the flavour strategies map these to PX4 / ArduPilot numbers."""

    UNKNOWN = "unknown"
    MANUAL = "manual"
    POSITION = "position"
    HOLD = "hold"
    TAKEOFF = "takeoff"
    MISSION = "mission"
    RTL = "rtl"
    LAND = "land"
    OFFBOARD = "offboard"  # PX4 OFFBOARD / ArduPilot GUIDED
    OTHER = "other"


class LandedState(Enum):
    UNKNOWN = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass(frozen=True, slots=True)
class VehicleState:
    """The latest telemetry of one vehicle.

    Attributes:
        sysid:              MAVLink system id.
        time_s:             vehicle clock (time_boot_ms / 1000) of the latest LOCAL_POSITION_NED.
        position_ned_m:     (3,) LOCAL_NED position.
        velocity_ned_m_s:   (3,) LOCAL_NED velocity.
        armed:              from HEARTBEAT base_mode.
        mode:               decoded HEARTBEAT custom_mode.
        landed_state:       from EXTENDED_SYS_STATE.
        link_ok:            False once no HEARTBEAT arrived within the link's stale timeout.
        age_s:              ground-clock seconds since the latest position message arrived.
    """

    sysid: int
    time_s: float
    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    armed: bool
    mode: FlightMode
    landed_state: LandedState
    link_ok: bool
    age_s: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_ned_m", vec3(self.position_ned_m, "position_ned_m"))
        object.__setattr__(self, "velocity_ned_m_s", vec3(self.velocity_ned_m_s, "velocity_ned_m_s"))


@dataclass(frozen=True, slots=True)
class Setpoint:
    """One offboard/guided setpoint for one vehicle (SET_POSITION_TARGET_LOCAL_NED semantics).

    Any of position, velocity, acceleration may be None (ignored by the type_mask) but not all three.
    """

    sysid: int
    position_ned_m: FloatArray | None
    velocity_ned_m_s: FloatArray | None = None
    acceleration_ned_m_s2: FloatArray | None = None
    yaw_rad: float | None = None

    def __post_init__(self) -> None:
        fields = ("position_ned_m", "velocity_ned_m_s", "acceleration_ned_m_s2")
        if all(getattr(self, name) is None for name in fields):
            raise ValueError("Setpoint: at least one of position, velocity, acceleration is required")
        for name in fields:
            value = getattr(self, name)
            if value is not None:
                checked = vec3(value, name)
                if not np.all(np.isfinite(checked)):
                    raise ValueError(f"Setpoint.{name}: non-finite component {checked.tolist()}")
                object.__setattr__(self, name, checked)
