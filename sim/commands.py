"""COMMAND_LONG / COMMAND_INT: one COMMAND_ACK per command, and what each supported command does.

Handlers are idempotent, so MAVSDK's identical retries are harmless. Unsupported commands are ACKed
UNSUPPORTED and counted; extra replies a command produces (MESSAGE_INTERVAL, a requested message) follow
its ACK on the same link.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .arming import arm, disarm
from .flavour import Behaviour, as_int
from .modes import set_current, set_mode
from .vehicle import VehicleState
from .wire import mavlink

M = mavlink
FORCE_MAGIC = 21196  # param2 of ARM_DISARM that skips the checks (both PX4 and ArduPilot)


def on_command(v: VehicleState, msg: Any, peer: tuple[int, int], link: int, now_s: float) -> None:
    """Run one COMMAND_LONG or COMMAND_INT and ACK it to ``peer`` on ``link``."""
    cmd = int(msg.command)
    p = [msg.param1, msg.param2, msg.param3, msg.param4]
    if msg.get_type() == "COMMAND_INT":
        lat, lon, alt = msg.x / 1e7, msg.y / 1e7, float(msg.z)
        frame = int(msg.frame)
    else:
        lat, lon, alt = float(msg.param5), float(msg.param6), float(msg.param7)
        frame = int(M.MAV_FRAME_GLOBAL)
    after: list[Any] = []
    result = run_command(
        v, cmd, p, lat=lat, lon=lon, alt=alt, frame=frame, link=link, now_s=now_s, after=after
    )
    v.send(M.MAVLink_command_ack_message(cmd, result, 0, 0, peer[0], peer[1]), link)
    for extra in after:
        v.send(extra, link)


def run_command(
    v: VehicleState,
    cmd: int,
    p: list[float],
    *,
    lat: float,
    lon: float,
    alt: float,
    frame: int,
    link: int,
    now_s: float,
    after: list[Any],
) -> int:
    """The MAV_RESULT of command ``cmd``; messages to send after its ACK are appended to ``after``."""
    ok = int(M.MAV_RESULT_ACCEPTED)
    refused = int(v.flavour.refused)
    if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
        force = as_int(p[1]) == FORCE_MAGIC
        return arm(v, now_s, force) if p[0] > 0.5 else disarm(v, force)
    if cmd == M.MAV_CMD_NAV_TAKEOFF:
        return takeoff(v, alt)
    if cmd == M.MAV_CMD_NAV_LAND:
        return ok if set_mode(v, v.role("land"), now_s) else v.refuse("Land denied")
    if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return ok if set_mode(v, v.role("rtl"), now_s) else v.refuse("Return denied")
    if cmd == M.MAV_CMD_DO_SET_MODE:
        if v.flavour.name == "px4" and as_int(p[1]) & 0xFF == 0:
            return ok  # real PX4 quirk: no main mode matches, ACCEPTED and nothing happens
        mode = v.flavour.from_set_mode(p[1], p[2])
        if mode is None:
            return v.refuse(f"Unknown mode {p[1]:g}/{p[2]:g}")
        return ok if set_mode(v, mode, now_s) else refused
    if cmd == M.MAV_CMD_DO_REPOSITION:
        return reposition(v, p, lat=lat, lon=lon, alt=alt, frame=frame)
    if cmd == M.MAV_CMD_MISSION_START:
        if v.mission_items() and 0 < p[0] < len(v.missions.mission):
            v.missions.current_seq = as_int(p[0])
        return ok if set_mode(v, v.role("mission"), now_s) else refused
    if cmd == M.MAV_CMD_DO_SET_MISSION_CURRENT:
        return ok if set_current(v, as_int(p[0]), now_s) else int(M.MAV_RESULT_DENIED)
    if cmd == M.MAV_CMD_DO_PAUSE_CONTINUE and v.flavour.pause_continue:
        return pause_continue(v, p[0])
    if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
        if p[1] > 0:
            v.fleet.max_xy_m_s[v.index] = min(p[1], v.tuning.xy_vel_max_m_s)
        return ok
    if cmd == M.MAV_CMD_NAV_LOITER_UNLIM:
        return ok if set_mode(v, v.role("hold"), now_s) else refused
    if cmd == M.MAV_CMD_DO_FLIGHTTERMINATION:
        if p[0] > 0.5:
            disarm(v, True)
        return ok
    if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
        accepted = v.telemetry.set_interval(v.index, link, as_int(p[0]), p[1])
        return ok if accepted else int(M.MAV_RESULT_DENIED)
    if cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
        interval = v.telemetry.interval_us(v.index, link, as_int(p[0]))
        if interval is None:
            return int(M.MAV_RESULT_DENIED)
        after.append(M.MAVLink_message_interval_message(as_int(p[0]), round(interval)))
        return ok
    if cmd in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
        msgid = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION if cmd != M.MAV_CMD_REQUEST_MESSAGE else as_int(p[0])
        built = v.telemetry.build(v.index, msgid)
        if built is None:
            return int(M.MAV_RESULT_DENIED)
        after.append(built)
        return ok
    v.counters["unsupported_command"] += 1
    return int(M.MAV_RESULT_UNSUPPORTED)


def takeoff(v: VehicleState, alt: float) -> int:
    """NAV_TAKEOFF with param7 = ``alt``: the flavour decides what it means and what an unusable value
    does (PX4 raises it to its minimum and says so, ArduPilot refuses a takeoff downwards)."""
    if not v.armed:
        return v.refuse("Takeoff denied: disarmed")
    allowed = v.flavour.takeoff_modes
    if allowed is not None and v.mode.name not in allowed:
        return v.refuse(f"Takeoff denied in {v.mode.name}")
    if v.guidance.activity == "takeoff":
        return int(M.MAV_RESULT_ACCEPTED)  # a retry of the running takeoff
    current_alt_m = v.origin.alt_m - float(v.fleet.position_ned_m[v.index, 2])
    target = v.flavour.takeoff_target(alt, current_alt_m=current_alt_m, home_alt_m=v.home_alt_m,
                                      tuning=v.tuning)
    if target.altitude_amsl_m is None:
        return v.refuse(target.note or "Takeoff denied")
    if target.note is not None:
        v.statustext(target.severity, target.note)
    mode = v.flavour.role("takeoff")
    if mode is not None:
        v.mode = mode
    v.guidance.takeoff(target.altitude_amsl_m)
    return int(M.MAV_RESULT_ACCEPTED)


def pause_continue(v: VehicleState, param1: float) -> int:
    """DO_PAUSE_CONTINUE (ArduCopter): param1 0 pauses the running mission where it brakes to a stop,
    1 continues it; FAILED when no mission is being flown (ArduPilot answers so outside AUTO)."""
    if not (v.armed and v.behaviour is Behaviour.MISSION):
        return int(M.MAV_RESULT_FAILED)
    pause = as_int(param1) == 0
    if not (v.guidance.pause_mission() if pause else v.guidance.continue_mission()):
        return int(M.MAV_RESULT_FAILED)
    v.mission_state = int(M.MISSION_STATE_PAUSED if pause else M.MISSION_STATE_ACTIVE)
    v.send_mission_current()
    return int(M.MAV_RESULT_ACCEPTED)


def reposition(v: VehicleState, p: list[float], *, lat: float, lon: float, alt: float, frame: int) -> int:
    """DO_REPOSITION: fly to a global point (NaN keeps that coordinate), in HOLD (PX4) or GUIDED."""
    if not (v.armed and v.in_air()):
        return v.refuse("Reposition denied: not flying")
    target = v.fleet.position_ned_m[v.index].copy()
    if math.isfinite(lat) and math.isfinite(lon):
        north, east = v.origin.to_local(np.array(lat), np.array(lon))
        target[0], target[1] = float(north), float(east)
    if math.isfinite(alt):
        relative = frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        target[2] = v.home_ned_m[2] - alt if relative else v.guidance.alt_to_z(alt)
    role = "external" if v.flavour.name == "ardupilot" else "hold"
    v.mode = v.role(role)
    v.guidance.hold(target, math.radians(p[3]) if math.isfinite(p[3]) else None)
    if role == "external":
        v.guidance.activity = "external"
    if p[0] > 0:
        v.fleet.max_xy_m_s[v.index] = min(p[0], v.tuning.xy_vel_max_m_s)
    return int(M.MAV_RESULT_ACCEPTED)
