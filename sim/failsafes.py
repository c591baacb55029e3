"""What the autopilot does on its own when something is lost: the offboard-signal failsafe
(COM_OF_LOSS_T / COM_OBL_RC_ACT), ArduPilot's GUIDED velocity timeout, the GCS data-link failsafe
(NAV_DLL_ACT / FS_GCS_ENABLE), the auto-disarm timers on the ground, and — a simulator's own rule, not an
autopilot's — landing when the ground station that started the simulator is gone (`ground_lost`).

``Autopilot.step`` runs each check once per step; each is a function of the vehicle state and the sim
clock, so a new safety check (a fence, a battery action) is one more function here and one call there.
"""

from __future__ import annotations

import numpy as np

from .arming import disarm
from .flavour import Behaviour
from .modes import switch_to
from .vehicle import VehicleState
from .wire import mavlink

M = mavlink
OFFBOARD_LOSS_ROLES = {0: "position", 1: "altitude", 2: "stabilized", 3: "rtl", 4: "land", 5: "hold"}
GCS_LOSS_ROLES = {1: "hold", 2: "rtl", 3: "land"}  # any other non-zero action terminates (disarms)


def check_offboard(v: VehicleState, now_s: float) -> None:
    """In OFFBOARD/GUIDED: the proof-of-life failsafe (PX4), or the velocity timeout (ArduPilot)."""
    if not (v.armed and v.behaviour is Behaviour.EXTERNAL):
        return
    if v.flavour.entry_needs_setpoints and not v.offboard_alive(now_s):
        offboard_loss(v, now_s)
    elif (
        now_s - v.motion_s > v.tuning.guided_timeout_s
        and v.guidance.activity == "external"
        and np.isfinite(v.fleet.vel_sp[v.index]).any()
    ):
        v.guidance.external()  # GUIDED velocity timeout: stop and hold


def offboard_loss(v: VehicleState, now_s: float) -> None:
    """COM_OBL_RC_ACT: the failsafe mode (HOLD if the flavour lacks it), or disarm for actions 6/7."""
    action = v.tuning.offboard_loss_action
    v.statustext(M.MAV_SEVERITY_CRITICAL, "Failsafe activated: offboard signal lost")
    v.counters["offboard_loss_failsafe"] += 1
    if action in (6, 7):
        disarm(v, True)
        return
    mode = v.flavour.role(OFFBOARD_LOSS_ROLES.get(action, "hold"))
    switch_to(v, mode if mode is not None else v.role("hold"), now_s)


def check_gcs_link(v: VehicleState, now_s: float) -> None:
    """NAV_DLL_ACT (PX4) / FS_GCS_ENABLE (ArduPilot): act once when GCS heartbeats stop in flight."""
    t = v.tuning
    if v.gcs_seen_s is None or t.gcs_loss_action == 0 or now_s - v.gcs_seen_s <= t.gcs_loss_s:
        return
    v.gcs_seen_s = None  # one action per loss; a new heartbeat re-arms the check
    if not (v.armed and v.in_air()):
        return
    v.statustext(M.MAV_SEVERITY_CRITICAL, "Failsafe activated: no connection to the ground station")
    v.counters["gcs_loss_failsafe"] += 1
    role = GCS_LOSS_ROLES.get(t.gcs_loss_action)
    if role is None:
        disarm(v, True)  # terminate / disarm
        return
    switch_to(v, v.role(role), now_s)


def ground_lost(v: VehicleState, now_s: float) -> str:
    """The process that flew the simulator died: LAND if airborne, disarm if armed on the ground."""
    if not v.armed:
        return "disarmed"
    if not v.in_air() and v.guidance.activity != "takeoff":
        disarm(v, False)
        return "disarmed on the ground"
    v.statustext(M.MAV_SEVERITY_CRITICAL, "Ground station lost: landing")
    switch_to(v, v.role("land"), now_s)
    return "LAND"


def auto_disarm(v: VehicleState, now_s: float) -> None:
    """COM_DISARM_LAND / COM_DISARM_PRFLT (DISARM_DELAY): disarm after a while on the ground."""
    if not v.armed:
        return
    if v.in_air() or v.guidance.activity == "takeoff":
        v.flew = v.flew or v.in_air()
        v.ground_since_s = None
        return
    if v.ground_since_s is None:
        v.ground_since_s = now_s
    limit = v.tuning.disarm_land_s if v.flew else v.tuning.disarm_preflight_s
    if limit > 0 and now_s - v.ground_since_s >= limit:
        disarm(v, False)
        v.statustext(
            M.MAV_SEVERITY_INFO,
            "Disarmed by auto preflight disarming" if not v.flew else "Landing detected, disarmed",
        )
