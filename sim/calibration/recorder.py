"""Fly the standard programme on one real vehicle over pymavlink and record a trace.

The autopilot is told by its HEARTBEAT: a PX4 vehicle takes off in OFFBOARD (setpoints streamed before
the mode is asked for), an ArduCopter one in GUIDED (arm, then NAV_TAKEOFF, since GUIDED setpoints do
not lift a landed copter). Either settles at a hover point above where it stands, flies the programme
with setpoints at `programme.RATE_HZ` in that same mode, then lands (its flavour's land mode).
Every time is the vehicle's: a setpoint is stamped with the vehicle time of the latest LOCAL_POSITION_NED
plus the host time elapsed since it came, and the programme itself advances on that clock, so a loaded
host delays packets but does not stretch the programme.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from pymavlink import mavutil

from ..dynamics import FloatArray
from ..flavour import Flavour, ModeDef, flavour_named
from ..wire import mavlink
from .programme import DURATION_S, POSITION_MASK, RATE_HZ, Command, command_at
from .trace import Trace

FLAVOURS = {mavlink.MAV_AUTOPILOT_PX4: "px4", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot"}
CLIMBED = 0.9  # an ArduCopter take-off has climbed when 90 % of the altitude is reached
STATE_INTERVAL_US = 20_000  # LOCAL_POSITION_NED at 50 Hz
SETTLE_M, SETTLE_M_S, SETTLE_S = 0.3, 0.2, 1.0
PRE_ROLL_S = 0.5  # states kept from before the programme starts (the replay's initial condition)


class RecordError(RuntimeError):
    """The vehicle did not do what the recording needs (named step and timeout)."""


class Recorder:
    """One pymavlink connection to one vehicle, with its clock and the samples seen."""

    def __init__(self, conn: Any, flavour: Flavour) -> None:
        self.conn = conn
        self.flavour = flavour
        self._boot_s = float("nan")
        self._boot_host_s = 0.0
        self.position: FloatArray = np.full(3, np.nan)
        self.velocity: FloatArray = np.full(3, np.nan)
        self.armed = False
        self.custom_mode = 0
        self.states: list[list[float]] = []
        self._recording_from: float | None = None
        self._last_heartbeat = 0.0

    # -- link ----------------------------------------------------------------------------------------
    def vehicle_now(self) -> float:
        """The vehicle's time (s since boot) now: its latest stamp plus the host time since it came."""
        return self._boot_s + (time.monotonic() - self._boot_host_s)

    def poll(self) -> None:
        """Read every pending message; keep LOCAL_POSITION_NED samples while recording."""
        now = time.monotonic()
        if now - self._last_heartbeat >= 1.0:
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self._last_heartbeat = now
        while (msg := self.conn.recv_match(blocking=False)) is not None:
            kind = msg.get_type()
            if kind == "LOCAL_POSITION_NED":
                self._boot_s, self._boot_host_s = msg.time_boot_ms / 1000.0, time.monotonic()
                self.position = np.array([msg.x, msg.y, msg.z])
                self.velocity = np.array([msg.vx, msg.vy, msg.vz])
                if self._recording_from is not None:
                    self.states.append([self._boot_s - self._recording_from, *self.position, *self.velocity])
            elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1 and msg.type != mavlink.MAV_TYPE_GCS:
                self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                self.custom_mode = int(msg.custom_mode)

    def wait(self, what: str, timeout_s: float, done: Any) -> None:
        """Poll until done() is true; RecordError naming `what` after timeout_s."""
        end = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > end:
                raise RecordError(f"timed out after {timeout_s:g} s waiting for {what}")
            self.poll()
            time.sleep(0.01)

    def command(self, command: int, *params: float) -> None:
        p = [*params, *[0.0] * (7 - len(params))]
        self.conn.mav.command_long_send(self.conn.target_system, 1, command, 0, *p)

    def set_mode(self, role: str) -> None:
        """DO_SET_MODE to the flavour's mode for `role` (PX4: main and sub mode; ArduPilot: the number)."""
        word = self._mode(role).custom_mode
        main, sub = ((word >> 16) & 0xFF, (word >> 24) & 0xFF) if self.flavour.name == "px4" else (word, 0)
        self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def in_mode(self, role: str) -> bool:
        return self.custom_mode == self._mode(role).custom_mode

    def _mode(self, role: str) -> ModeDef:
        mode = self.flavour.role(role)
        if mode is None:  # pragma: no cover - both flavours have every role used here
            raise RecordError(f"the {self.flavour.name} flavour has no {role} mode")
        return mode

    def send(self, cmd: Command) -> None:
        p, v = cmd.position_ned_m, cmd.velocity_ned_m_s
        self.conn.mav.set_position_target_local_ned_send(
            int(self.vehicle_now() * 1000) & 0xFFFFFFFF, self.conn.target_system, 1,
            mavlink.MAV_FRAME_LOCAL_NED, cmd.mask, *p, *v, 0.0, 0.0, 0.0, 0.0, 0.0)

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET (REAL32) until the PARAM_VALUE echo carries the value."""
        for _ in range(5):
            self.conn.mav.param_set_send(self.conn.target_system, 1, name.encode(), value,
                                         mavlink.MAV_PARAM_TYPE_REAL32)
            echo = self.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0)
            while echo is not None and echo.param_id != name:
                echo = self.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0)
            if echo is not None and abs(echo.param_value - value) <= 1e-4 * max(1.0, abs(value)):
                return
        raise RecordError(f"parameter {name} = {value:g} was not accepted")

    # -- the flight ----------------------------------------------------------------------------------
    def stream_until(self, cmd: Command, seconds: float, done: Any = None) -> None:
        """Send `cmd` at RATE_HZ for `seconds` (or until done())."""
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (done is not None and done()):
            self.send(cmd)
            self.poll()
            time.sleep(1.0 / RATE_HZ)

    def take_off(self, altitude_m: float, timeout_s: float) -> FloatArray:
        """Take off to altitude_m above here in the external-setpoint mode; the settled hover point."""
        self.wait("LOCAL_POSITION_NED", timeout_s, lambda: np.isfinite(self.position).all())
        target: FloatArray = self.position + np.array([0.0, 0.0, -altitude_m])
        hover = Command(POSITION_MASK, target, np.zeros(3))
        if self.flavour.entry_needs_setpoints:  # PX4: OFFBOARD needs a setpoint stream before entry
            self.stream_until(hover, 1.0)
        end = time.monotonic() + timeout_s
        while not (self.armed and self.in_mode("external")):
            if time.monotonic() > end:
                name = self._mode("external").name
                raise RecordError(f"not armed in {name} after {timeout_s:g} s (arming checks?)")
            self.set_mode("external")
            self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            if self.flavour.entry_needs_setpoints:
                self.stream_until(hover, 1.0)
            else:
                self.wait_s(1.0)
        if not self.flavour.entry_needs_setpoints:  # ArduCopter: NAV_TAKEOFF (metres above home)
            self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m)
            self.wait("the take-off climb", timeout_s,
                      lambda: self.position[2] - target[2] < (1.0 - CLIMBED) * altitude_m)
        settled_since: list[float] = []

        def settled() -> bool:
            still = (np.linalg.norm(self.position - target) < SETTLE_M
                     and np.linalg.norm(self.velocity) < SETTLE_M_S)
            if not still:
                settled_since.clear()
            elif not settled_since:
                settled_since.append(time.monotonic())
            return bool(settled_since) and time.monotonic() - settled_since[0] >= SETTLE_S

        self.stream_until(hover, timeout_s, settled)
        if not settled():
            raise RecordError(f"did not settle at {np.round(target, 2)} within {timeout_s:g} s "
                              f"(at {np.round(self.position, 2)}, {np.round(self.velocity, 2)} m/s)")
        return target

    def fly_programme(self, start_ned_m: FloatArray) -> FloatArray:
        """Fly the programme from start_ned_m; the setpoints sent (t_s, mask, x, y, z, vx, vy, vz)."""
        t0 = self.vehicle_now() + PRE_ROLL_S
        self.states = []
        self._recording_from = t0
        self.stream_until(command_at(0.0, start_ned_m), PRE_ROLL_S)  # hover samples before t = 0
        sent: list[list[float]] = []
        next_host = time.monotonic()
        while (t := self.vehicle_now() - t0) < DURATION_S:
            cmd = command_at(t, start_ned_m)
            self.send(cmd)
            sent.append([t, cmd.mask, *cmd.position_ned_m, *cmd.velocity_ned_m_s])
            next_host += 1.0 / RATE_HZ
            while time.monotonic() < next_host:
                self.poll()
                time.sleep(0.002)
        self.stream_until(command_at(DURATION_S, start_ned_m), 1.0)
        self._recording_from = None
        out: FloatArray = np.array(sent, dtype=np.float64)
        return out

    def wait_s(self, seconds: float) -> None:
        """Keep polling (and sending heartbeats) for `seconds`."""
        end = time.monotonic() + seconds
        self.wait(f"{seconds:g} s", seconds + 1.0, lambda: time.monotonic() >= end)

    def land(self, timeout_s: float) -> None:
        self.set_mode("land")
        self.wait("the landing (disarm)", timeout_s, lambda: not self.armed)


def record(connect: str, params: dict[str, float], meta: dict[str, str], *, altitude_m: float = 5.0,
           timeout_s: float = 60.0) -> Trace:
    """Set `params`, take off, fly the programme, land; the trace (meta gets flavour and programme)."""
    conn: Any = mavutil.mavlink_connection(connect, source_system=255, source_component=190)
    beat = conn.wait_heartbeat(timeout=timeout_s)
    if beat is None or not conn.target_system:
        raise RecordError(f"no HEARTBEAT on {connect} within {timeout_s:g} s")
    if beat.autopilot not in FLAVOURS:
        raise RecordError(f"HEARTBEAT on {connect}: autopilot {beat.autopilot} is neither PX4 nor ArduPilot")
    rec = Recorder(conn, flavour_named(FLAVOURS[beat.autopilot]))
    for name, value in params.items():
        rec.set_param(name, value)
    rec.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                STATE_INTERVAL_US)
    setpoints = rec.fly_programme(rec.take_off(altitude_m, timeout_s))
    states = np.array(rec.states)
    rec.land(timeout_s)
    info = {"flavour": rec.flavour.name, "programme": f"steps, ramp, circle; {RATE_HZ:g} Hz setpoints",
            **meta}
    return Trace(info, setpoints, states, dict(params))
