"""The state one simulated autopilot keeps, and the small primitives every concern module uses on it.

``VehicleState`` is shared by ``modes`` (mode switching and behaviour entry), ``arming``, ``commands``
(COMMAND_LONG/INT) and ``failsafes``; ``autopilot.Autopilot`` extends it with the message and clock
entry points. Sans-I/O: replies go to ``outbox`` as ``(message, link)`` pairs, ``link = None`` meaning
every link of this vehicle; the sim clock is always passed in.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any, Protocol

import numpy as np

from .dynamics import PointMassFleet
from .flavour import Behaviour, Dynamics, Flavour, ModeDef
from .geo import GeoOrigin
from .guidance import Guidance
from .mission import MISSION, Item, MissionServer
from .offboard import Setpoint
from .wire import mavlink

OUT = tuple[Any, int | None]
M = mavlink


class TelemetryPort(Protocol):
    """What the autopilot asks of the server's telemetry scheduler (per link stream rates, one-shots)."""

    def set_interval(self, vehicle: int, link: int, msgid: int, interval_us: float) -> bool: ...

    def interval_us(self, vehicle: int, link: int, msgid: int) -> float | None: ...

    def build(self, vehicle: int, msgid: int) -> Any | None: ...


class VehicleState:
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
        dynamics: Dynamics = "ideal",
    ) -> None:
        self.index = index
        self.sysid = 1 + index if sysid is None else sysid
        self.flavour = flavour
        self.fleet = fleet
        self.origin = origin
        self.telemetry = telemetry
        self.params = flavour.new_params(self.sysid)
        self.dynamics = dynamics
        self.tuning = flavour.tuning(self.params, dynamics)
        self.home_ned_m = fleet.position_ned_m[index].copy()
        # where this vehicle's EKF origin (its LOCAL_NED zero) lies in the fleet frame; the server sets it
        self.local_origin_ned_m = np.zeros(3)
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
        self.seen_mission_version = -1
        self.counters: Counter[str] = Counter()
        self.outbox: list[OUT] = []
        self.setpoint: Setpoint | None = None
        self.setpoint_s = -math.inf  # last offboard setpoint of any kind (proof of life)
        self.motion_s = -math.inf  # last velocity/acceleration setpoint (ArduPilot GUID_TIMEOUT)
        self.ground_since_s: float | None = None  # on the ground and armed since (auto-disarm)
        self.flew = False  # has flown since arming: the landing rather than the preflight disarm timer
        self.taken_off = False  # ArduPilot GUIDED: setpoints act only after takeoff
        self.gcs_seen_s: float | None = None  # last GCS HEARTBEAT (data-link loss failsafe)
        fleet.set_limits(index, self.tuning, self.tuning.xy_cruise_m_s)
        self.guidance.idle()

    def send(self, msg: Any, link: int | None = None) -> None:
        self.outbox.append((msg, link))

    def statustext(self, severity: int, text: str) -> None:
        self.send(M.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0))

    def refuse(self, text: str) -> int:
        """Say why a command is refused and return the flavour's refusal result for its ACK."""
        self.statustext(M.MAV_SEVERITY_CRITICAL, text)
        self.counters["refused_command"] += 1
        return int(self.flavour.refused)

    def role(self, name: str) -> ModeDef:
        """The flavour's mode for a role every flavour has (land, rtl, hold, mission, ...)."""
        mode = self.flavour.role(name)
        assert mode is not None, f"{self.flavour.name} has no {name} mode"
        return mode

    @property
    def behaviour(self) -> Behaviour:
        return self.mode.behaviour

    def in_air(self) -> bool:
        return self.guidance.in_air()

    def offboard_alive(self, now_s: float) -> bool:
        return now_s - self.setpoint_s <= self.tuning.offboard_loss_s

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

    def mission_items(self) -> list[Item]:
        """The uploaded mission without ArduPilot's home item 0."""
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

    def mission_current_message(self) -> Any:
        total = len(self.missions.mission)
        return M.MAVLink_mission_current_message(self.missions.current_seq, total, self.mission_state, 0)

    def send_mission_current(self) -> None:
        self.send(self.mission_current_message())
