"""The autopilot-flavour seam: what differs between PX4 and ArduPilot on the wire, behind one protocol.

A `Flavour` turns flavour-neutral intentions (a `FlightMode`, a takeoff altitude, a parameter value)
into the exact numbers one autopilot family expects, and decodes its HEARTBEAT modes back. The links
never branch on the autopilot; they ask their flavour. `px4.py` and `ardupilot.py` hold the two
strategies (skybrush's `ext/mavlink/autopilots/` shape) and import this module, never the other way;
`flavour_registry.select_flavour` picks one from HEARTBEAT.autopilot or from the user's override.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

from mavformation.state import FlightMode

MAV_AUTOPILOT_GENERIC = 0
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128

# SET_POSITION_TARGET_*.type_mask bits; a set bit means "ignore this field"
_IGNORE_POSITION = 0b111
_IGNORE_VELOCITY = 0b111 << 3
_IGNORE_ACCELERATION = 0b111 << 6
_IGNORE_YAW = 1 << 10
_IGNORE_YAW_RATE = 1 << 11


def setpoint_type_mask(has_position: bool, has_velocity: bool, has_acceleration: bool, has_yaw: bool) -> int:
    """type_mask for a local NED setpoint: the given groups used, yaw rate always ignored.

    pos+vel+acc without yaw = 0x0C00 (3072); with yaw = 0x0800 (MAVSDK's value); position only without
    yaw = 0x0DF8. A mask ignoring all of position, velocity and acceleration is not a valid PX4
    proof-of-life, so it is refused here.
    """
    if not (has_position or has_velocity or has_acceleration):
        raise ValueError("setpoint type_mask: at least one of position, velocity, acceleration must be used")
    mask = _IGNORE_YAW_RATE
    if not has_position:
        mask |= _IGNORE_POSITION
    if not has_velocity:
        mask |= _IGNORE_VELOCITY
    if not has_acceleration:
        mask |= _IGNORE_ACCELERATION
    if not has_yaw:
        mask |= _IGNORE_YAW
    return mask


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """A parameter write the flavour needs: name, value and MAV_PARAM_TYPE."""

    name: str
    value: float
    param_type: int


@dataclass(frozen=True, slots=True)
class TakeoffPlan:
    """How one flavour takes off to `altitude_m` above home.

    Steps, in order: write `params`; switch to `mode_before_arm` if not None; arm; send
    MAV_CMD_NAV_TAKEOFF with `command_params` (7 floats). The vehicle then climbs and ends in
    `mode_after` (PX4: Hold after AUTO_TAKEOFF; ArduPilot: still GUIDED).
    """

    params: tuple[ParamSpec, ...]
    mode_before_arm: FlightMode | None
    command_params: tuple[float, float, float, float, float, float, float]
    mode_after: FlightMode


class Flavour(Protocol):
    """The per-autopilot strategy used by a vehicle link."""

    @property
    def name(self) -> str: ...

    @property
    def mission_seq0_is_home(self) -> bool:
        """Whether the MISSION plan's item 0 is the vehicle's home rather than a flown item."""
        ...

    @property
    def pauses_missions_in_place(self) -> bool:
        """Whether MAV_CMD_DO_PAUSE_CONTINUE pauses and continues a mission without leaving the mission
        mode (ArduCopter); otherwise a mission is paused by switching to HOLD and continued by switching
        back to MISSION, which flies on toward the current item (PX4, which does not implement it)."""
        ...

    @property
    def default_message_rates_hz(self) -> Mapping[int, float]:
        """Streams to request at connect (message id -> Hz) because this autopilot does not send them
        unasked on a fresh link; the user's `message_rates_hz` override these."""
        ...

    @property
    def unratable_messages(self) -> frozenset[int]:
        """Message ids whose rate this autopilot does not let SET_MESSAGE_INTERVAL set (it sends them at
        its own pace): not asked, so a refusal per vehicle and flight is not logged as a problem."""
        ...

    def decode_mode(self, base_mode: int, custom_mode: int) -> FlightMode:
        """The flavour-neutral mode of a HEARTBEAT."""
        ...

    def set_mode_params(self, mode: FlightMode, armed: bool) -> tuple[float, float, float]:
        """MAV_CMD_DO_SET_MODE params 1..3 that request `mode`; ValueError if the flavour has no such mode."""
        ...

    def setpoint_type_mask(
        self, has_position: bool, has_velocity: bool, has_acceleration: bool, has_yaw: bool
    ) -> int: ...

    def takeoff_plan(self, altitude_m: float) -> TakeoffPlan: ...

    def encode_param(self, value: float, param_type: int) -> float:
        """The float that goes into PARAM_SET/PARAM_VALUE.param_value for `value` of `param_type`."""
        ...

    def decode_param(self, wire_value: float, param_type: int) -> float:
        """The parameter value carried by PARAM_VALUE.param_value (ints come back as whole floats)."""
        ...


def base_mode_flags(armed: bool) -> float:
    """DO_SET_MODE param1: custom mode enabled, plus the armed flag mirroring the vehicle's state."""
    return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0))


def takeoff_altitude_m(altitude_m: float) -> float:
    """`altitude_m` checked for a takeoff plan (finite, > 0), as a float; ValueError naming it otherwise."""
    if not (math.isfinite(altitude_m) and altitude_m > 0):
        raise ValueError(f"takeoff altitude must be > 0 m, got {altitude_m!r}")
    return float(altitude_m)


def nan7() -> tuple[float, float, float, float, float, float, float]:
    n = math.nan
    return (n, n, n, n, n, n, n)
