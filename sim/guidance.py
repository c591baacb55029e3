"""What one vehicle's autopilot is doing right now (hold, takeoff, land, return, mission, external), as
setpoints written into the shared point-mass fleet, plus the events that end or advance an activity.

The autopilot state machine decides *which* activity runs (from modes, commands and failsafes); this
module knows *how* to fly it. Setpoints are written only when an activity (or mission leg) changes, so
the per-tick cost per vehicle is a few comparisons. Altitudes: local NED z = -(altitude AMSL - origin
altitude); mission coordinates are projected with the shared origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .dynamics import FloatArray, PointMassFleet
from .flavour import Tuning
from .geo import GeoOrigin
from .mission import GLOBAL_FRAMES, RELATIVE_FRAMES, Item
from .wire import mavlink

TAKEOFF_ACCEPT_M = 0.3
ALT_ACCEPT_M = 1.0
LANDED_CONFIRM_S = 0.5


@dataclass(frozen=True, slots=True)
class Event:
    """Something the autopilot reacts to: kind in {takeoff_done, landed, current, reached, mission_done}."""

    kind: str
    seq: int = -1


class Guidance:
    """Activity executor for vehicle ``index`` of ``fleet``."""

    def __init__(
        self, index: int, fleet: PointMassFleet, origin: GeoOrigin, home_ned_m: np.ndarray, tuning: Tuning
    ) -> None:
        self.i = index
        self.fleet = fleet
        self.origin = origin
        self.home_ned_m = np.array(home_ned_m, dtype=np.float64)
        self.tuning = tuning
        self.activity = "idle"
        self._target_z = 0.0
        self._phase = ""
        self._rtl_phase = ""
        self._landed_since: float | None = None
        self._items: list[Item] = []
        self._k = 0
        self._leg_ready = False
        self._hold_until: float | None = None
        self._mission_speed: float | None = None
        self.mission_paused = False

    # -- state helpers -------------------------------------------------------------------------------
    @property
    def position(self) -> FloatArray:
        row: FloatArray = self.fleet.position_ned_m[self.i]
        return row

    def in_air(self) -> bool:
        return not bool(self.fleet.on_ground[self.i])

    def alt_to_z(self, alt_amsl_m: float) -> float:
        return -(alt_amsl_m - self.origin.alt_m)

    def _limits(self, xy_speed: float | None = None, up: float | None = None) -> None:
        speed = self.tuning.xy_cruise_m_s if xy_speed is None else xy_speed
        self.fleet.set_limits(self.i, self.tuning, speed, up)

    # -- activities ----------------------------------------------------------------------------------
    def idle(self) -> None:
        self.activity = "idle"
        self.fleet.set_guidance(self.i, pos_sp=self.position.copy(), yaw_sp=float(self.fleet.yaw_rad[self.i]))

    def stop_point(self) -> FloatArray:
        """Where the vehicle comes to rest braking straight ahead from its current velocity v: here plus
        v / k_p, the point where the position loop's demand equals v, so the cascade decelerates from
        there without reversing (a hold at the current position would overshoot and fly back; PX4's
        navigator and ArduPilot's loiter hold at a braking stop point too)."""
        here = self.position.copy()
        here[:2] += self.fleet.velocity_ned_m_s[self.i, :2] / max(self.tuning.kp_xy, 0.1)
        return here

    def hold(self, at_ned_m: np.ndarray | None = None, yaw_rad: float | None = None) -> None:
        self.activity = "hold"
        self.mission_paused = False
        here = self.stop_point() if self.in_air() else self.position.copy()
        target = here if at_ned_m is None else np.array(at_ned_m, dtype=np.float64)
        if not self.in_air() and at_ned_m is None:
            target[2] = 0.0
        yaw = float(self.fleet.yaw_rad[self.i]) if yaw_rad is None else yaw_rad
        self._limits()
        self.fleet.set_guidance(self.i, pos_sp=target, yaw_sp=yaw)

    def takeoff(self, alt_amsl_m: float) -> None:
        self.activity = "takeoff"
        self._climb_to(min(self.alt_to_z(alt_amsl_m), -1.0))

    def _climb_to(self, z_m: float) -> None:
        """Climb straight up to local z at the takeoff speed, keeping the heading."""
        self._target_z = z_m
        here = self.position
        self._limits(up=self.tuning.takeoff_speed_m_s)
        self.fleet.set_guidance(
            self.i, pos_sp=np.array([here[0], here[1], z_m]), yaw_sp=float(self.fleet.yaw_rad[self.i])
        )

    def hold_at_takeoff_altitude(self) -> None:
        """After a takeoff: hold here at the takeoff target altitude (not where the acceptance fired)."""
        here = self.position.copy()
        here[2] = self._target_z
        self.hold(here)

    def hold_last_target(self) -> None:
        """Hold at the position setpoint being flown (e.g. the last waypoint), or here if there is none."""
        target = self.fleet.pos_sp[self.i].copy()
        self.hold(target if np.isfinite(target).all() else None)

    def land(self, at_ne_m: tuple[float, float] | None = None) -> None:
        self.activity = "land"
        self._landed_since = None
        here = self.position
        north, east = (here[0], here[1]) if at_ne_m is None else at_ne_m
        self._limits()
        self.fleet.set_guidance(
            self.i,
            pos_sp=np.array([north, east, np.nan]),
            vel_sp=np.array([np.nan, np.nan, self.tuning.land_speed_m_s]),
            yaw_sp=float(self.fleet.yaw_rad[self.i]),
        )

    def rtl(self) -> None:
        self.activity = "rtl"
        self._rtl_phase = "climb"
        return_z = min(self.position[2], self.home_ned_m[2] - self.tuning.rtl_alt_m)
        self._target_z = return_z
        here = self.position
        self._limits()
        self.fleet.set_guidance(
            self.i, pos_sp=np.array([here[0], here[1], return_z]), yaw_sp=float(self.fleet.yaw_rad[self.i])
        )

    def external(self) -> None:
        """Setpoints come from outside (OFFBOARD/GUIDED); until one arrives, hold here."""
        self.hold()
        self.activity = "external"
        self._limits(xy_speed=self.tuning.xy_vel_max_m_s)
        self.fleet.max_acc_xy_m_s2[self.i] = self.tuning.acc_xy_max_m_s2

    def mission(self, items: list[Item], start_index: int) -> None:
        """Fly `items` from `start_index`, at the speed the last DO_CHANGE_SPEED before it set (PX4 replays
        the speed changes it skipped when a mission resumes, ArduPilot keeps it): a mission paused in
        HOLD and continued flies on at its leg's speed, not at the cruise speed."""
        self.activity = "mission"
        self.mission_paused = False
        self._items = items
        self._k = start_index
        self._mission_speed = None
        for item in items[:start_index]:
            self._apply_speed(item)
        self._start_leg()

    def _apply_speed(self, item: Item) -> None:
        if item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED and item.params[1] > 0:
            self._mission_speed = min(item.params[1], self.tuning.xy_vel_max_m_s)

    def pause_mission(self) -> bool:
        """DO_PAUSE_CONTINUE 0: brake to a stop and hold there, still in the mission (False: none runs)."""
        if self.activity != "mission" or self._k >= len(self._items):
            return False
        if not self.mission_paused:
            self.mission_paused = True
            yaw = float(self.fleet.yaw_rad[self.i])
            self.fleet.set_guidance(self.i, pos_sp=self.stop_point(), yaw_sp=yaw)
        return True

    def continue_mission(self) -> bool:
        """DO_PAUSE_CONTINUE 1: fly on toward the current item (False: no mission runs)."""
        if self.activity != "mission" or self._k >= len(self._items):
            return False
        if self.mission_paused:
            self.mission_paused = False
            self._start_leg()
        return True

    # -- mission legs --------------------------------------------------------------------------------
    @property
    def mission_index(self) -> int:
        return self._k

    def _item_target(self, item: Item) -> np.ndarray:
        here = self.position
        if item.frame not in GLOBAL_FRAMES:
            return here.copy()
        if item.x == 0 and item.y == 0:
            north, east = float(here[0]), float(here[1])
        else:
            n_arr, e_arr = self.origin.to_local(np.array(item.x / 1e7), np.array(item.y / 1e7))
            north, east = float(n_arr), float(e_arr)
        if math.isnan(item.z):
            z = float(here[2])
        elif item.frame in RELATIVE_FRAMES:
            z = float(self.home_ned_m[2]) - item.z
        else:
            z = self.alt_to_z(item.z)
        return np.array([north, east, z])

    def _start_leg(self) -> None:
        self._hold_until = None
        self._leg_ready = False
        if self._k >= len(self._items):
            return
        item = self._items[self._k]
        cmd = item.command
        speed = self._mission_speed
        if cmd in (
            mavlink.MAV_CMD_NAV_WAYPOINT,
            mavlink.MAV_CMD_NAV_LOITER_TIME,
            mavlink.MAV_CMD_NAV_LOITER_UNLIM,
        ):
            target = self._item_target(item)
            if not self.in_air() and target[2] < -0.5:
                self._phase = "preclimb"
                self._climb_to(float(min(target[2], -self.tuning.takeoff_alt_m)))
                return
            self._phase = "fly"
            delta = target - self.position
            yaw = item.params[3]
            if math.isnan(yaw):
                yaw_rad = (
                    math.atan2(delta[1], delta[0])
                    if math.hypot(delta[0], delta[1]) > 1.0
                    else float(self.fleet.yaw_rad[self.i])
                )
            else:
                yaw_rad = math.radians(yaw)
            self._limits(xy_speed=speed)
            self.fleet.set_guidance(self.i, pos_sp=target, yaw_sp=yaw_rad)
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            self._phase = "takeoff"
            self._climb_to(float(min(self._item_target(item)[2], -1.0)))
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            target = self._item_target(item)
            self._phase = "land_approach"
            self._limits(xy_speed=speed)
            self.fleet.set_guidance(
                self.i,
                pos_sp=np.array([target[0], target[1], self.position[2]]),
                yaw_sp=float(self.fleet.yaw_rad[self.i]),
            )
        elif cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.rtl()
            self.activity = "mission"
            self._phase = "rtl"
        elif cmd == mavlink.MAV_CMD_NAV_DELAY:
            self._phase = "delay"
            self.hold()
            self.activity = "mission"
        else:
            self._phase = "do"

    def _mission_step(self, now_s: float) -> list[Event]:
        if self._k >= len(self._items) or self.mission_paused:
            return []
        item = self._items[self._k]
        pos = self.position
        done = False
        if self._phase == "preclimb":
            if abs(pos[2] - self._target_z) < TAKEOFF_ACCEPT_M:
                self._start_leg()
                if self._phase == "preclimb":  # target still below the ground: fly it anyway
                    self._phase = "fly"
        elif self._phase == "fly":
            sp = self.fleet.pos_sp[self.i]
            radius = item.params[1] if item.params[1] > 0 else self.tuning.acceptance_radius_m
            if (
                not self._leg_ready
                and math.hypot(sp[0] - pos[0], sp[1] - pos[1]) <= radius
                and abs(sp[2] - pos[2]) <= max(ALT_ACCEPT_M, 0.0)
            ):
                self._leg_ready = True
                hold_s = item.params[0] if item.command != mavlink.MAV_CMD_NAV_LOITER_UNLIM else math.inf
                self._hold_until = now_s + max(hold_s, 0.0)
            done = self._leg_ready and self._hold_until is not None and now_s >= self._hold_until
        elif self._phase == "takeoff":
            done = abs(pos[2] - self._target_z) < TAKEOFF_ACCEPT_M
        elif self._phase == "land_approach":
            sp = self.fleet.pos_sp[self.i]
            if math.hypot(sp[0] - pos[0], sp[1] - pos[1]) <= self.tuning.acceptance_radius_m * 0.5:
                self.land((float(sp[0]), float(sp[1])))
                self.activity = "mission"
                self._phase = "landing"
        elif self._phase in ("landing", "rtl"):
            events = self._rtl_step(now_s) if self._phase == "rtl" else self._land_step(now_s)
            done = any(e.kind == "landed" for e in events)
        elif self._phase == "delay":
            if self._hold_until is None:
                self._hold_until = now_s + max(item.params[0], 0.0)
            done = now_s >= self._hold_until
        else:  # DO_ item: executes at once
            self._apply_speed(item)
            done = True
        if not done:
            return []
        events = [Event("reached", item.seq)]
        self._k += 1
        if self._k >= len(self._items):
            events.append(Event("mission_done"))
            if self.in_air():
                self.hold_last_target()
                self.activity = "mission"
        else:
            self._start_leg()
            events.append(Event("current", self._items[self._k].seq))
        return events

    # -- stepping ------------------------------------------------------------------------------------
    def _land_step(self, now_s: float) -> list[Event]:
        if not bool(self.fleet.on_ground[self.i]):
            self._landed_since = None
            return []
        if self._landed_since is None:
            self._landed_since = now_s
        if now_s - self._landed_since >= LANDED_CONFIRM_S:
            self._landed_since = math.inf
            return [Event("landed")]
        return []

    def _rtl_step(self, now_s: float) -> list[Event]:
        pos = self.position
        if self._rtl_phase == "climb" and abs(pos[2] - self._target_z) < ALT_ACCEPT_M:
            self._rtl_phase = "return"
            home = self.home_ned_m
            self.fleet.set_guidance(
                self.i,
                pos_sp=np.array([home[0], home[1], self._target_z]),
                yaw_sp=math.atan2(home[1] - pos[1], home[0] - pos[0]),
            )
        elif self._rtl_phase == "return":
            home = self.home_ned_m
            if math.hypot(home[0] - pos[0], home[1] - pos[1]) <= self.tuning.acceptance_radius_m * 0.5:
                self._rtl_phase = "land"
                activity = self.activity
                self.land((float(home[0]), float(home[1])))
                self.activity = activity
        elif self._rtl_phase == "land":
            return self._land_step(now_s)
        return []

    def step(self, now_s: float) -> list[Event]:
        """Advance the running activity; returns the events that happened."""
        if self.activity == "takeoff":
            if abs(self.position[2] - self._target_z) < TAKEOFF_ACCEPT_M:
                return [Event("takeoff_done")]
            return []
        if self.activity == "land":
            return self._land_step(now_s)
        if self.activity == "rtl":
            return self._rtl_step(now_s)
        if self.activity == "mission":
            return self._mission_step(now_s)
        return []
