"""PX4 flavour: packed custom modes, OFFBOARD, MIS_TAKEOFF_ALT takeoff, bytewise integer params.

HEARTBEAT.custom_mode = (main << 16) | (sub << 24); DO_SET_MODE takes main and sub as SEPARATE params
(a packed word in param2 is truncated by PX4 and silently ignored - docs/mavlink.md §2.2).
NAV_TAKEOFF with all-NaN params climbs to MIS_TAKEOFF_ALT (a finite param7 would be AMSL,
docs/mavlink.md §2.4), so the altitude goes through the parameter. INT32 params travel bytewise inside
the float field.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from mavformation.bridge.flavour import (
    ParamSpec,
    TakeoffPlan,
    base_mode_flags,
    nan7,
    setpoint_type_mask,
    takeoff_altitude_m,
)
from mavformation.state import FlightMode

_PX4_UNRATABLE = frozenset({42})  # MISSION_CURRENT

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO = 1, 2, 3, 4
MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 5, 6, 7
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6

_REQUEST: dict[FlightMode, tuple[int, int]] = {
    FlightMode.MANUAL: (MAIN_MANUAL, 0),
    FlightMode.POSITION: (MAIN_POSCTL, 0),
    FlightMode.HOLD: (MAIN_AUTO, SUB_LOITER),
    FlightMode.TAKEOFF: (MAIN_AUTO, SUB_TAKEOFF),
    FlightMode.MISSION: (MAIN_AUTO, SUB_MISSION),
    FlightMode.RTL: (MAIN_AUTO, SUB_RTL),
    FlightMode.LAND: (MAIN_AUTO, SUB_LAND),
    FlightMode.OFFBOARD: (MAIN_OFFBOARD, 0),
}
_AUTO_SUB: dict[int, FlightMode] = {
    0: FlightMode.MISSION,  # PX4 treats AUTO with sub 0 as MISSION
    SUB_TAKEOFF: FlightMode.TAKEOFF,
    SUB_LOITER: FlightMode.HOLD,
    SUB_MISSION: FlightMode.MISSION,
    SUB_RTL: FlightMode.RTL,
    SUB_LAND: FlightMode.LAND,
}
_MAIN: dict[int, FlightMode] = {
    MAIN_MANUAL: FlightMode.MANUAL,
    MAIN_POSCTL: FlightMode.POSITION,
    MAIN_OFFBOARD: FlightMode.OFFBOARD,
}

MAV_PARAM_TYPE_REAL32 = 9
_NO_RATES: Mapping[int, float] = MappingProxyType({})
# MAV_PARAM_TYPE -> struct code of the integer carried bytewise in the 4 bytes of the float field
_BYTEWISE: dict[int, str] = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}


def pack_custom_mode(main: int, sub: int) -> int:
    """The HEARTBEAT custom_mode word of a PX4 (main, sub) mode."""
    return (main << 16) | (sub << 24)


def unpack_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 HEARTBEAT custom_mode word."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def custom_mode_of(mode: FlightMode) -> int:
    """The HEARTBEAT custom_mode PX4 reports in `mode` (for tests and for peers we emulate)."""
    return pack_custom_mode(*_REQUEST[mode])


def _bytewise_code(param_type: int) -> str | None:
    """The struct code of an integer MAV_PARAM_TYPE (None for REAL32, which travels as itself)."""
    if param_type == MAV_PARAM_TYPE_REAL32:
        return None
    code = _BYTEWISE.get(param_type)
    if code is None:
        raise ValueError(f"PX4 param: unsupported MAV_PARAM_TYPE {param_type}")
    return code


def bytewise_encode(value: float, param_type: int) -> float:
    """PX4/MAVSDK bytewise encoding: the integer's little-endian bytes reinterpreted as a float32."""
    code = _bytewise_code(param_type)
    if code is None:
        return float(value)
    if not float(value).is_integer():
        raise ValueError(f"PX4 param: integer type {param_type} needs a whole value, got {value!r}")
    try:
        raw = struct.pack(code, int(value)).ljust(4, b"\x00")
    except struct.error as exc:
        raise ValueError(f"PX4 param: {value!r} does not fit MAV_PARAM_TYPE {param_type}") from exc
    (wire,) = struct.unpack("<f", raw)
    if struct.pack("<f", wire) != raw:
        # the bit pattern is a signalling NaN, which a Python float cannot carry unchanged
        raise ValueError(f"PX4 param: {value!r} cannot be sent bytewise from Python (NaN bit pattern)")
    return float(wire)


def bytewise_decode(wire_value: float, param_type: int) -> float:
    """Inverse of `bytewise_encode`."""
    code = _bytewise_code(param_type)
    if code is None:
        return float(wire_value)
    raw = struct.pack("<f", wire_value)
    (value,) = struct.unpack_from(code, raw)
    return float(value)


@dataclass(frozen=True, slots=True)
class PX4Flavour:
    """Strategy for PX4 (HEARTBEAT.autopilot = 12) and for PX4-like peers such as our simulator."""

    name: str = "px4"
    mission_seq0_is_home: bool = False  # every PX4 mission item is a real item
    pauses_missions_in_place: bool = False  # DO_PAUSE_CONTINUE is not implemented: HOLD pauses a mission

    @property
    def default_message_rates_hz(self) -> Mapping[int, float]:
        return _NO_RATES  # PX4 streams positions, EXTENDED_SYS_STATE and HOME on every MAVLink link

    @property
    def unratable_messages(self) -> frozenset[int]:
        # MISSION_CURRENT comes from PX4's mission manager, not a stream: 7 of 7 SIH vehicles answered
        # SET_MESSAGE_INTERVAL with FAILED
        return _PX4_UNRATABLE

    def decode_mode(self, base_mode: int, custom_mode: int) -> FlightMode:
        if not base_mode & 1:  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED missing: custom_mode is meaningless
            return FlightMode.UNKNOWN
        main, sub = unpack_custom_mode(custom_mode)
        if main == MAIN_AUTO:
            return _AUTO_SUB.get(sub, FlightMode.OTHER)
        return _MAIN.get(main, FlightMode.OTHER)

    def set_mode_params(self, mode: FlightMode, armed: bool) -> tuple[float, float, float]:
        if mode not in _REQUEST:
            raise ValueError(f"PX4 has no mode to request for {mode.name}")
        main, sub = _REQUEST[mode]
        return (base_mode_flags(armed), float(main), float(sub))

    setpoint_type_mask = staticmethod(setpoint_type_mask)  # the same MAVLink bits on both autopilots

    def takeoff_plan(self, altitude_m: float) -> TakeoffPlan:
        altitude_m = takeoff_altitude_m(altitude_m)
        return TakeoffPlan(
            params=(ParamSpec("MIS_TAKEOFF_ALT", altitude_m, MAV_PARAM_TYPE_REAL32),),
            mode_before_arm=None,
            command_params=nan7(),
            mode_after=FlightMode.HOLD,
        )

    def encode_param(self, value: float, param_type: int) -> float:
        return bytewise_encode(value, param_type)

    def decode_param(self, wire_value: float, param_type: int) -> float:
        return bytewise_decode(wire_value, param_type)
