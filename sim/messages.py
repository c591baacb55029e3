"""The per-vehicle MAVLink messages the sim sends: what a PX4 SITL reports about itself, from sim state.

The high-rate streams (positions, attitude) are framed in batches by ``telemetry``; everything else —
HEARTBEAT with the flavour's mode packing, SYS_STATUS with the pre-arm bit MAVSDK's ``is_armable`` reads,
GPS, battery, home, landed state, AUTOPILOT_VERSION with the capabilities MAVSDK requires (MISSION_INT) —
is built here as a pymavlink message, one vehicle at a time, on sim time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from .dynamics import PointMassFleet
from .geo import GeoOrigin
from .vehicle import VehicleState
from .wire import mavlink

M = mavlink

SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
)
PREARM = M.MAV_SYS_STATUS_PREARM_CHECK
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
)


class VehicleSource(Protocol):
    """What the builders read: fleet state, the shared origin, the autopilots, the epoch of sim time 0."""

    fleet: PointMassFleet
    origin: GeoOrigin
    autopilots: Sequence[VehicleState]
    unix_epoch_s: float


def autopilot_version(ap: VehicleState) -> Any:
    """AUTOPILOT_VERSION: the capabilities MAVSDK checks (MISSION_INT above all) and a per-vehicle uid."""
    caps = CAPABILITIES | ap.flavour.capabilities_extra
    return M.MAVLink_autopilot_version_message(
        caps,
        0x010F00FF,
        0x010F00FF,
        0,
        0,
        b"\0" * 8,
        b"\0" * 8,
        b"\0" * 8,
        0x26AC,
        0x11,
        0x5349_4D00 + ap.sysid,
        b"\0" * 18,
    )


def stream_message(source: VehicleSource, vehicle: int, name: str, now_s: float) -> Any:
    """The message of stream ``name`` describing ``vehicle`` at sim time ``now_s``."""
    ap = source.autopilots[vehicle]
    f = source.fleet
    p, v = f.position_ned_m[vehicle], f.velocity_ned_m_s[vehicle]
    boot_ms = int(now_s * 1000.0) & 0xFFFFFFFF
    if name == "HEARTBEAT":
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | ap.mode.base_flags
        if ap.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        status = M.MAV_STATE_ACTIVE if ap.armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, ap.flavour.autopilot, base, ap.mode.custom_mode, status, 3
        )
    if name == "SYS_STATUS":
        volts, frac = _battery(f, vehicle)
        # GEOFENCE healthy though absent: MAVProxy reads a missing health bit as "fence breach"
        health = SENSORS | M.MAV_SYS_STATUS_GEOFENCE | (PREARM if frac > 0.07 else 0)
        reported = SENSORS | (PREARM if ap.flavour.prearm_in_present else 0)
        return M.MAVLink_sys_status_message(
            reported,
            reported,
            health,
            200,
            round(volts * 1000),
            1000 if ap.armed else 50,
            round(frac * 100),
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        )
    if name == "SYSTEM_TIME":
        return M.MAVLink_system_time_message(int((source.unix_epoch_s + now_s) * 1e6), boot_ms)
    # one-shot forms of the batched streams (telemetry frames those per step), e.g. for REQUEST_MESSAGE
    if name == "LOCAL_POSITION_NED":
        return M.MAVLink_local_position_ned_message(boot_ms, *map(float, p - ap.local_origin_ned_m),
                                                    *map(float, v))
    if name == "ATTITUDE":
        roll, pitch = f.attitude(np.array([vehicle]))
        return M.MAVLink_attitude_message(
            boot_ms, float(roll[0]), float(pitch[0]), f.yaw_rad[vehicle], 0.0, 0.0, f.yaw_rate_rad_s[vehicle]
        )
    if name == "GLOBAL_POSITION_INT":
        lat, lon = source.origin.to_global(p[:1], p[1:2])
        return M.MAVLink_global_position_int_message(
            boot_ms,
            round(lat[0] * 1e7),
            round(lon[0] * 1e7),
            round((source.origin.alt_m - p[2]) * 1000),
            round((ap.home_ned_m[2] - p[2]) * 1000),
            round(v[0] * 100),
            round(v[1] * 100),
            round(v[2] * 100),
            round(math.degrees(f.yaw_rad[vehicle]) % 360.0 * 100) % 36000,
        )
    if name == "GPS_RAW_INT":
        lat, lon = source.origin.to_global(p[:1], p[1:2])
        speed = math.hypot(v[0], v[1])
        cog = round(math.degrees(math.atan2(v[1], v[0])) % 360.0 * 100) % 36000 if speed > 0.2 else 65535
        return M.MAVLink_gps_raw_int_message(
            int(now_s * 1e6),
            3,
            round(lat[0] * 1e7),
            round(lon[0] * 1e7),
            round((source.origin.alt_m - p[2]) * 1000),
            90,
            130,
            round(speed * 100),
            cog,
            12,
            0,
            round(ap.tuning.position_accuracy_m * 1000),
            800,
            150,
            0,
            0,
        )
    if name == "ATTITUDE_QUATERNION":
        roll, pitch = f.attitude(np.array([vehicle]))
        q = _quaternion(float(roll[0]), float(pitch[0]), float(f.yaw_rad[vehicle]))
        return M.MAVLink_attitude_quaternion_message(
            boot_ms, *q, 0.0, 0.0, f.yaw_rate_rad_s[vehicle], [0.0, 0.0, 0.0, 0.0]
        )
    if name == "MISSION_CURRENT":
        return ap.mission_current_message()
    if name == "VFR_HUD":
        heading = round(math.degrees(f.yaw_rad[vehicle]) % 360.0) % 360
        return M.MAVLink_vfr_hud_message(
            math.hypot(v[0], v[1]),
            math.hypot(v[0], v[1]),
            heading,
            50 if ap.armed else 0,
            source.origin.alt_m - p[2],
            -v[2],
        )
    if name == "BATTERY_STATUS":
        volts, frac = _battery(f, vehicle)
        cell_mv = round(volts * 1000 / 4)
        return M.MAVLink_battery_status_message(
            0,
            M.MAV_BATTERY_FUNCTION_ALL,
            M.MAV_BATTERY_TYPE_LIPO,
            32767,
            [cell_mv] * 4 + [65535] * 6,
            1000 if ap.armed else 50,
            -1,
            -1,
            round(frac * 100),
            0,
            M.MAV_BATTERY_CHARGE_STATE_OK,
            [0] * 4,
            0,
            0,
        )
    if name == "HOME_POSITION":
        h = ap.home_ned_m - ap.local_origin_ned_m
        return M.MAVLink_home_position_message(
            round(ap.home_lat_deg * 1e7),
            round(ap.home_lon_deg * 1e7),
            round(ap.home_alt_m * 1000),
            float(h[0]),
            float(h[1]),
            float(h[2]),
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(now_s * 1e6),
        )
    if name == "EXTENDED_SYS_STATE":
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, ap.landed_state())
    raise KeyError(name)


def _battery(fleet: PointMassFleet, vehicle: int) -> tuple[float, float]:
    """Pack voltage (4 cells, 3.5-4.2 V each) and remaining fraction."""
    frac = float(fleet.battery_fraction[vehicle])
    return 4 * (3.5 + 0.7 * frac), frac


def _quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
