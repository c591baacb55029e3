"""Mode switching: the entry rules a mode change must pass, what each behaviour does on entry, the
offboard setpoint path, and mission progress (current item, mission state).

``set_mode`` is what a GCS request goes through (and may refuse); ``switch_to`` is what the autopilot
itself does (failsafes, takeoff completion) and never refuses.
"""

from __future__ import annotations

from typing import Any

from .flavour import Behaviour, ModeDef
from .offboard import decode_setpoint, fly_setpoint
from .vehicle import VehicleState
from .wire import mavlink

M = mavlink


def set_mode(v: VehicleState, mode: ModeDef, now_s: float) -> bool:
    """A requested mode change; False (with a STATUSTEXT, counted) when the mode's entry rule refuses."""
    if mode == v.mode:
        return True
    external = mode.behaviour is Behaviour.EXTERNAL
    if external and v.flavour.entry_needs_setpoints and not v.offboard_alive(now_s):
        v.statustext(M.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not possible")
        v.counters["refused_mode"] += 1
        return False
    if mode.behaviour is Behaviour.MISSION and not v.mission_items():
        v.statustext(M.MAV_SEVERITY_CRITICAL, "Mission mode denied: no mission")
        v.counters["refused_mode"] += 1
        return False
    if v.behaviour is Behaviour.MISSION and v.mission_state == M.MISSION_STATE_ACTIVE:
        v.mission_state = int(M.MISSION_STATE_PAUSED)
    switch_to(v, mode, now_s)
    return True


def switch_to(v: VehicleState, mode: ModeDef, now_s: float) -> None:
    """Enter ``mode`` unconditionally (the autopilot's own decision, e.g. a failsafe)."""
    v.mode = mode
    enter_behaviour(v, now_s)


def enter_behaviour(v: VehicleState, now_s: float) -> None:
    """Start what the current mode does: the guidance activity of its behaviour (idle when disarmed)."""
    behaviour = v.behaviour
    g = v.guidance
    if not v.armed:
        g.idle()
        return
    if behaviour is Behaviour.TAKEOFF:
        if v.in_air():
            on_takeoff_done(v)
        else:
            g.takeoff(v.home_alt_m + v.tuning.takeoff_alt_m)
    elif behaviour is Behaviour.MISSION:
        items = v.mission_items()
        offset = 1 if v.flavour.mission_item0_is_home else 0
        if v.mission_state == M.MISSION_STATE_COMPLETE:
            v.missions.current_seq = offset
        start = max(v.missions.current_seq - offset, 0)
        v.mission_state = int(M.MISSION_STATE_ACTIVE)
        g.mission(items, min(start, len(items) - 1))
        v.send_mission_current()
    elif behaviour is Behaviour.RTL:
        g.rtl() if v.in_air() else g.land()
    elif behaviour is Behaviour.LAND:
        g.land()
    elif behaviour is Behaviour.EXTERNAL:
        g.external()
        if v.setpoint is not None and v.offboard_alive(now_s):
            apply_setpoint(v)
    else:
        g.hold()


def on_takeoff_done(v: VehicleState) -> None:
    """Takeoff altitude reached: the flavour's after-takeoff mode (PX4 HOLD), or stay in GUIDED."""
    v.taken_off = True
    after = v.flavour.role("after_takeoff")
    if after is not None:
        v.mode = after
        v.guidance.hold_at_takeoff_altitude()
    else:
        v.guidance.external()
        v.guidance.hold_at_takeoff_altitude()
        v.guidance.activity = "external"


# -- offboard setpoints ------------------------------------------------------------------------------
def on_setpoint(v: VehicleState, msg: Any, now_s: float) -> None:
    """SET_POSITION_TARGET_LOCAL_NED: proof of life always, and the new target when it may act."""
    decoded = decode_setpoint(
        msg, v.flavour, float(v.fleet.yaw_rad[v.index]), v.fleet.position_ned_m[v.index], v.local_origin_ned_m
    )
    if isinstance(decoded, str):
        v.counters[decoded] += 1
        if decoded == "unsupported_frame" and v.counters[decoded] == 1:
            v.statustext(M.MAV_SEVERITY_WARNING, f"offboard: frame {msg.coordinate_frame} unsupported")
        return
    v.setpoint = decoded
    v.setpoint_s = now_s
    if decoded.has_motion:
        v.motion_s = now_s
    if (
        v.behaviour is Behaviour.EXTERNAL
        and v.armed
        and v.guidance.activity == "external"
        and (v.flavour.entry_needs_setpoints or v.taken_off or v.in_air())
    ):
        apply_setpoint(v)


def apply_setpoint(v: VehicleState) -> None:
    assert v.setpoint is not None
    fly_setpoint(v.fleet, v.index, v.tuning, v.setpoint)


# -- mission progress --------------------------------------------------------------------------------
def after_mission_change(v: VehicleState) -> None:
    """A mission upload or clear happened: reset the mission state a new mission starts from."""
    if not v.mission_items():
        v.mission_state = int(M.MISSION_STATE_NO_MISSION)
    elif (
        v.mission_state in (M.MISSION_STATE_NO_MISSION, M.MISSION_STATE_UNKNOWN)
        or v.missions.version != v.seen_mission_version
    ):
        v.mission_state = int(M.MISSION_STATE_NOT_STARTED)
        if v.flavour.mission_item0_is_home:
            v.missions.current_seq = 1
    v.seen_mission_version = v.missions.version


def set_current(v: VehicleState, seq: int, now_s: float) -> bool:
    """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: jump to item ``seq`` (False if it does not exist)."""
    if not 0 <= seq < len(v.missions.mission):
        v.statustext(M.MAV_SEVERITY_WARNING, f"mission item {seq} does not exist")
        return False
    v.missions.current_seq = seq
    if v.behaviour is Behaviour.MISSION and v.armed:
        enter_behaviour(v, now_s)
    else:
        v.send_mission_current()
    return True
