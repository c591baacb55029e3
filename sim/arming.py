"""Arming and disarming: the pre-arm checks and their refusals, and the forced variants.

A refusal answers with the flavour's result (TEMPORARILY_REJECTED on PX4, FAILED on ArduPilot) and a
STATUSTEXT saying why; arming or disarming an already armed or disarmed vehicle is accepted (retries).
"""

from __future__ import annotations

from .flavour import Behaviour
from .modes import enter_behaviour
from .vehicle import VehicleState
from .wire import mavlink

M = mavlink
BATTERY_CRITICAL = 0.07  # below this charge fraction arming is refused


def arming_refusal(v: VehicleState, now_s: float) -> str | None:
    """Why the pre-arm checks refuse arming in the current mode and state, or None when they pass."""
    behaviour = v.behaviour
    if behaviour in (Behaviour.RTL, Behaviour.LAND):
        return "Arming denied: not in a mode that supports arming"
    if behaviour is Behaviour.MISSION and not v.mission_items():
        return "Arming denied: no valid mission"
    if behaviour is Behaviour.EXTERNAL and v.flavour.entry_needs_setpoints and not v.offboard_alive(now_s):
        return "Arming denied: offboard signal lost"
    if v.fleet.battery_fraction[v.index] < BATTERY_CRITICAL:
        return "Arming denied: battery critically low"
    return None


def arm(v: VehicleState, now_s: float, force: bool) -> int:
    """Arm (``force`` skips the pre-arm checks) and start the current mode's behaviour."""
    if v.armed:
        return int(M.MAV_RESULT_ACCEPTED)
    if not force:
        refusal = arming_refusal(v, now_s)
        if refusal is not None:
            return v.refuse(refusal)
    v.armed = True
    v.fleet.armed[v.index] = True
    v.flew = v.in_air()
    v.ground_since_s = now_s
    enter_behaviour(v, now_s)
    return int(M.MAV_RESULT_ACCEPTED)


def disarm(v: VehicleState, force: bool) -> int:
    """Disarm; refused in the air unless ``force`` (flight termination, failsafe actions)."""
    if not v.armed:
        return int(M.MAV_RESULT_ACCEPTED)
    if v.in_air() and not force:
        return v.refuse("Disarming denied: not landed")
    v.armed = False
    v.fleet.armed[v.index] = False
    v.taken_off = False
    v.guidance.activity = "idle"
    v.fleet.set_guidance(v.index)
    return int(M.MAV_RESULT_ACCEPTED)
