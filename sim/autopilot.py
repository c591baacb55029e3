"""The PX4-like (or ArduPilot-like) autopilot of one simulated vehicle, fed decoded MAVLink messages.

Sans-I/O: ``handle(msg, link, now_s)`` and ``step(now_s)`` append the messages to send to ``outbox`` as
``(message, link)`` pairs (``link = None`` means every link of this vehicle); the sim clock is passed in.
``Autopilot`` is the coordinator: it filters targets and routes each message to its concern —
``commands`` (COMMAND_LONG/INT, with ``arming``), ``modes`` (SET_MODE, offboard setpoints, mission
progress), the mission protocol (``mission``), the parameter protocol (``params``), FTP, TIMESYNC and
PING — and on each clock step runs the guidance and the ``failsafes``. The state all of them share is
``vehicle.VehicleState``. Anything ignored or refused is counted in ``counters``.
"""

from __future__ import annotations

from typing import Any

from . import failsafes, modes
from .commands import on_command
from .fence import FenceMonitor
from .ftp import ftp_reply
from .mission import PROTOCOL_MESSAGES
from .params import param_protocol
from .vehicle import VehicleState
from .wire import mavlink

M = mavlink


class Autopilot(VehicleState):
    """Vehicle ``index`` (sysid ``1 + index`` unless given), flying point mass ``index`` of ``fleet``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.fence = FenceMonitor()  # the uploaded geofence, enforced (fence.py)

    def handle(self, msg: Any, link: int, now_s: float) -> None:
        """Process one decoded message that arrived on ``link``."""
        kind = msg.get_type()
        target = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        if kind == "HEARTBEAT":
            if msg.type == M.MAV_TYPE_GCS:
                self.gcs_seen_s = now_s
            return
        if kind == "BAD_DATA":
            return
        if target not in (0, self.sysid) or component not in (0, 1):
            self.counters["wrong_target"] += 1
            return
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            on_command(self, msg, peer, link, now_s)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            modes.on_setpoint(self, msg, now_s)
        elif kind in PROTOCOL_MESSAGES:
            for reply, out_link in self.missions.handle(msg, peer, link, self.home_item()):
                self.send(reply, out_link)
            modes.after_mission_change(self)
        elif kind == "MISSION_SET_CURRENT":
            modes.set_current(self, int(msg.seq), now_s)
        elif kind in ("PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "PARAM_SET"):
            self._on_param(msg, kind, link)
        elif kind == "SET_MODE":
            self._on_set_mode(msg, now_s)
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:
                self.send(M.MAVLink_timesync_message(int(now_s * 1e9), msg.ts1), link)
        elif kind == "PING":
            if msg.target_system == 0:
                self.send(M.MAVLink_ping_message(msg.time_usec, msg.seq, peer[0], peer[1]), link)
        elif kind == "FILE_TRANSFER_PROTOCOL":
            reply = ftp_reply(msg, peer)
            if reply is None:
                self.counters["ignored_file_transfer_protocol"] += 1
            else:
                self.send(reply, link)
        else:
            # one counter for every id the dialect does not know (pymavlink names them UNKNOWN_<id>)
            unknown = kind.startswith("UNKNOWN")
            self.counters["ignored_unknown_message" if unknown else "ignored_" + kind.lower()] += 1

    def _on_set_mode(self, msg: Any, now_s: float) -> None:
        custom = int(msg.custom_mode)
        mode = (
            self.flavour.from_custom(custom)
            if self.flavour.name != "px4"
            else self.flavour.from_set_mode((custom >> 16) & 0xFF, (custom >> 24) & 0xFF)
        )
        if mode is None:
            self.counters["unknown_mode"] += 1
        else:
            modes.set_mode(self, mode, now_s)  # no COMMAND_ACK for SET_MODE; refusals are counted inside

    def _on_param(self, msg: Any, kind: str, link: int) -> None:
        answer = param_protocol(self.params, msg, kind)
        for reply in answer.replies:
            self.send(reply, link)
        if answer.problem:
            self.counters[answer.problem] += 1
            if answer.problem == "unknown_param" and kind == "PARAM_SET":
                self.statustext(M.MAV_SEVERITY_WARNING, f"unknown parameter {msg.param_id}")
        if answer.changed is not None:
            self.retune()
            self.send(answer.changed)  # PX4 echoes a PARAM_SET on every link

    def retune(self) -> None:
        """Re-read the tuning after a parameter changed (PARAM_SET, or ``--param`` at start)."""
        self.tuning = self.flavour.tuning(self.params, self.dynamics)
        self.guidance.tuning = self.tuning

    def step(self, now_s: float) -> None:
        """Advance timers, failsafes and the running activity to sim time ``now_s``."""
        failsafes.check_gcs_link(self, now_s)
        for event in self.guidance.step(now_s):
            if event.kind == "takeoff_done":
                modes.on_takeoff_done(self)
            elif event.kind == "current":
                self.missions.current_seq = event.seq
                self.send_mission_current()
            elif event.kind == "reached":
                self.send(M.MAVLink_mission_item_reached_message(event.seq))
            elif event.kind == "mission_done":
                self.mission_state = int(M.MISSION_STATE_COMPLETE)
                after = self.flavour.role("after_mission")
                if after is not None and self.in_air():
                    self.mode = after
                    self.guidance.hold_last_target()
                self.send_mission_current()
        self.fence.check(self, now_s)
        failsafes.check_offboard(self, now_s)
        failsafes.auto_disarm(self, now_s)
