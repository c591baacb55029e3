"""Autopilot flavours: what differs on the wire between PX4 and ArduPilot, as one strategy object each.

The autopilot state machine (`autopilot.py` and its concern modules `modes`, `arming`, `commands`,
`failsafes`) is written once in terms of *behaviours* (hold, takeoff, mission, return, land, external
setpoints, manual with centred sticks); a flavour supplies the mode table and its HEARTBEAT packing,
DO_SET_MODE decoding, the parameter set and encoding, which setpoint frames are accepted, the
takeoff-altitude convention, the refusal result code and the mission item-0 convention.
Values follow docs/mavlink.md §2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum
from typing import ClassVar, Literal

from .params import FLOAT_TYPE, ParamEncoding, ParamSpec, ParamStore
from .wire import mavlink

GRAVITY_M_S2 = 9.80665
# the vehicle model: "ideal" = P loops, the demanded acceleration at once, no drag (the default, which the
# formation loop is tuned on); "calibrated" = the autopilot's own controller, checked against its SITL
# (docs/calibration.md): PX4's cascade, ArduCopter's command shaping and cascade
Dynamics = Literal["ideal", "calibrated"]
DYNAMICS: tuple[Dynamics, ...] = ("ideal", "calibrated")
INT32 = mavlink.MAV_PARAM_TYPE_INT32
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT8 = mavlink.MAV_PARAM_TYPE_INT8

# The documented ranges (PX4 parameter reference, ArduPilot Copter parameters) of the parameters whose
# wild values would make a vehicle unsafe: a PARAM_SET outside is refused with PARAM_VALUE of the old value.
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "COM_OF_LOSS_T": (0.0, 60.0), "COM_DL_LOSS_T": (5.0, 300.0), "MIS_TAKEOFF_ALT": (0.0, 80.0),
    "MPC_XY_CRUISE": (3.0, 20.0), "MPC_XY_VEL_MAX": (0.0, 20.0), "MPC_Z_VEL_MAX_UP": (0.5, 8.0),
    "MPC_Z_VEL_MAX_DN": (0.5, 4.0), "MPC_ACC_HOR": (2.0, 15.0), "MPC_ACC_HOR_MAX": (2.0, 15.0),
    "MPC_ACC_UP_MAX": (1.0, 15.0), "MPC_ACC_DOWN_MAX": (1.0, 15.0), "MPC_TKO_SPEED": (1.0, 5.0),
    "MPC_TILTMAX_AIR": (20.0, 89.0), "MC_ROLL_P": (0.0, 12.0), "SIH_MASS": (0.1, 100.0),
    "SIH_KDV": (0.0, 10.0), "SIH_T_TAU": (0.0, 1.0), "RTL_RETURN_ALT": (0.0, 150.0),
    "RTL_DESCEND_ALT": (2.0, 100.0), "SIM_POS_ACC": (0.0, 50.0),
    "FS_GCS_TIMEOUT": (2.0, 120.0), "GUID_TIMEOUT": (0.1, 5.0), "WPNAV_SPEED": (10.0, 2000.0),
    "WPNAV_SPEED_UP": (10.0, 1000.0), "WPNAV_SPEED_DN": (10.0, 500.0), "WPNAV_ACCEL": (50.0, 500.0),
    "RTL_ALT": (200.0, 300000.0), "ANGLE_MAX": (1000.0, 8000.0),
}
FRAME_LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
FRAME_LOCAL_OFFSET_NED = mavlink.MAV_FRAME_LOCAL_OFFSET_NED
FRAME_BODY_NED = mavlink.MAV_FRAME_BODY_NED
FRAME_BODY_OFFSET_NED = mavlink.MAV_FRAME_BODY_OFFSET_NED


class Behaviour(Enum):
    """What the vehicle does in a mode (the sim has a virtual RC with centred sticks)."""

    MANUAL = "manual"  # sticks centred: brake and hold where it stopped
    HOLD = "hold"
    TAKEOFF = "takeoff"
    MISSION = "mission"
    RTL = "rtl"
    LAND = "land"
    EXTERNAL = "external"  # OFFBOARD (PX4) / GUIDED (ArduPilot): follow SET_POSITION_TARGET_LOCAL_NED


@dataclass(frozen=True, slots=True)
class ModeDef:
    """One flight mode: its name, HEARTBEAT custom_mode word, behaviour and descriptive base_mode flags."""

    name: str
    custom_mode: int
    behaviour: Behaviour
    base_flags: int


@dataclass(frozen=True, slots=True)
class TakeoffTarget:
    """A NAV_TAKEOFF decision: the target altitude AMSL (None = refused) and a STATUSTEXT to send, if any."""

    altitude_amsl_m: float | None
    note: str | None = None
    severity: int = mavlink.MAV_SEVERITY_INFO


@dataclass(frozen=True, slots=True)
class Tuning:
    """Limits and timers the dynamics and state machine use, derived from the parameters (SI units)."""

    xy_cruise_m_s: float
    xy_vel_max_m_s: float
    offboard_xy_m_s: float  # what OFFBOARD / GUIDED setpoints are clipped to (PX4 MPC_XY_VEL_MAX,
    offboard_acc_xy_m_s2: float  # MPC_ACC_HOR; ArduPilot WPNAV_SPEED, WPNAV_ACCEL)
    z_up_m_s: float
    z_down_m_s: float
    acc_xy_m_s2: float
    acc_xy_max_m_s2: float
    acc_up_m_s2: float
    acc_down_m_s2: float
    takeoff_speed_m_s: float
    land_speed_m_s: float
    acceptance_radius_m: float
    takeoff_alt_m: float
    rtl_alt_m: float
    disarm_land_s: float
    disarm_preflight_s: float
    offboard_loss_s: float
    offboard_loss_action: int
    guided_timeout_s: float
    gcs_loss_s: float
    gcs_loss_action: int
    kp_xy: float
    kp_z: float
    kv_xy: float
    kv_z: float
    ki_xy: float  # velocity-loop integral and derivative gains (PX4 MPC_*_VEL_I_ACC / _D_ACC)
    ki_z: float
    kd_xy: float
    kd_z: float
    lag_xy_s: float  # how long the vehicle takes to produce a demanded acceleration (tilt / thrust lag)
    lag_z_s: float
    drag_1_s: float  # linear drag per unit mass of the simulated airframe (PX4 SIH: SIH_KDV / SIH_MASS)
    # ArduCopter's command shaping of external setpoints (shaping.py; 0 = none, the setpoint is chased
    # directly): acceleration and jerk limits of the trajectory, horizontal and vertical
    shape_acc_xy_m_s2: float
    shape_jerk_xy_m_s3: float
    shape_acc_z_m_s2: float
    shape_jerk_z_m_s3: float
    battery_drain_s: float
    battery_min_fraction: float
    # the horizontal position accuracy the vehicle states (GPS_RAW_INT h_acc, PX4's ESTIMATOR_STATUS); the
    # simulated position is exact, this is what preflight's separation budget is judged on
    position_accuracy_m: float
    fence_action: str | None  # a breach's action (a mode role, "warning" or "terminate"); None: off


def _idealised(tuning: Tuning) -> Tuning:
    """The ideal dynamics: P velocity loop only, the demanded acceleration at once, no drag."""
    return replace(tuning, ki_xy=0.0, ki_z=0.0, kd_xy=0.0, kd_z=0.0, lag_xy_s=0.0, lag_z_s=0.0, drag_1_s=0.0,
                   shape_acc_xy_m_s2=0.0, shape_jerk_xy_m_s3=0.0, shape_acc_z_m_s2=0.0, shape_jerk_z_m_s3=0.0)


# fence breach actions (fence.py): PX4 GF_ACTION and ArduPilot FENCE_ACTION values -> what to do
_PX4_FENCE_ACTIONS = {1: "warning", 2: "hold", 3: "rtl", 4: "terminate", 5: "land"}
_ARDUPILOT_FENCE_ACTIONS = {0: "warning", 1: "rtl", 2: "land", 3: "rtl", 4: "hold", 5: "rtl"}

_AUTO_FLAGS = (
    mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
)
_MANUAL_FLAGS = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED


class Flavour:
    """Base strategy; subclasses fill the tables."""

    name: str
    autopilot: int
    encoding: ParamEncoding
    modes: tuple[ModeDef, ...]
    setpoint_frames: frozenset[int]
    mission_item0_is_home: bool
    refused: int
    role_modes: ClassVar[dict[str, str]]  # role ("hold", "takeoff", ...) -> mode name
    entry_needs_setpoints: bool  # PX4 OFFBOARD entry rule
    takeoff_modes: frozenset[str] | None  # modes in which NAV_TAKEOFF is accepted (None = any)
    # MAV_CMD_DO_PAUSE_CONTINUE pauses a mission in place (ArduCopter, since 4.2); PX4 does not
    # implement it (UNSUPPORTED): a PX4 mission is paused by switching to HOLD, continued by MISSION
    pause_continue: bool
    capabilities_extra: int
    # SYS_STATUS: PX4 reports the pre-arm result in the health field only (never present/enabled);
    # ArduPilot sets the bit in all three fields
    prearm_in_present: bool
    estimator_status: bool  # answers REQUEST_MESSAGE for ESTIMATOR_STATUS (PX4; ArduPilot does not send it)

    def __init__(self) -> None:
        self._by_name = {m.name: m for m in self.modes}
        self._by_custom = {m.custom_mode: m for m in self.modes}

    def mode(self, name: str) -> ModeDef:
        return self._by_name[name]

    def role(self, role: str) -> ModeDef | None:
        name = self.role_modes.get(role)
        return None if name is None else self._by_name[name]

    def from_custom(self, custom_mode: int) -> ModeDef | None:
        return self._by_custom.get(custom_mode)

    def from_set_mode(self, main: float, sub: float) -> ModeDef | None:  # pragma: no cover - abstract
        raise NotImplementedError

    def param_specs(self, sysid: int) -> list[ParamSpec]:  # pragma: no cover - abstract
        raise NotImplementedError

    def tuning(self, params: ParamStore, dynamics: Dynamics = "ideal") -> Tuning:  # pragma: no cover
        """The limits and gains of `params` for the vehicle model `dynamics`."""
        raise NotImplementedError

    def takeoff_target(self, param7: float, *, current_alt_m: float, home_alt_m: float,
                       tuning: Tuning) -> TakeoffTarget:
        """Where NAV_TAKEOFF's param7 sends the vehicle (altitudes AMSL, metres), or why it refuses."""
        raise NotImplementedError  # pragma: no cover - abstract

    def new_params(self, sysid: int) -> ParamStore:
        return ParamStore(self.param_specs(sysid), self.encoding)


def as_int(value: float) -> int:
    """A float command parameter as an integer; NaN/inf (MAVSDK sends NaN for unused ones) become 0."""
    return int(value) if math.isfinite(value) else 0


def _px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


class PX4(Flavour):
    """PX4 v1.15: packed main/sub custom mode, bytewise params, OFFBOARD with proof-of-life."""

    name = "px4"
    autopilot = mavlink.MAV_AUTOPILOT_PX4
    encoding = ParamEncoding.BYTEWISE
    modes = (
        ModeDef("MANUAL", _px4(1), Behaviour.MANUAL, _MANUAL_FLAGS),
        ModeDef("ALTCTL", _px4(2), Behaviour.MANUAL, _MANUAL_FLAGS),
        ModeDef("POSCTL", _px4(3), Behaviour.MANUAL, _MANUAL_FLAGS | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED),
        ModeDef("AUTO_READY", _px4(4, 1), Behaviour.HOLD, _AUTO_FLAGS),
        ModeDef("AUTO_TAKEOFF", _px4(4, 2), Behaviour.TAKEOFF, _AUTO_FLAGS),
        ModeDef("AUTO_LOITER", _px4(4, 3), Behaviour.HOLD, _AUTO_FLAGS),
        ModeDef("AUTO_MISSION", _px4(4, 4), Behaviour.MISSION, _AUTO_FLAGS),
        ModeDef("AUTO_RTL", _px4(4, 5), Behaviour.RTL, _AUTO_FLAGS),
        ModeDef("AUTO_LAND", _px4(4, 6), Behaviour.LAND, _AUTO_FLAGS),
        ModeDef("AUTO_FOLLOW_TARGET", _px4(4, 8), Behaviour.HOLD, _AUTO_FLAGS),
        ModeDef("AUTO_PRECLAND", _px4(4, 9), Behaviour.LAND, _AUTO_FLAGS),
        ModeDef("ACRO", _px4(5), Behaviour.MANUAL, mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED),
        ModeDef("OFFBOARD", _px4(6), Behaviour.EXTERNAL, _AUTO_FLAGS),
        ModeDef("STABILIZED", _px4(7), Behaviour.MANUAL, _MANUAL_FLAGS),
    )
    setpoint_frames = frozenset({FRAME_LOCAL_NED, FRAME_BODY_NED})
    mission_item0_is_home = False
    pause_continue = False
    refused = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    role_modes: ClassVar[dict[str, str]] = {
        "hold": "AUTO_LOITER",
        "takeoff": "AUTO_TAKEOFF",
        "after_takeoff": "AUTO_LOITER",
        "land": "AUTO_LAND",
        "rtl": "AUTO_RTL",
        "mission": "AUTO_MISSION",
        "external": "OFFBOARD",
        "after_mission": "AUTO_LOITER",
        "position": "POSCTL",
        "altitude": "ALTCTL",
        "stabilized": "STABILIZED",
        "boot": "AUTO_LOITER",
    }
    entry_needs_setpoints = True
    takeoff_modes = None
    capabilities_extra = mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    prearm_in_present = False
    estimator_status = True

    def from_set_mode(self, main: float, sub: float) -> ModeDef | None:
        main_i, sub_i = as_int(main) & 0xFF, as_int(sub) & 0xFF
        if main_i == 4 and sub_i == 0:
            sub_i = 4  # PX4 treats AUTO without a sub mode as MISSION
        if main_i != 4:
            sub_i = 0
        return self.from_custom(_px4(main_i, sub_i))

    def param_specs(self, sysid: int) -> list[ParamSpec]:
        f, i = FLOAT_TYPE, INT32
        return [
            ParamSpec(name, kind, value, *PARAM_RANGES.get(name, (-math.inf, math.inf)))
            for name, kind, value in (
                ("MAV_SYS_ID", i, sysid),
                ("MAV_COMP_ID", i, 1),
                ("MAV_TYPE", i, 2),
                ("SYS_AUTOSTART", i, 10016),
                ("COM_OF_LOSS_T", f, 1.0),
                ("COM_OBL_RC_ACT", i, 0),
                ("COM_DISARM_LAND", f, 2.0),
                ("COM_DISARM_PRFLT", f, 10.0),
                ("COM_RC_IN_MODE", i, 1),
                ("COM_ARM_WO_GPS", i, 0),
                ("NAV_DLL_ACT", i, 0),
                ("COM_DL_LOSS_T", f, 10.0),
                ("NAV_RCL_ACT", i, 2),
                ("NAV_ACC_RAD", f, 2.0),
                ("MIS_TAKEOFF_ALT", f, 2.5),
                ("MIS_DIST_1WP", f, 900.0),
                ("MIS_YAW_TMT", f, -1.0),
                ("MPC_XY_CRUISE", f, 5.0),
                ("MPC_XY_VEL_MAX", f, 12.0),
                ("MPC_Z_VEL_MAX_UP", f, 3.0),
                ("MPC_Z_VEL_MAX_DN", f, 1.5),
                ("MPC_ACC_HOR", f, 3.0),
                ("MPC_ACC_HOR_MAX", f, 5.0),
                ("MPC_JERK_AUTO", f, 4.0),
                ("MPC_ACC_UP_MAX", f, 4.0),
                ("MPC_ACC_DOWN_MAX", f, 3.0),
                ("MPC_TKO_SPEED", f, 1.5),
                ("MPC_LAND_SPEED", f, 0.7),
                ("MPC_XY_P", f, 0.95),
                ("MPC_Z_P", f, 1.0),
                ("MPC_XY_VEL_P_ACC", f, 1.8),
                ("MPC_Z_VEL_P_ACC", f, 4.0),
                ("MPC_XY_VEL_I_ACC", f, 0.4),
                ("MPC_XY_VEL_D_ACC", f, 0.2),
                ("MPC_Z_VEL_I_ACC", f, 2.0),
                ("MPC_Z_VEL_D_ACC", f, 0.0),
                ("MC_ROLL_P", f, 4.0),
                ("SIH_MASS", f, 1.0),
                ("SIH_KDV", f, 1.0),
                ("SIH_T_TAU", f, 0.05),
                ("MPC_YAWRAUTO_MAX", f, 45.0),
                ("MPC_TILTMAX_AIR", f, 45.0),
                ("RTL_RETURN_ALT", f, 60.0),
                ("RTL_DESCEND_ALT", f, 30.0),
                ("RTL_LAND_DELAY", f, 0.0),
                ("BAT1_N_CELLS", i, 4),
                ("BAT1_V_CHARGED", f, 4.05),
                ("BAT1_V_EMPTY", f, 3.5),
                ("BAT_LOW_THR", f, 0.15),
                ("BAT_CRIT_THR", f, 0.07),
                ("SIM_BAT_DRAIN", f, 60.0),
                ("SIM_BAT_MIN_PCT", f, 50.0),
                ("SIM_POS_ACC", f, 0.02),
                ("GF_ACTION", i, 2),
                ("SDLOG_MODE", i, 0),
                ("SYS_HAS_MAG", i, 1),
            )
        ]

    def tuning(self, params: ParamStore, dynamics: Dynamics = "ideal") -> Tuning:
        p = params.__getitem__
        calibrated = dynamics == "calibrated"
        tuning = Tuning(
            xy_cruise_m_s=p("MPC_XY_CRUISE"),
            xy_vel_max_m_s=p("MPC_XY_VEL_MAX"),
            offboard_xy_m_s=p("MPC_XY_VEL_MAX"),
            # calibrated: OFFBOARD setpoints reach the position controller directly (no trajectory
            # generator), so the tilt limit bounds the horizontal acceleration there, not MPC_ACC_HOR
            offboard_acc_xy_m_s2=(GRAVITY_M_S2 * math.tan(math.radians(p("MPC_TILTMAX_AIR"))) if calibrated
                                  else p("MPC_ACC_HOR")),
            z_up_m_s=p("MPC_Z_VEL_MAX_UP"),
            z_down_m_s=p("MPC_Z_VEL_MAX_DN"),
            acc_xy_m_s2=p("MPC_ACC_HOR"),
            acc_xy_max_m_s2=p("MPC_ACC_HOR_MAX"),
            acc_up_m_s2=p("MPC_ACC_UP_MAX"),
            acc_down_m_s2=p("MPC_ACC_DOWN_MAX"),
            takeoff_speed_m_s=p("MPC_TKO_SPEED"),
            land_speed_m_s=p("MPC_LAND_SPEED"),
            acceptance_radius_m=p("NAV_ACC_RAD"),
            takeoff_alt_m=p("MIS_TAKEOFF_ALT"),
            rtl_alt_m=p("RTL_RETURN_ALT"),
            disarm_land_s=p("COM_DISARM_LAND"),
            disarm_preflight_s=p("COM_DISARM_PRFLT"),
            offboard_loss_s=p("COM_OF_LOSS_T"),
            offboard_loss_action=int(p("COM_OBL_RC_ACT")),
            gcs_loss_s=p("COM_DL_LOSS_T"),
            gcs_loss_action=int(p("NAV_DLL_ACT")),
            guided_timeout_s=float("inf"),
            kp_xy=p("MPC_XY_P"),
            kp_z=p("MPC_Z_P"),
            kv_xy=p("MPC_XY_VEL_P_ACC"),
            kv_z=p("MPC_Z_VEL_P_ACC"),
            ki_xy=p("MPC_XY_VEL_I_ACC"),
            ki_z=p("MPC_Z_VEL_I_ACC"),
            kd_xy=p("MPC_XY_VEL_D_ACC"),
            kd_z=p("MPC_Z_VEL_D_ACC"),
            # the attitude P loop: a tilt error decays at MC_ROLL_P per second (0: no lag modelled)
            lag_xy_s=1.0 / p("MC_ROLL_P") if p("MC_ROLL_P") > 0.0 else 0.0,
            lag_z_s=p("SIH_T_TAU"),  # the rotors' thrust time constant
            drag_1_s=p("SIH_KDV") / p("SIH_MASS"),
            shape_acc_xy_m_s2=0.0,  # PX4 OFFBOARD: no trajectory generator between setpoint and controller
            shape_jerk_xy_m_s3=0.0,
            shape_acc_z_m_s2=0.0,
            shape_jerk_z_m_s3=0.0,
            battery_drain_s=p("SIM_BAT_DRAIN"),
            battery_min_fraction=p("SIM_BAT_MIN_PCT") / 100.0,
            position_accuracy_m=p("SIM_POS_ACC"),
            fence_action=_PX4_FENCE_ACTIONS.get(int(p("GF_ACTION"))),
        )
        return tuning if calibrated else _idealised(tuning)

    def takeoff_target(self, param7: float, *, current_alt_m: float, home_alt_m: float,
                       tuning: Tuning) -> TakeoffTarget:
        # PX4's navigator takeoff: param7 is AMSL, never below MIS_TAKEOFF_ALT above the vehicle; NaN
        # means that minimum (said as info), a lower param7 is raised to it (said as critical)
        minimum = current_alt_m + tuning.takeoff_alt_m
        note = f"Using minimum takeoff altitude: {tuning.takeoff_alt_m:.2f} m"
        if math.isnan(param7):
            return TakeoffTarget(minimum, note, mavlink.MAV_SEVERITY_INFO)
        if param7 < minimum - 0.1:  # PX4 does not complain about less than 10 cm
            return TakeoffTarget(minimum, note, mavlink.MAV_SEVERITY_CRITICAL)
        return TakeoffTarget(max(param7, minimum))


class ArduPilot(Flavour):
    """ArduCopter 4.x: plain mode numbers, C-cast params, GUIDED setpoints with a velocity timeout."""

    name = "ardupilot"
    autopilot = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    encoding = ParamEncoding.C_CAST
    _flags = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    _guided = _flags | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    modes = (
        ModeDef("STABILIZE", 0, Behaviour.MANUAL, _flags),
        ModeDef("ACRO", 1, Behaviour.MANUAL, _flags),
        ModeDef("ALT_HOLD", 2, Behaviour.MANUAL, _flags),
        ModeDef("AUTO", 3, Behaviour.MISSION, _guided),
        ModeDef("GUIDED", 4, Behaviour.EXTERNAL, _guided),
        ModeDef("LOITER", 5, Behaviour.HOLD, _flags),
        ModeDef("RTL", 6, Behaviour.RTL, _guided),
        ModeDef("LAND", 9, Behaviour.LAND, _guided),
        ModeDef("POSHOLD", 16, Behaviour.MANUAL, _flags),
        ModeDef("BRAKE", 17, Behaviour.HOLD, _guided),
        ModeDef("SMART_RTL", 21, Behaviour.RTL, _guided),
    )
    setpoint_frames = frozenset(
        {FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED}
    )
    mission_item0_is_home = True
    pause_continue = True
    refused = mavlink.MAV_RESULT_FAILED
    role_modes: ClassVar[dict[str, str]] = {
        "hold": "LOITER",
        "land": "LAND",
        "rtl": "RTL",
        "mission": "AUTO",
        "external": "GUIDED",
        "position": "POSHOLD",
        "altitude": "ALT_HOLD",
        "stabilized": "STABILIZE",
        "boot": "STABILIZE",
    }
    entry_needs_setpoints = False
    takeoff_modes = frozenset({"GUIDED"})
    capabilities_extra = mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    prearm_in_present = True
    estimator_status = False

    def from_set_mode(self, main: float, sub: float) -> ModeDef | None:
        return self.from_custom(as_int(main))

    def param_specs(self, sysid: int) -> list[ParamSpec]:
        f = FLOAT_TYPE
        return [
            ParamSpec(name, kind, value, *PARAM_RANGES.get(name, (-math.inf, math.inf)))
            for name, kind, value in (
                ("SYSID_THISMAV", INT16, sysid),
                ("SYSID_MYGCS", INT16, 255),
                ("FRAME_CLASS", INT8, 1),
                ("WPNAV_SPEED", f, 500.0),
                ("WPNAV_SPEED_UP", f, 250.0),
                ("WPNAV_SPEED_DN", f, 150.0),
                ("WPNAV_ACCEL", f, 250.0),
                ("WPNAV_RADIUS", f, 200.0),
                ("PSC_JERK_XY", f, 5.0),
                ("LOIT_SPEED", f, 1250.0),
                ("LAND_SPEED", INT16, 50),
                ("PILOT_SPEED_UP", INT16, 250),
                ("PILOT_TKOFF_ALT", f, 0.0),
                ("RTL_ALT", INT32, 1500),
                ("DISARM_DELAY", INT8, 10),
                ("GUID_TIMEOUT", f, 3.0),
                ("FS_GCS_ENABLE", INT8, 0),
                ("FS_GCS_TIMEOUT", f, 5.0),
                ("ANGLE_MAX", INT16, 3000),
                ("PSC_POSXY_P", f, 1.0),
                ("PSC_VELXY_P", f, 2.0),
                ("PSC_VELXY_I", f, 1.0),
                ("PSC_VELXY_D", f, 0.25),
                ("PSC_POSZ_P", f, 1.0),
                ("PSC_VELZ_P", f, 5.0),
                ("PSC_JERK_Z", f, 5.0),
                ("WPNAV_ACCEL_Z", f, 100.0),
                ("ATC_INPUT_TC", f, 0.15),
                ("BATT_CAPACITY", INT32, 3300),
                ("BATT_MONITOR", INT8, 4),
                ("ARMING_CHECK", INT32, 1),
                ("SIM_BATT_DRAIN", f, 60.0),
                ("SIM_BATT_MIN_PCT", f, 50.0),
                ("SIM_POS_ACC", f, 0.02),
                ("TKOFF_ALT_DFLT", f, 2.5),
                # the geofence: read by preflight; an uploaded fence is enforced with FENCE_ACTION
                # (fence.py), FENCE_RADIUS / FENCE_ALT_MAX (ArduPilot's own circle and ceiling) are not
                ("FENCE_ENABLE", INT8, 1),
                ("FENCE_ACTION", INT8, 1),
                ("FENCE_RADIUS", f, 300.0),
                ("FENCE_ALT_MAX", f, 100.0),
            )
        ]

    def tuning(self, params: ParamStore, dynamics: Dynamics = "ideal") -> Tuning:
        p = params.__getitem__
        speed = p("WPNAV_SPEED") / 100.0
        calibrated = dynamics == "calibrated"
        tuning = Tuning(
            xy_cruise_m_s=speed,
            xy_vel_max_m_s=max(speed, p("LOIT_SPEED") / 100.0),
            offboard_xy_m_s=speed,
            # calibrated: WPNAV_ACCEL bounds the shaped trajectory; the controller's output only by the
            # lean angle ANGLE_MAX (AC_PosControl::update_NE_controller)
            offboard_acc_xy_m_s2=(GRAVITY_M_S2 * math.tan(math.radians(p("ANGLE_MAX") / 100.0)) if calibrated
                                  else p("WPNAV_ACCEL") / 100.0),
            z_up_m_s=p("WPNAV_SPEED_UP") / 100.0,
            z_down_m_s=p("WPNAV_SPEED_DN") / 100.0,
            acc_xy_m_s2=p("WPNAV_ACCEL") / 100.0,
            acc_xy_max_m_s2=2.0 * p("WPNAV_ACCEL") / 100.0,
            acc_up_m_s2=4.0,
            acc_down_m_s2=3.0,
            takeoff_speed_m_s=p("PILOT_SPEED_UP") / 100.0,
            land_speed_m_s=p("LAND_SPEED") / 100.0,
            acceptance_radius_m=p("WPNAV_RADIUS") / 100.0,
            takeoff_alt_m=p("TKOFF_ALT_DFLT"),
            rtl_alt_m=p("RTL_ALT") / 100.0,
            disarm_land_s=p("DISARM_DELAY"),
            disarm_preflight_s=p("DISARM_DELAY"),
            offboard_loss_s=float("inf"),
            offboard_loss_action=5,
            gcs_loss_s=p("FS_GCS_TIMEOUT"),
            gcs_loss_action=2 if p("FS_GCS_ENABLE") else 0,
            guided_timeout_s=p("GUID_TIMEOUT"),
            kp_xy=p("PSC_POSXY_P"),
            kp_z=p("PSC_POSZ_P"),
            kv_xy=p("PSC_VELXY_P"),
            kv_z=p("PSC_VELZ_P"),
            ki_xy=p("PSC_VELXY_I"),
            ki_z=0.0,  # the vertical loop's integrator (on acceleration) holds the hover thrust only
            kd_xy=p("PSC_VELXY_D"),
            kd_z=0.0,
            lag_xy_s=p("ATC_INPUT_TC"),  # the attitude input shaping's time constant
            lag_z_s=0.0,
            drag_1_s=0.0,
            shape_acc_xy_m_s2=p("WPNAV_ACCEL") / 100.0,
            shape_jerk_xy_m_s3=p("PSC_JERK_XY"),
            shape_acc_z_m_s2=p("WPNAV_ACCEL_Z") / 100.0,
            shape_jerk_z_m_s3=p("PSC_JERK_Z"),
            battery_drain_s=p("SIM_BATT_DRAIN"),
            battery_min_fraction=p("SIM_BATT_MIN_PCT") / 100.0,
            position_accuracy_m=p("SIM_POS_ACC"),
            fence_action=_ARDUPILOT_FENCE_ACTIONS.get(int(p("FENCE_ACTION"))) if p("FENCE_ENABLE") else None,
        )
        return tuning if calibrated else _idealised(tuning)

    def takeoff_target(self, param7: float, *, current_alt_m: float, home_alt_m: float,
                       tuning: Tuning) -> TakeoffTarget:
        # ArduCopter: param7 is metres above home and must lie above the vehicle ("can't take off
        # downwards": MAV_RESULT_FAILED); a NaN param7 takes the default takeoff altitude
        relative = tuning.takeoff_alt_m if math.isnan(param7) else param7
        if relative <= current_alt_m - home_alt_m:
            return TakeoffTarget(None, f"Takeoff denied: {relative:g} m is not above the vehicle")
        return TakeoffTarget(home_alt_m + relative)


def flavour_named(name: str) -> Flavour:
    """The flavour strategy for ``px4`` or ``ardupilot``."""
    flavours: dict[str, type[Flavour]] = {"px4": PX4, "ardupilot": ArduPilot}
    if name not in flavours:
        raise ValueError(f"unknown flavour {name!r}; choose one of {sorted(flavours)}")
    return flavours[name]()
