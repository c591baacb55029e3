"""The preflight checks: pure functions from what was read (`probe.VehicleFacts`) and what the mission
expects (`Expectations`) to one `Check` each. No I/O here, so every verdict is testable on its own.

Thresholds are named below; the lost-link timing reuses fly's own rules (`runtime/failsafe.py`), so a
vehicle preflight calls go is one fly will take into OFFBOARD with the window preflight reports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mavformation.bridge.describe import (
    autopilot_name,
    estimator_healthy,
    firmware_version,
    missing_flight_capabilities,
    position_accuracy,
    prearm_passed,
    vehicle_type,
)
from mavformation.config import nominal_reference_point
from mavformation.errors import CommandError
from mavformation.frames import enu_to_ned, geodetic_to_ned
from mavformation.mission import Mission
from mavformation.preflight.probe import VehicleFacts
from mavformation.preflight.report import Check
from mavformation.runtime.failsafe import ENABLED_BY, LOST_LINK_PARAMS, fit_window, lost_link_limits
from mavformation.state import FlightMode

MIN_SATELLITES = 6
MIN_FIX_TYPE = 3  # 3D
MIN_BATTERY_PCT = 50
MAX_RTT_S = 1.0  # vehicle seconds: a setpoint older than this is not a control input any more
MAX_LOSS = 0.5  # flights are tested at up to 30 % loss each way; a measured 50 % is beyond any of them
# PX4 COM_OBL_RC_ACT: the vehicle keeps itself in the air and in place (0-5); 6 terminate, 7 disarm
# drop it, and 2 (manual) needs a pilot a swarm does not have
PX4_OFFBOARD_LOSS_ACTIONS = {0: "position", 1: "altitude", 3: "return", 4: "land", 5: "hold"}
PX4_FENCE_ACTIONS = {2: "hold", 3: "return", 4: "terminate", 5: "land"}  # 0 none, 1 warning only


@dataclass(frozen=True, slots=True)
class Expectations:
    """What the flight needs of the fleet. `slots_xy_m[i]`: where formation vehicle i (sysid
    `sysids[i]`) must start, core frame (x east, y north) around the geodetic `anchor`."""

    sysids: tuple[int, ...]
    slots_xy_m: np.ndarray
    anchor: tuple[float, float, float]
    flavours: tuple[str, ...]  # per vehicle: "px4", "ardupilot" or "auto"
    cruise_speed_m_s: float
    home_tolerance_m: float
    stale_abort_s: float
    offboard_loss_timeout_s: float | None  # PX4 COM_OF_LOSS_T that fly will set (None: the vehicle's)
    separation_budget_m: float  # how far above d_sep the plan keeps every pair (separation_margin_m)

    def index_of(self, sysid: int) -> int:
        return self.sysids.index(sysid)


def start_slots_xy(mission: Mission) -> np.ndarray:
    """(N, 2) start positions: the nominal formation centred (on r_c) at the mission's start, the
    layout the built-in simulator spawns and the assembly move starts from."""
    f = mission.formation
    return np.asarray(mission.start_xy_m + f.positions_m - nominal_reference_point(f), dtype=np.float64)


def _fail(name: str, value: str, detail: str) -> Check:
    return Check(name, False, value, detail)


def _missing(name: str, what: str) -> Check:
    return _fail(name, "no answer", f"no {what} within the answer timeout")


def heartbeat(facts: VehicleFacts, expected_flavour: str) -> Check:
    hb = facts.messages.get("HEARTBEAT")
    if hb is None:
        return _missing("heartbeat", "HEARTBEAT")
    kind, multirotor = vehicle_type(hb)
    autopilot = autopilot_name(hb)
    value = f"{kind} {autopilot or f'autopilot {hb.autopilot}'}"
    if not multirotor:
        return _fail("heartbeat", value, f"MAV_TYPE {kind} is not a multirotor; the formation flies copters")
    if autopilot is None:
        return _fail("heartbeat", value, "neither PX4 nor ArduPilot: no flavour to fly it with")
    if expected_flavour not in ("auto", autopilot):
        return _fail("heartbeat", value, f"expected a {expected_flavour} vehicle")
    return Check("heartbeat", True, value, "multirotor on a supported autopilot")


def firmware(facts: VehicleFacts) -> Check:
    version = facts.messages.get("AUTOPILOT_VERSION")
    if version is None:
        return _missing("firmware", "AUTOPILOT_VERSION")
    value = firmware_version(version)
    lacking = missing_flight_capabilities(version)
    if lacking:
        return _fail("firmware", value, f"lacks capability {', '.join(lacking)}")
    return Check("firmware", True, value, f"uid {int(version.uid):#x}; MAVLink 2 and local setpoints")


def sysid(facts: VehicleFacts, expect: Expectations) -> Check:
    i = expect.index_of(facts.sysid)
    return Check("sysid", True, str(facts.sysid), f"expected, unique on its link; formation slot {i}")


def gps(facts: VehicleFacts) -> Check:
    raw = facts.messages.get("GPS_RAW_INT")
    if raw is None:
        return _missing("gps", "GPS_RAW_INT")
    fix, sats = int(raw.fix_type), int(raw.satellites_visible)
    value = f"fix {fix} sats {sats}"
    if fix < MIN_FIX_TYPE or sats < MIN_SATELLITES:
        return _fail("gps", value, f"needs a 3D fix (>= {MIN_FIX_TYPE}) and >= {MIN_SATELLITES} satellites")
    return Check("gps", True, value, f"3D fix, eph {raw.eph / 100:.1f} m")


def accuracy(facts: VehicleFacts, expect: Expectations) -> Check:
    """Two vehicles each off by their accuracy toward each other close a pair by twice that: it must fit in
    what the plan keeps above d_sep, or the formation is tighter than the vehicles can hold it (7 PX4 SIH
    vehicles, 0.29 m each, breached a 1.5 m d_sep in the U-trap's assembly, certified 0.10 m above it)."""
    got = position_accuracy(facts.messages)
    if got is None:
        return _fail("accuracy", "unknown", "neither ESTIMATOR_STATUS nor GPS_RAW_INT states a position "
                     "accuracy (h_acc 0)")
    acc, source = got
    budget = expect.separation_budget_m
    value = f"{acc:.2f} m"
    if 2.0 * acc > budget:
        return _fail("accuracy", value,
                     f"{source}: a pair of vehicles each {acc:.2f} m off toward the other closes by "
                     f"{2.0 * acc:.2f} m, but the plan keeps pairs only {budget:.2f} m above d_sep "
                     f"(formation.separation_margin_m): raise it (the squeeze floors grow with it) "
                     f"or fly vehicles that know their position better (RTK, motion capture)")
    return Check("accuracy", True, value, f"{source}; 2 x {acc:.2f} m within the plan's "
                 f"{budget:.2f} m above d_sep")


def estimator(facts: VehicleFacts) -> Check:
    status = facts.messages.get("SYS_STATUS")
    if status is None:
        return _missing("estimator", "SYS_STATUS")
    if not estimator_healthy(status):
        return _fail("estimator", "unhealthy",
                     "SYS_STATUS: GPS not present, enabled and healthy, or AHRS unhealthy")
    if not prearm_passed(status):
        return _fail("estimator", "pre-arm fail", "SYS_STATUS: the autopilot's pre-arm checks do not pass")
    return Check("estimator", True, "healthy", "AHRS and GPS healthy, pre-arm checks pass (SYS_STATUS)")


def battery(facts: VehicleFacts) -> Check:
    status = facts.messages.get("SYS_STATUS")
    if status is None:
        return _missing("battery", "SYS_STATUS")
    pct, volts = int(status.battery_remaining), status.voltage_battery / 1000.0
    value = f"{pct} % {volts:.1f} V"
    if pct < MIN_BATTERY_PCT:
        why = "remaining unknown (-1)" if pct < 0 else f"below {MIN_BATTERY_PCT} %"
        return _fail("battery", value, why)
    return Check("battery", True, value, f">= {MIN_BATTERY_PCT} %")


def home(facts: VehicleFacts, expect: Expectations) -> Check:
    msg = facts.messages.get("HOME_POSITION")
    if msg is None:
        return _missing("home", "HOME_POSITION (home not set?)")
    lat, lon, alt = msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0
    ned = geodetic_to_ned(np.array(lat), np.array(lon), np.array(alt), expect.anchor)
    slot = enu_to_ned(expect.slots_xy_m[expect.index_of(facts.sysid)], 0.0)[0]
    offset = float(np.hypot(ned[0] - slot[0], ned[1] - slot[1]))
    i = expect.index_of(facts.sysid)
    value = f"{offset:.2f} m off"
    x, y = expect.slots_xy_m[i]
    where = f"home {lat:.7f}, {lon:.7f}; slot {i} at x {x:.1f} y {y:.1f}"
    if offset > expect.home_tolerance_m:
        return _fail("home", value,
                     f"{offset:.1f} m from its start slot (> {expect.home_tolerance_m:g} m): {where}")
    return Check("home", True, value, where)


def _param_or_fail(facts: VehicleFacts, name: str, check: str) -> float | Check:
    if name in facts.params:
        return facts.params[name]
    return _fail(check, "unreadable", f"{name}: {facts.param_errors.get(name, 'not read')}")


def _first_missing(facts: VehicleFacts, names: tuple[str, ...], check: str) -> Check | None:
    for name in names:
        got = _param_or_fail(facts, name, check)
        if isinstance(got, Check):
            return got
    return None


def failsafe(facts: VehicleFacts, expect: Expectations) -> Check:
    """The lost-link failsafe window fly would fit under this vehicle (fly's own rule, failsafe.py)."""
    guided = ("GUID_TIMEOUT",) if facts.flavour == "ardupilot" else ()
    names = LOST_LINK_PARAMS.get(facts.flavour, ()) + guided
    # a timeout whose switch is off need not be readable (fly does not read it either)
    names = tuple(n for n in names if not (n in ENABLED_BY and facts.params.get(ENABLED_BY[n]) == 0))
    if (missing := _first_missing(facts, names, "failsafe")) is not None:
        return missing
    params = dict(facts.params)
    planned = facts.flavour == "px4" and expect.offboard_loss_timeout_s is not None
    if planned:
        assert expect.offboard_loss_timeout_s is not None
        params["COM_OF_LOSS_T"] = expect.offboard_loss_timeout_s
    limits = lost_link_limits(facts.flavour, params, offboard_loss_set=planned)
    shortest = min(limits, default=None)
    labelled = None if shortest is None else (shortest[0], f"{shortest[1]} {shortest[0]:g} s")
    try:
        window, limited_by = fit_window(labelled, expect.stale_abort_s)
    except CommandError as exc:
        return _fail("failsafe", "no window", str(exc))
    if facts.flavour == "ardupilot" and not limits:
        return Check("failsafe", True, f"GUID_TIMEOUT {params['GUID_TIMEOUT']:g} s",
                     f"FS_GCS_ENABLE off: a vehicle that loses the ground holds in GUIDED after "
                     f"GUID_TIMEOUT until its battery failsafe; abort window {window:g} s")
    return Check("failsafe", True, f"window {window:g} s",
                 f"the ground aborts after {window:g} s of silence, before the vehicle's failsafe "
                 f"({limited_by})")


def failsafe_action(facts: VehicleFacts) -> Check:
    name = "COM_OBL_RC_ACT" if facts.flavour == "px4" else "FS_GCS_ENABLE"
    got = _param_or_fail(facts, name, "failsafe action")
    if isinstance(got, Check):
        return got
    action = int(got)
    if facts.flavour == "px4":
        if action not in PX4_OFFBOARD_LOSS_ACTIONS:
            return _fail("failsafe action", f"{name} {action}",
                         "offboard loss would drop or hand over the vehicle (manual/terminate/disarm); "
                         "use 0-1 or 3-5")
        return Check("failsafe action", True, f"{PX4_OFFBOARD_LOSS_ACTIONS[action]}",
                     f"{name} {action}: on offboard loss the vehicle keeps itself flying")
    labels = {0: "off", 1: "rtl", 2: "continue", 3: "smartrtl/rtl", 4: "smartrtl/land", 5: "land",
              6: "land start/rtl", 7: "brake/land"}
    return Check("failsafe action", True, labels.get(action, str(action)), f"{name} {action}")


def geofence(facts: VehicleFacts) -> Check:
    if facts.flavour == "px4":
        got = _param_or_fail(facts, "GF_ACTION", "geofence")
        if isinstance(got, Check):
            return got
        action = int(got)
        if action not in PX4_FENCE_ACTIONS:
            return _fail("geofence", f"GF_ACTION {action}", "a breach is not acted on (0 none, 1 warning)")
        return Check("geofence", True, PX4_FENCE_ACTIONS[action], f"GF_ACTION {action}")
    got = _param_or_fail(facts, "FENCE_ENABLE", "geofence")
    if isinstance(got, Check):
        return got
    if int(got) == 0:
        return _fail("geofence", "off", "FENCE_ENABLE 0: no geofence")
    return Check("geofence", True, "on", f"FENCE_ENABLE {int(got)}")


def speed_limit(facts: VehicleFacts, expect: Expectations) -> Check:
    name, scale = ("MPC_XY_VEL_MAX", 1.0) if facts.flavour == "px4" else ("WPNAV_SPEED", 0.01)  # cm/s
    got = _param_or_fail(facts, name, "speed limit")
    if isinstance(got, Check):
        return got
    limit = got * scale
    value = f"{limit:g} m/s"
    if limit < expect.cruise_speed_m_s:
        return _fail("speed limit", value, f"{name} below the mission's cruise speed "
                     f"{expect.cruise_speed_m_s:g} m/s: the formation could not keep up")
    return Check("speed limit", True, value, f"{name} >= cruise {expect.cruise_speed_m_s:g} m/s")


def round_trip(facts: VehicleFacts) -> Check:
    if facts.rtt_s is None:
        return _missing("round trip", "TIMESYNC answer")
    value = f"{facts.rtt_s * 1000:.0f} ms"
    if facts.rtt_s > MAX_RTT_S:
        return _fail("round trip", value, f"TIMESYNC round trip above {MAX_RTT_S:g} s")
    return Check("round trip", True, value, "TIMESYNC")


def link_loss(loss: float | None, frames: int) -> Check:
    if loss is None:
        return _fail("link loss", "no frames", "nothing received")
    value = f"{loss * 100:.0f} %"
    detail = f"sequence gaps over {frames} frames"
    if loss > MAX_LOSS:
        return _fail("link loss", value, f"{detail}, above {MAX_LOSS * 100:.0f} %")
    return Check("link loss", True, value, detail)


def signing(key: bool, verified: int) -> Check:
    """With a key (`--signing-key`) the link only passes frames that verified under it."""
    if not key:
        return Check("signing", True, "off", "unsigned link (no --signing-key)")
    if not verified:
        return _fail("signing", "no signed frames", "nothing from the vehicle verified under the key")
    return Check("signing", True, "on", f"{verified} signed frames verified")


def disarmed(armed: bool, mode: FlightMode) -> Check:
    if armed:
        return _fail("disarmed", f"armed {mode.name}", "already armed: preflight is for grounded vehicles")
    return Check("disarmed", True, mode.name.lower(), "on the ground, disarmed")


def vehicle_checks(facts: VehicleFacts, expect: Expectations, *, loss: tuple[float | None, int],
                   armed: bool, mode: FlightMode, signed: tuple[bool, int] = (False, 0)) -> list[Check]:
    i = expect.index_of(facts.sysid)
    return [heartbeat(facts, expect.flavours[i]), firmware(facts), sysid(facts, expect),
            disarmed(armed, mode), gps(facts), accuracy(facts, expect), estimator(facts), battery(facts),
            home(facts, expect),
            failsafe(facts, expect),
            failsafe_action(facts), geofence(facts), speed_limit(facts, expect), round_trip(facts),
            link_loss(*loss), signing(*signed)]


def not_found(sysid_: int, problem: str) -> list[Check]:
    """The report of a vehicle the fleet could not be opened with."""
    return [_fail("sysid", str(sysid_), problem)]


