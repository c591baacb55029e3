"""ArduPilot (Copter) flavour: plain mode numbers, GUIDED as offboard, relative takeoff, C-cast params.

HEARTBEAT.custom_mode is the Copter mode number itself; DO_SET_MODE takes it in param2. Setpoints only
steer in GUIDED, and there is no "stream before entering" rule. Takeoff is GUIDED + arm + NAV_TAKEOFF
with param7 = altitude above home (docs/mavlink.md §2.4). Integer params are C-cast into the float field.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from mavformation.bridge.flavour import TakeoffPlan, base_mode_flags, setpoint_type_mask, takeoff_altitude_m
from mavformation.state import FlightMode

# Copter mode numbers (HEARTBEAT.custom_mode)
STABILIZE, AUTO, GUIDED, LOITER, RTL, LAND = 0, 3, 4, 5, 6, 9
POSHOLD, BRAKE, SMART_RTL, AUTO_RTL = 16, 17, 21, 27

_REQUEST: dict[FlightMode, int] = {
    FlightMode.MANUAL: STABILIZE,
    FlightMode.POSITION: POSHOLD,
    FlightMode.HOLD: LOITER,
    FlightMode.MISSION: AUTO,
    FlightMode.RTL: RTL,
    FlightMode.LAND: LAND,
    FlightMode.OFFBOARD: GUIDED,
}
_DECODE: dict[int, FlightMode] = {
    STABILIZE: FlightMode.MANUAL,
    POSHOLD: FlightMode.POSITION,
    LOITER: FlightMode.HOLD,
    BRAKE: FlightMode.HOLD,
    AUTO: FlightMode.MISSION,
    RTL: FlightMode.RTL,
    SMART_RTL: FlightMode.RTL,
    AUTO_RTL: FlightMode.RTL,
    LAND: FlightMode.LAND,
    GUIDED: FlightMode.OFFBOARD,
}

MAV_PARAM_TYPE_REAL32 = 9
# LOCAL_POSITION_NED, GLOBAL_POSITION_INT, EXTENDED_SYS_STATE
_CONNECT_RATES_HZ: Mapping[int, float] = MappingProxyType({32: 10.0, 33: 5.0, 245: 2.0})
MAV_PARAM_TYPE_REAL64 = 10
# integer MAV_PARAM_TYPEs and their (min, max)
_INT_RANGE: dict[int, tuple[int, int]] = {
    1: (0, 2**8 - 1), 2: (-(2**7), 2**7 - 1), 3: (0, 2**16 - 1), 4: (-(2**15), 2**15 - 1),
    5: (0, 2**32 - 1), 6: (-(2**31), 2**31 - 1),
}


@dataclass(frozen=True, slots=True)
class ArduPilotFlavour:
    """Strategy for ArduCopter (HEARTBEAT.autopilot = 3)."""

    name: str = "ardupilot"
    # ArduPilot keeps home as mission item 0: an upload's item 0 is a placeholder it overwrites, a
    # download starts with home (fence and rally plans have no such item)
    mission_seq0_is_home: bool = True
    pauses_missions_in_place: bool = True  # DO_PAUSE_CONTINUE in AUTO (Copter 4.2 on)

    @property
    def unratable_messages(self) -> frozenset[int]:
        return frozenset()

    @property
    def default_message_rates_hz(self) -> Mapping[int, float]:
        # a direct SERIAL0 link (no MAVProxy requesting data streams) has its SRx stream rates at 0
        return _CONNECT_RATES_HZ

    def decode_mode(self, base_mode: int, custom_mode: int) -> FlightMode:
        if not base_mode & 1:
            return FlightMode.UNKNOWN
        return _DECODE.get(custom_mode, FlightMode.OTHER)

    def set_mode_params(self, mode: FlightMode, armed: bool) -> tuple[float, float, float]:
        if mode not in _REQUEST:
            raise ValueError(f"ArduPilot has no mode to request for {mode.name}")
        return (base_mode_flags(armed), float(_REQUEST[mode]), 0.0)

    setpoint_type_mask = staticmethod(setpoint_type_mask)  # the same MAVLink bits on both autopilots

    def takeoff_plan(self, altitude_m: float) -> TakeoffPlan:
        altitude_m = takeoff_altitude_m(altitude_m)
        return TakeoffPlan(
            params=(),
            mode_before_arm=FlightMode.OFFBOARD,  # GUIDED: Copter only takes off by command in GUIDED
            command_params=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, altitude_m),
            mode_after=FlightMode.OFFBOARD,
        )

    def encode_param(self, value: float, param_type: int) -> float:
        if param_type in (MAV_PARAM_TYPE_REAL32, MAV_PARAM_TYPE_REAL64):
            return float(value)
        bounds = _INT_RANGE.get(param_type)
        if bounds is None:
            raise ValueError(f"ArduPilot param: unsupported MAV_PARAM_TYPE {param_type}")
        if not float(value).is_integer() or not bounds[0] <= value <= bounds[1]:
            raise ValueError(f"ArduPilot param: {value!r} is not a valid MAV_PARAM_TYPE {param_type} value")
        return float(int(value))

    def decode_param(self, wire_value: float, param_type: int) -> float:
        if param_type in (MAV_PARAM_TYPE_REAL32, MAV_PARAM_TYPE_REAL64):
            return float(wire_value)
        return float(round(wire_value))
