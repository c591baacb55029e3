"""MAVLink vocabulary for readers outside the bridge (preflight): what a HEARTBEAT, AUTOPILOT_VERSION or
SYS_STATUS says, as plain values, so only the bridge speaks pymavlink's enums."""

from __future__ import annotations

import math
from collections.abc import Mapping

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavformation.bridge.codec import Message

M = mavlink
MULTIROTORS = frozenset({M.MAV_TYPE_QUADROTOR, M.MAV_TYPE_HEXAROTOR, M.MAV_TYPE_OCTOROTOR,
                         M.MAV_TYPE_TRICOPTER, M.MAV_TYPE_COAXIAL, M.MAV_TYPE_DODECAROTOR})
AUTOPILOTS = {M.MAV_AUTOPILOT_PX4: "px4", M.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot"}
_FLIGHT_CAPABILITIES = {
    "MAVLINK2": M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
    "SET_POSITION_TARGET_LOCAL_NED": M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
}
_RELEASE = {255: "", 192: " rc", 128: " beta", 64: " alpha", 0: " dev"}  # FIRMWARE_VERSION_TYPE


def vehicle_type(heartbeat: Message) -> tuple[str, bool]:
    """("quadrotor", True): the MAV_TYPE name and whether it is a multirotor."""
    entry = M.enums["MAV_TYPE"].get(heartbeat.type)
    name = entry.name.removeprefix("MAV_TYPE_").lower() if entry is not None else str(heartbeat.type)
    return name, heartbeat.type in MULTIROTORS


def autopilot_name(heartbeat: Message) -> str | None:
    """"px4", "ardupilot", or None for any other autopilot."""
    return AUTOPILOTS.get(heartbeat.autopilot)


def firmware_version(version: Message) -> str:
    """AUTOPILOT_VERSION.flight_sw_version as "1.15.0" (with " rc", " beta" ... for non-releases)."""
    sw = int(version.flight_sw_version)
    kind = _RELEASE.get(sw & 0xFF, f" type {sw & 0xFF}")
    return f"{sw >> 24 & 0xFF}.{sw >> 16 & 0xFF}.{sw >> 8 & 0xFF}{kind}"


def missing_flight_capabilities(version: Message) -> list[str]:
    """The capabilities fly needs (MAVLink 2, local position setpoints) that AUTOPILOT_VERSION lacks."""
    caps = int(version.capabilities)
    return [name for name, bit in _FLIGHT_CAPABILITIES.items() if not caps & bit]


def _all_set(status: Message, bits: int) -> bool:
    return all(int(getattr(status, f"onboard_control_sensors_{k}")) & bits == bits
               for k in ("present", "enabled", "health"))


def _healthy(status: Message, bits: int) -> bool:
    return int(status.onboard_control_sensors_health) & bits == bits


def estimator_healthy(status: Message) -> bool:
    """SYS_STATUS: GPS present, enabled and healthy; the attitude estimate (AHRS) healthy.

    AHRS is judged by its health bit alone: PX4 sets it from its health report, whose "present" flag for
    the attitude estimate is not raised on every airframe (SIH reports it healthy, not present).
    """
    return _all_set(status, M.MAV_SYS_STATUS_SENSOR_GPS) and _healthy(status, M.MAV_SYS_STATUS_AHRS)


def prearm_passed(status: Message) -> bool:
    """SYS_STATUS: the autopilot's own pre-arm checks pass (the health bit: PX4 sets no other)."""
    return _healthy(status, M.MAV_SYS_STATUS_PREARM_CHECK)


def accuracy_messages(flavour: str) -> tuple[str, ...]:
    """The messages `position_accuracy` reads: PX4 states its estimator's accuracy, ArduPilot has no such
    message (only its GPS's h_acc)."""
    return ("ESTIMATOR_STATUS", "GPS_RAW_INT") if flavour == "px4" else ("GPS_RAW_INT",)


def position_accuracy(messages: Mapping[str, Message]) -> tuple[float, str] | None:
    """(horizontal position accuracy m, its source) a vehicle states: PX4's estimator figure
    (ESTIMATOR_STATUS.pos_horiz_accuracy), else its GPS's (GPS_RAW_INT.h_acc); None if neither says."""
    estimator, gps = messages.get("ESTIMATOR_STATUS"), messages.get("GPS_RAW_INT")
    if estimator is not None and math.isfinite(acc := float(estimator.pos_horiz_accuracy)) and acc > 0.0:
        return acc, "ESTIMATOR_STATUS"
    if gps is not None and int(getattr(gps, "h_acc", 0)) > 0:
        return int(gps.h_acc) / 1000.0, "GPS_RAW_INT h_acc"
    return None
