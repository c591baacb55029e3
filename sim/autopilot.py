"""The PX4-like (or ArduPilot-like) state machine of one simulated vehicle, fed decoded MAVLink messages.

Sans-I/O: ``handle(msg, link, now_s)`` and ``step(now_s)`` append the messages to send to ``outbox`` as
``(message, link)`` pairs (``link = None`` means every link of this vehicle); the sim clock is passed in.
It implements MAVLINK.md §2: target filtering, COMMAND_LONG/COMMAND_INT with exactly one ACK each
(handlers are idempotent, so MAVSDK's identical retries are harmless), arming with refusals
(TEMPORARILY_REJECTED on PX4, FAILED on ArduPilot, with a STATUSTEXT), takeoff/land/hold/RTL/mission/
reposition, DO_SET_MODE for every mode in the flavour's table, auto-disarm timers, the parameter
protocol, OFFBOARD proof-of-life with the entry rule and the COM_OF_LOSS_T failsafe (ArduPilot: GUIDED
with the velocity timeout), the mission protocol (``mission.py``), TIMESYNC and PING.
Anything ignored or refused is counted in ``counters``.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any, Protocol

import numpy as np

from .dynamics import PointMassFleet
from .flavour import Behaviour, Flavour, ModeDef
from .ftp import ftp_reply
from .geo import GeoOrigin
from .guidance import Guidance
from .mission import MISSION, PROTOCOL_MESSAGES, Item, MissionServer
from .offboard import Setpoint, decode_setpoint
from .params import param_protocol
from .wire import mavlink

FORCE_MAGIC = 21196
OUT = tuple[Any, int | None]
M = mavlink
FAILSAFE_ROLES = {0: "position", 1: "altitude", 2: "stabilized", 3: "rtl", 4: "land", 5: "hold"}


def as_int(value: float) -> int:
    """A float command parameter as an integer; NaN/inf (MAVSDK sends NaN for unused ones) become 0."""
    return int(value) if math.isfinite(value) else 0


class TelemetryPort(Protocol):
    """What the autopilot asks of the server's telemetry scheduler (per link stream rates, one-shots)."""

    def set_interval(self, vehicle: int, link: int, msgid: int, interval_us: float) -> bool: ...

    def interval_us(self, vehicle: int, link: int, msgid: int) -> float | None: ...

    def build(self, vehicle: int, msgid: int) -> Any | None: ...


class Autopilot:
    """Vehicle ``index`` (sysid ``1 + index`` unless given), flying point mass ``index`` of ``fleet``."""

    def __init__(
        self,
        index: int,
        flavour: Flavour,
        fleet: PointMassFleet,
        origin: GeoOrigin,
        *,
        telemetry: TelemetryPort,
        sysid: int | None = None,
    ) -> None:
        self.index = index
        self.sysid = 1 + index if sysid is None else sysid
        self.flavour = flavour
        self.fleet = fleet
        self.origin = origin
        self.telemetry = telemetry
        self.params = flavour.new_params(self.sysid)
        self.tuning = flavour.tuning(self.params)
        self.home_ned_m = fleet.position_ned_m[index].copy()
        lat, lon = origin.to_global(self.home_ned_m[:1], self.home_ned_m[1:2])
        self.home_lat_deg, self.home_lon_deg = float(lat[0]), float(lon[0])
        self.home_alt_m = origin.alt_m - float(self.home_ned_m[2])
        self.guidance = Guidance(index, fleet, origin, self.home_ned_m, self.tuning)
        self.missions = MissionServer(self.sysid)
        boot = flavour.role("boot")
        assert boot is not None
        self.mode: ModeDef = boot
        self.armed = False
        self.mission_state = int(M.MISSION_STATE_NO_MISSION)
        self.counters: Counter[str] = Counter()
        self.outbox: list[OUT] = []
        self._setpoint_s = -math.inf
        self._motion_s = -math.inf  # last velocity/acceleration setpoint (ArduPilot GUID_TIMEOUT)
        self._setpoint: Setpoint | None = None
        self._ground_since_s: float | None = None
        self._flew = False
        self._taken_off = False  # ArduPilot GUIDED: setpoints act only after takeoff
        self._gcs_seen_s: float | None = None  # last GCS HEARTBEAT (data-link loss failsafe)
        fleet.set_limits(index, self.tuning, self.tuning.xy_cruise_m_s)
        self.guidance.idle()

    # -- small helpers -------------------------------------------------------------------------------
    def _send(self, msg: Any, link: int | None = None) -> None:
        self.outbox.append((msg, link))

    def statustext(self, severity: int, text: str) -> None:
        self._send(M.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0))

    @property
    def behaviour(self) -> Behaviour:
        return self.mode.behaviour

    def in_air(self) -> bool:
        return self.guidance.in_air()

    def offboard_alive(self, now_s: float) -> bool:
        return now_s - self._setpoint_s <= self.tuning.offboard_loss_s

    def landed_state(self) -> int:
        activity = self.guidance.activity
        if not self.in_air():
            return int(
                M.MAV_LANDED_STATE_TAKEOFF
                if self.armed and activity == "takeoff"
                else M.MAV_LANDED_STATE_ON_GROUND
            )
        if activity == "takeoff":
            return int(M.MAV_LANDED_STATE_TAKEOFF)
        if activity == "land" or (self.fleet.vel_sp[self.index, 2] > 0 and activity in ("rtl", "mission")):
            return int(M.MAV_LANDED_STATE_LANDING)
        return int(M.MAV_LANDED_STATE_IN_AIR)

    def _mission_items(self) -> list[Item]:
        items = self.missions.mission
        return items[1:] if self.flavour.mission_item0_is_home else items

    def home_item(self) -> Item | None:
        """ArduPilot reports home as mission item 0."""
        if not self.flavour.mission_item0_is_home:
            return None
        return Item(
            0,
            M.MAV_FRAME_GLOBAL,
            M.MAV_CMD_NAV_WAYPOINT,
            1,
            (0.0, 0.0, 0.0, 0.0),
            round(self.home_lat_deg * 1e7),
            round(self.home_lon_deg * 1e7),
            self.home_alt_m,
            MISSION,
        )

    # -- input ---------------------------------------------------------------------------------------
    def handle(self, msg: Any, link: int, now_s: float) -> None:
        """Process one decoded message that arrived on ``link``."""
        kind = msg.get_type()
        target = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        if kind == "HEARTBEAT":
            if msg.type == M.MAV_TYPE_GCS:
                self._gcs_seen_s = now_s
            return
        if kind == "BAD_DATA":
            return
        if target not in (0, self.sysid) or component not in (0, 1):
            self.counters["wrong_target"] += 1
            return
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(msg, kind == "COMMAND_INT", peer, link, now_s)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._on_setpoint(msg, now_s)
        elif kind in PROTOCOL_MESSAGES:
            for reply, out_link in self.missions.handle(msg, peer, link, self.home_item()):
                self._send(reply, out_link)
            self._after_mission_change()
        elif kind == "MISSION_SET_CURRENT":
            self._set_current(int(msg.seq), now_s)
        elif kind in ("PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "PARAM_SET"):
            self._on_param(msg, kind, link)
        elif kind == "SET_MODE":
            mode = (
                self.flavour.from_custom(int(msg.custom_mode))
                if self.flavour.name != "px4"
                else self.flavour.from_set_mode(
                    (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
                )
            )
            if mode is None:
                self.counters["unknown_mode"] += 1
            else:
                self._set_mode(mode, now_s)  # no COMMAND_ACK for SET_MODE; refusals are counted inside
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:
                self._send(M.MAVLink_timesync_message(int(now_s * 1e9), msg.ts1), link)
        elif kind == "PING":
            if msg.target_system == 0:
                self._send(M.MAVLink_ping_message(msg.time_usec, msg.seq, peer[0], peer[1]), link)
        elif kind == "FILE_TRANSFER_PROTOCOL":
            reply = ftp_reply(msg, peer)
            if reply is None:
                self.counters["ignored_file_transfer_protocol"] += 1
            else:
                self._send(reply, link)
        else:
            self.counters["ignored_" + kind.lower()] += 1

    # -- commands ------------------------------------------------------------------------------------
    def _on_command(self, msg: Any, is_int: bool, peer: tuple[int, int], link: int, now_s: float) -> None:
        cmd = int(msg.command)
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if is_int:
            lat, lon, alt = msg.x / 1e7, msg.y / 1e7, float(msg.z)
            frame = int(msg.frame)
        else:
            lat, lon, alt = float(msg.param5), float(msg.param6), float(msg.param7)
            frame = int(M.MAV_FRAME_GLOBAL)
        after: list[Any] = []
        result = self._command(
            cmd, p, lat=lat, lon=lon, alt=alt, frame=frame, link=link, now_s=now_s, after=after
        )
        self._send(M.MAVLink_command_ack_message(cmd, result, 0, 0, peer[0], peer[1]), link)
        for extra in after:
            self._send(extra, link)

    def _refuse(self, text: str) -> int:
        self.statustext(M.MAV_SEVERITY_CRITICAL, text)
        self.counters["refused_command"] += 1
        return int(self.flavour.refused)

    def _command(
        self,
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
        ok = int(M.MAV_RESULT_ACCEPTED)
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            force = as_int(p[1]) == FORCE_MAGIC
            return self._arm(now_s, force) if p[0] > 0.5 else self._disarm(force)
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(alt, now_s)
        if cmd == M.MAV_CMD_NAV_LAND:
            land = self.flavour.role("land")
            assert land is not None
            return ok if self._set_mode(land, now_s) else self._refuse("Land denied")
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            rtl = self.flavour.role("rtl")
            assert rtl is not None
            return ok if self._set_mode(rtl, now_s) else self._refuse("Return denied")
        if cmd == M.MAV_CMD_DO_SET_MODE:
            if self.flavour.name == "px4" and as_int(p[1]) & 0xFF == 0:
                return ok  # real PX4 quirk: no main mode matches, ACCEPTED and nothing happens
            mode = self.flavour.from_set_mode(p[1], p[2])
            if mode is None:
                return self._refuse(f"Unknown mode {p[1]:g}/{p[2]:g}")
            return ok if self._set_mode(mode, now_s) else int(self.flavour.refused)
        if cmd == M.MAV_CMD_DO_REPOSITION:
            return self._reposition(p, lat=lat, lon=lon, alt=alt, frame=frame, now_s=now_s)
        if cmd == M.MAV_CMD_MISSION_START:
            mission = self.flavour.role("mission")
            assert mission is not None
            if self._mission_items() and 0 < p[0] < len(self.missions.mission):
                self.missions.current_seq = as_int(p[0])
            return ok if self._set_mode(mission, now_s) else int(self.flavour.refused)
        if cmd == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            return ok if self._set_current(as_int(p[0]), now_s) else int(M.MAV_RESULT_DENIED)
        if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            if p[1] > 0:
                self.fleet.max_xy_m_s[self.index] = min(p[1], self.tuning.xy_vel_max_m_s)
            return ok
        if cmd == M.MAV_CMD_NAV_LOITER_UNLIM:
            hold = self.flavour.role("hold")
            assert hold is not None
            return ok if self._set_mode(hold, now_s) else int(self.flavour.refused)
        if cmd == M.MAV_CMD_DO_FLIGHTTERMINATION:
            if p[0] > 0.5:
                self._disarm(True)
            return ok
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            accepted = self.telemetry.set_interval(self.index, link, as_int(p[0]), p[1])
            return ok if accepted else int(M.MAV_RESULT_DENIED)
        if cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            interval = self.telemetry.interval_us(self.index, link, as_int(p[0]))
            if interval is None:
                return int(M.MAV_RESULT_DENIED)
            after.append(M.MAVLink_message_interval_message(as_int(p[0]), round(interval)))
            return ok
        if cmd in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msgid = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION if cmd != M.MAV_CMD_REQUEST_MESSAGE else as_int(p[0])
            built = self.telemetry.build(self.index, msgid)
            if built is None:
                return int(M.MAV_RESULT_DENIED)
            after.append(built)
            return ok
        self.counters["unsupported_command"] += 1
        return int(M.MAV_RESULT_UNSUPPORTED)

    def _arm(self, now_s: float, force: bool) -> int:
        if self.armed:
            return int(M.MAV_RESULT_ACCEPTED)
        if not force:
            behaviour = self.behaviour
            if behaviour in (Behaviour.RTL, Behaviour.LAND):
                return self._refuse("Arming denied: not in a mode that supports arming")
            if behaviour is Behaviour.MISSION and not self._mission_items():
                return self._refuse("Arming denied: no valid mission")
            if (
                behaviour is Behaviour.EXTERNAL
                and self.flavour.entry_needs_setpoints
                and not self.offboard_alive(now_s)
            ):
                return self._refuse("Arming denied: offboard signal lost")
            if self.fleet.battery_fraction[self.index] < 0.07:
                return self._refuse("Arming denied: battery critically low")
        self.armed = True
        self.fleet.armed[self.index] = True
        self._flew = self.in_air()
        self._ground_since_s = now_s
        self._enter_behaviour(now_s)
        return int(M.MAV_RESULT_ACCEPTED)

    def _disarm(self, force: bool) -> int:
        if not self.armed:
            return int(M.MAV_RESULT_ACCEPTED)
        if self.in_air() and not force:
            return self._refuse("Disarming denied: not landed")
        self.armed = False
        self.fleet.armed[self.index] = False
        self._taken_off = False
        self.guidance.activity = "idle"
        self.fleet.set_guidance(self.index)
        return int(M.MAV_RESULT_ACCEPTED)

    def _takeoff(self, alt: float, now_s: float) -> int:
        if not self.armed:
            return self._refuse("Takeoff denied: disarmed")
        allowed = self.flavour.takeoff_modes
        if allowed is not None and self.mode.name not in allowed:
            return self._refuse(f"Takeoff denied in {self.mode.name}")
        target = self.flavour.takeoff_alt_amsl_m(alt, self.home_alt_m, self.tuning)
        if self.guidance.activity == "takeoff":
            return int(M.MAV_RESULT_ACCEPTED)  # a retry of the running takeoff
        mode = self.flavour.role("takeoff")
        if mode is not None:
            self.mode = mode
        self.guidance.takeoff(target)
        return int(M.MAV_RESULT_ACCEPTED)

    def _reposition(
        self, p: list[float], *, lat: float, lon: float, alt: float, frame: int, now_s: float
    ) -> int:
        if not (self.armed and self.in_air()):
            return self._refuse("Reposition denied: not flying")
        here = self.fleet.position_ned_m[self.index].copy()
        target = here.copy()
        if math.isfinite(lat) and math.isfinite(lon):
            north, east = self.origin.to_local(np.array(lat), np.array(lon))
            target[0], target[1] = float(north), float(east)
        if math.isfinite(alt):
            relative = frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            target[2] = self.home_ned_m[2] - alt if relative else self.guidance.alt_to_z(alt)
        role = "external" if self.flavour.name == "ardupilot" else "hold"
        mode = self.flavour.role(role)
        assert mode is not None
        self.mode = mode
        self.guidance.hold(target, math.radians(p[3]) if math.isfinite(p[3]) else None)
        if role == "external":
            self.guidance.activity = "external"
        if p[0] > 0:
            self.fleet.max_xy_m_s[self.index] = min(p[0], self.tuning.xy_vel_max_m_s)
        return int(M.MAV_RESULT_ACCEPTED)

    # -- modes ---------------------------------------------------------------------------------------
    def _set_mode(self, mode: ModeDef, now_s: float) -> bool:
        if mode == self.mode:
            return True
        if (
            mode.behaviour is Behaviour.EXTERNAL
            and self.flavour.entry_needs_setpoints
            and not self.offboard_alive(now_s)
        ):
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not possible")
            self.counters["refused_mode"] += 1
            return False
        if mode.behaviour is Behaviour.MISSION and not self._mission_items():
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Mission mode denied: no mission")
            self.counters["refused_mode"] += 1
            return False
        if self.behaviour is Behaviour.MISSION and self.mission_state == M.MISSION_STATE_ACTIVE:
            self.mission_state = int(M.MISSION_STATE_PAUSED)
        self.mode = mode
        self._enter_behaviour(now_s)
        return True

    def _enter_behaviour(self, now_s: float) -> None:
        behaviour = self.behaviour
        g = self.guidance
        if not self.armed:
            g.idle()
            return
        if behaviour is Behaviour.TAKEOFF:
            if self.in_air():
                self._on_takeoff_done()
            else:
                g.takeoff(self.home_alt_m + self.tuning.takeoff_alt_m)
        elif behaviour is Behaviour.MISSION:
            items = self._mission_items()
            offset = 1 if self.flavour.mission_item0_is_home else 0
            if self.mission_state == M.MISSION_STATE_COMPLETE:
                self.missions.current_seq = offset
            start = max(self.missions.current_seq - offset, 0)
            self.mission_state = int(M.MISSION_STATE_ACTIVE)
            g.mission(items, min(start, len(items) - 1))
            self._send_mission_current()
        elif behaviour is Behaviour.RTL:
            g.rtl() if self.in_air() else g.land()
        elif behaviour is Behaviour.LAND:
            g.land()
        elif behaviour is Behaviour.EXTERNAL:
            g.external()
            if self._setpoint is not None and self.offboard_alive(now_s):
                self._apply_setpoint()
        else:
            g.hold()

    def _on_takeoff_done(self) -> None:
        self._taken_off = True
        after = self.flavour.role("after_takeoff")
        if after is not None:
            self.mode = after
            self.guidance.hold_at_takeoff_altitude()
        else:
            self.guidance.external()
            self.guidance.hold_at_takeoff_altitude()
            self.guidance.activity = "external"

    def _failsafe(self, now_s: float) -> None:
        action = self.tuning.offboard_loss_action
        self.statustext(M.MAV_SEVERITY_CRITICAL, "Failsafe activated: offboard signal lost")
        self.counters["offboard_loss_failsafe"] += 1
        if action in (6, 7):
            self._disarm(True)
            return
        mode = self.flavour.role(FAILSAFE_ROLES.get(action, "hold"))
        hold = self.flavour.role("hold")
        assert hold is not None
        self.mode = mode if mode is not None else hold
        self._enter_behaviour(now_s)

    # -- setpoints -----------------------------------------------------------------------------------
    def _on_setpoint(self, msg: Any, now_s: float) -> None:
        decoded = decode_setpoint(
            msg, self.flavour, float(self.fleet.yaw_rad[self.index]), self.fleet.position_ned_m[self.index]
        )
        if isinstance(decoded, str):
            self.counters[decoded] += 1
            if decoded == "unsupported_frame" and self.counters[decoded] == 1:
                self.statustext(M.MAV_SEVERITY_WARNING, f"offboard: frame {msg.coordinate_frame} unsupported")
            return
        self._setpoint = decoded
        self._setpoint_s = now_s
        if decoded.has_motion:
            self._motion_s = now_s
        if (
            self.behaviour is Behaviour.EXTERNAL
            and self.armed
            and self.guidance.activity == "external"
            and (self.flavour.entry_needs_setpoints or self._taken_off or self.in_air())
        ):
            self._apply_setpoint()

    def _apply_setpoint(self) -> None:
        sp = self._setpoint
        assert sp is not None
        self.fleet.set_limits(
            self.index, self.tuning, self.tuning.xy_vel_max_m_s, acc_xy_m_s2=self.tuning.acc_xy_max_m_s2
        )
        self.fleet.set_guidance(
            self.index,
            sp.position_ned_m,
            sp.velocity_ned_m_s,
            sp.acceleration_ned_m_s2,
            yaw_sp=sp.yaw_rad,
            yaw_rate_sp=sp.yaw_rate_rad_s,
        )

    # -- params --------------------------------------------------------------------------------------
    def _on_param(self, msg: Any, kind: str, link: int) -> None:
        answer = param_protocol(self.params, msg, kind)
        for reply in answer.replies:
            self._send(reply, link)
        if answer.problem:
            self.counters[answer.problem] += 1
            if answer.problem == "unknown_param" and kind == "PARAM_SET":
                self.statustext(M.MAV_SEVERITY_WARNING, f"unknown parameter {msg.param_id}")
        if answer.changed is not None:
            self.tuning = self.flavour.tuning(self.params)
            self.guidance.tuning = self.tuning
            self._send(answer.changed)  # PX4 echoes a PARAM_SET on every link

    # -- mission -------------------------------------------------------------------------------------
    def _after_mission_change(self) -> None:
        if not self._mission_items():
            self.mission_state = int(M.MISSION_STATE_NO_MISSION)
        elif self.mission_state in (
            M.MISSION_STATE_NO_MISSION,
            M.MISSION_STATE_UNKNOWN,
        ) or self.missions.version != getattr(self, "_seen_version", -1):
            self.mission_state = int(M.MISSION_STATE_NOT_STARTED)
            if self.flavour.mission_item0_is_home:
                self.missions.current_seq = 1
        self._seen_version = self.missions.version

    def _set_current(self, seq: int, now_s: float) -> bool:
        if not 0 <= seq < len(self.missions.mission):
            self.statustext(M.MAV_SEVERITY_WARNING, f"mission item {seq} does not exist")
            return False
        self.missions.current_seq = seq
        if self.behaviour is Behaviour.MISSION and self.armed:
            self._enter_behaviour(now_s)
        else:
            self._send_mission_current()
        return True

    def mission_current_message(self) -> Any:
        total = len(self.missions.mission)
        return M.MAVLink_mission_current_message(self.missions.current_seq, total, self.mission_state, 0)

    def _send_mission_current(self) -> None:
        self._send(self.mission_current_message())

    # -- time ----------------------------------------------------------------------------------------
    def step(self, now_s: float) -> None:
        """Advance timers, failsafes and the running activity to sim time ``now_s``."""
        self._check_gcs_link(now_s)
        for event in self.guidance.step(now_s):
            if event.kind == "takeoff_done":
                self._on_takeoff_done()
            elif event.kind == "current":
                self.missions.current_seq = event.seq
                self._send_mission_current()
            elif event.kind == "reached":
                self._send(M.MAVLink_mission_item_reached_message(event.seq))
            elif event.kind == "mission_done":
                self.mission_state = int(M.MISSION_STATE_COMPLETE)
                after = self.flavour.role("after_mission")
                if after is not None and self.in_air():
                    self.mode = after
                    self.guidance.hold_last_target()
                self._send_mission_current()
        if self.armed and self.behaviour is Behaviour.EXTERNAL:
            if self.flavour.entry_needs_setpoints and not self.offboard_alive(now_s):
                self._failsafe(now_s)
            elif (
                now_s - self._motion_s > self.tuning.guided_timeout_s
                and self.guidance.activity == "external"
                and np.isfinite(self.fleet.vel_sp[self.index]).any()
            ):
                self.guidance.external()  # GUIDED velocity timeout: stop and hold
        self._auto_disarm(now_s)

    def _check_gcs_link(self, now_s: float) -> None:
        """NAV_DLL_ACT (PX4) / FS_GCS_ENABLE (ArduPilot): act once when GCS heartbeats stop in flight."""
        t = self.tuning
        if self._gcs_seen_s is None or t.gcs_loss_action == 0 or now_s - self._gcs_seen_s <= t.gcs_loss_s:
            return
        self._gcs_seen_s = None  # one action per loss; a new heartbeat re-arms the check
        if not (self.armed and self.in_air()):
            return
        self.statustext(M.MAV_SEVERITY_CRITICAL, "Failsafe activated: no connection to the ground station")
        self.counters["gcs_loss_failsafe"] += 1
        role = {1: "hold", 2: "rtl", 3: "land"}.get(t.gcs_loss_action)
        if role is None:
            self._disarm(True)  # terminate / disarm
            return
        mode = self.flavour.role(role)
        assert mode is not None
        self.mode = mode
        self._enter_behaviour(now_s)

    def _auto_disarm(self, now_s: float) -> None:
        if not self.armed:
            return
        if self.in_air() or self.guidance.activity == "takeoff":
            self._flew = self._flew or self.in_air()
            self._ground_since_s = None
            return
        if self._ground_since_s is None:
            self._ground_since_s = now_s
        limit = self.tuning.disarm_land_s if self._flew else self.tuning.disarm_preflight_s
        if limit > 0 and now_s - self._ground_since_s >= limit:
            self._disarm(False)
            self.statustext(
                M.MAV_SEVERITY_INFO,
                "Disarmed by auto preflight disarming" if not self._flew else "Landing detected, disarmed",
            )
