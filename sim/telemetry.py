"""Telemetry: per-link stream schedules (SET_MESSAGE_INTERVAL) and the framing of what is due.

Each link (a row) has a next-due time and an interval per stream; a schedule check is one vectorized
comparison per substep. The three high-rate streams (LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ATTITUDE)
are framed in batches from the fleet arrays (`wire.BatchPacker`); the rest are pymavlink messages built
per vehicle (`messages`). Default rates are PX4 SITL-like (docs/mavlink.md §2.3): 50 Hz positions on
both links. time_boot_ms and SYSTEM_TIME are on sim time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from .dynamics import PointMassFleet
from .geo import GeoOrigin
from .messages import autopilot_version, stream_message
from .vehicle import VehicleState
from .wire import BatchPacker, frame_message, mavlink

M = mavlink
# the periodic streams, in schedule-column order
STREAMS: tuple[str, ...] = (
    "HEARTBEAT",
    "SYS_STATUS",
    "SYSTEM_TIME",
    "GPS_RAW_INT",
    "ATTITUDE",
    "ATTITUDE_QUATERNION",
    "LOCAL_POSITION_NED",
    "GLOBAL_POSITION_INT",
    "MISSION_CURRENT",
    "VFR_HUD",
    "BATTERY_STATUS",
    "HOME_POSITION",
    "EXTENDED_SYS_STATE",
)
# message ids of the streams and of the one-shot answers to REQUEST_MESSAGE
ID = {
    name: getattr(M, f"MAVLINK_MSG_ID_{name}")
    for name in (*STREAMS, "AUTOPILOT_VERSION", "GPS_GLOBAL_ORIGIN", "ESTIMATOR_STATUS")
}
STREAM_OF_ID = {ID[name]: name for name in STREAMS}
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 2.0,
    "SYSTEM_TIME": 1.0,
    "GPS_RAW_INT": 2.0,
    "ATTITUDE": 20.0,
    "ATTITUDE_QUATERNION": 0.0,
    "LOCAL_POSITION_NED": 50.0,
    "GLOBAL_POSITION_INT": 50.0,
    "MISSION_CURRENT": 1.0,
    "VFR_HUD": 4.0,
    "BATTERY_STATUS": 1.0,
    "HOME_POSITION": 0.5,
    "EXTENDED_SYS_STATE": 5.0,
}
STAGGER_S = 1.0  # vehicles' 1 Hz streams spread over the steps of a second, not all in one step
BATCHED = frozenset({"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ATTITUDE"})

IntArray = npt.NDArray[np.int64]


class Telemetry:
    """Stream schedules for every link and message builders for every vehicle."""

    def __init__(self, fleet: PointMassFleet, origin: GeoOrigin, unix_epoch_s: float) -> None:
        self.fleet = fleet
        self.origin = origin
        self.unix_epoch_s = unix_epoch_s
        self.autopilots: Sequence[VehicleState] = []
        self.link_vehicle: list[int] = []
        self.link_sysid = np.zeros(0, dtype=np.int64)
        self.seq = np.zeros(0, dtype=np.int64)  # MAVLink sequence number per link (row)
        self._index = {name: k for k, name in enumerate(STREAMS)}
        self._defaults = np.array([1.0 / r if (r := DEFAULT_RATES_HZ[n]) > 0 else math.inf for n in STREAMS])
        self.interval_s = np.zeros((0, len(STREAMS)))
        self.next_due_s = np.zeros((0, len(STREAMS)))
        self.active = np.zeros(0, dtype=bool)
        self._now = 0.0
        self.link_vehicle_array = np.zeros(0, dtype=np.int64)
        self._all_rows = np.zeros(0, dtype=np.int64)
        self._snap_t = math.nan
        self._home_z_cache = np.zeros(0)
        self._snap: dict[str, npt.NDArray[Any]] = {}
        # each vehicle's EKF origin in the fleet frame (its LOCAL_NED zero); zeros = one shared origin
        self.local_origin_ned_m = np.zeros((fleet.count, 3))
        self._packers = {name: BatchPacker(getattr(M, f"MAVLink_{name.lower()}_message")) for name in BATCHED}

    @property
    def _home_z(self) -> npt.NDArray[np.float64]:
        if len(self._home_z_cache) != len(self.autopilots):
            self._home_z_cache = np.array([ap.home_ned_m[2] for ap in self.autopilots])
        return self._home_z_cache

    # -- links ---------------------------------------------------------------------------------------
    def add_link(self, vehicle: int, sysid: int, now_s: float, active: bool = True) -> int:
        """Register a link of ``vehicle``; returns its row id.

        All streams of a link start at the same phase, so frames due together leave in one datagram; the
        phase differs between vehicles to spread the load over the physics steps.
        """
        row = len(self.link_vehicle)
        self.link_vehicle.append(vehicle)
        self.link_vehicle_array = np.array(self.link_vehicle, dtype=np.int64)
        self._all_rows = np.arange(len(self.link_vehicle))
        self.link_sysid = np.append(self.link_sysid, sysid)
        self.seq = np.append(self.seq, 0)
        phase_s = ((vehicle * 0.618034) % 1.0) * STAGGER_S
        self.interval_s = np.vstack([self.interval_s, self._defaults])
        first = np.where(np.isfinite(self._defaults), now_s + phase_s, math.inf)
        self.next_due_s = np.vstack([self.next_due_s, first])
        self.active = np.append(self.active, active)
        return row

    def set_active(self, row: int, active: bool) -> None:
        self.active[row] = active

    def set_interval(self, vehicle: int, link: int, msgid: int, interval_us: float) -> bool:
        name = STREAM_OF_ID.get(msgid)
        if name is None or not 0 <= link < len(self.link_vehicle) or not math.isfinite(interval_us):
            return False
        k = self._index[name]
        if interval_us < 0:
            interval = math.inf
        elif interval_us == 0:
            interval = float(self._defaults[k])
        else:
            interval = max(interval_us * 1e-6, 1e-3)
        self.interval_s[link, k] = interval
        self.next_due_s[link, k] = self._now if math.isfinite(interval) else math.inf
        return True

    def interval_us(self, vehicle: int, link: int, msgid: int) -> float | None:
        name = STREAM_OF_ID.get(msgid)
        if name is None or not 0 <= link < len(self.link_vehicle):
            return None
        interval = float(self.interval_s[link, self._index[name]])
        return -1.0 if not math.isfinite(interval) else interval * 1e6

    # -- scheduling ----------------------------------------------------------------------------------
    def next_seq(self, row: int) -> int:
        """Take the next sequence number of a link."""
        seq = int(self.seq[row])
        self.seq[row] = (seq + 1) & 0xFF
        return seq

    def frame(self, row: int, msg: Any) -> bytes:
        """Frame a one-off message for a link (its sequence number, its vehicle's sysid)."""
        return frame_message(msg, self.next_seq(row), int(self.link_sysid[row]))

    def due(self, now_s: float) -> list[tuple[int, bytes]]:
        """Frames due at ``now_s`` as (link row, frame) pairs; advances the schedules."""
        self._now = now_s
        due = (self.next_due_s <= now_s) & self.active[:, None]
        if not due.any():
            return []
        # advance every due schedule in one pass (a late one restarts from now instead of bursting)
        nxt = self.next_due_s + self.interval_s
        np.copyto(nxt, now_s + self.interval_s, where=nxt <= now_s)
        np.copyto(self.next_due_s, nxt, where=due)
        out: list[tuple[int, bytes]] = []
        for k in np.flatnonzero(due.any(axis=0)).tolist():
            column = due[:, k]
            rows = self._all_rows if column.all() else np.flatnonzero(column)
            name = STREAMS[k]
            if name in BATCHED:
                out.extend(self._batch(name, rows, now_s))
            else:
                built: dict[int, Any] = {}  # both links of a vehicle share one built message
                for row in rows.tolist():
                    vehicle = self.link_vehicle[row]
                    if vehicle not in built:
                        built[vehicle] = self.build_stream(vehicle, name, now_s)
                    out.append((row, self.frame(row, built[vehicle])))
        return out

    def _snapshot(self, now_s: float) -> dict[str, npt.NDArray[Any]]:
        """Wire-ready columns of every vehicle at ``now_s``, computed once per step when something is due."""
        if self._snap_t == now_s:
            return self._snap
        f = self.fleet
        p, v = f.position_ned_m, f.velocity_ned_m_s
        lat, lon = self.origin.to_global(p[:, 0], p[:, 1])
        self._snap = {
            "lat": np.round(lat * 1e7),
            "lon": np.round(lon * 1e7),
            "alt": np.round((self.origin.alt_m - p[:, 2]) * 1000.0),
            "relative_alt": np.round((self._home_z - p[:, 2]) * 1000.0),
            "cm_s": np.round(v * 100.0),
            "hdg": np.round(np.degrees(f.yaw_rad) % 360.0 * 100.0) % 36000,
        }
        self._snap_t = now_s
        return self._snap

    def _batch(self, name: str, rows: IntArray, now_s: float) -> list[tuple[int, bytes]]:
        f = self.fleet
        vehicles = self.link_vehicle_array[rows]
        seqs = self.seq[rows]
        self.seq[rows] = (seqs + 1) & 0xFF
        sysids = self.link_sysid[rows]
        boot_ms = int(now_s * 1000.0) & 0xFFFFFFFF
        if name == "LOCAL_POSITION_NED":
            p = f.position_ned_m[vehicles] - self.local_origin_ned_m[vehicles]
            v = f.velocity_ned_m_s[vehicles]
            cols: dict[str, npt.ArrayLike] = {
                "time_boot_ms": boot_ms,
                "x": p[:, 0],
                "y": p[:, 1],
                "z": p[:, 2],
                "vx": v[:, 0],
                "vy": v[:, 1],
                "vz": v[:, 2],
            }
        elif name == "GLOBAL_POSITION_INT":
            snap = self._snapshot(now_s)
            cm_s = snap["cm_s"][vehicles]
            cols = {
                "time_boot_ms": boot_ms,
                "lat": snap["lat"][vehicles],
                "lon": snap["lon"][vehicles],
                "alt": snap["alt"][vehicles],
                "relative_alt": snap["relative_alt"][vehicles],
                "vx": cm_s[:, 0],
                "vy": cm_s[:, 1],
                "vz": cm_s[:, 2],
                "hdg": snap["hdg"][vehicles],
            }
        else:
            roll, pitch = f.attitude(vehicles)
            cols = {
                "time_boot_ms": boot_ms,
                "roll": roll,
                "pitch": pitch,
                "yaw": f.yaw_rad[vehicles],
                "rollspeed": 0.0,
                "pitchspeed": 0.0,
                "yawspeed": f.yaw_rate_rad_s[vehicles],
            }
        frames = self._packers[name].frames(seqs, sysids, cols)
        return list(zip(rows.tolist(), frames, strict=True))

    # -- message builders ----------------------------------------------------------------------------
    def build(self, vehicle: int, msgid: int) -> Any | None:
        """One message for REQUEST_MESSAGE (None if we do not produce that message)."""
        if msgid == ID["AUTOPILOT_VERSION"]:
            return autopilot_version(self.autopilots[vehicle])
        if msgid == ID["GPS_GLOBAL_ORIGIN"]:
            north, east, down = self.local_origin_ned_m[vehicle]
            lat, lon = self.origin.to_global(np.array(north), np.array(east))
            return M.MAVLink_gps_global_origin_message(
                round(float(lat) * 1e7), round(float(lon) * 1e7), round((self.origin.alt_m - down) * 1000),
                int(self._now * 1e6)
            )
        if msgid == ID["ESTIMATOR_STATUS"] and self.autopilots[vehicle].flavour.estimator_status:
            acc = self.autopilots[vehicle].tuning.position_accuracy_m
            return M.MAVLink_estimator_status_message(int(self._now * 1e6), 0x3FF, 0.1, 0.05, 0.05, 0.1, 0.0,
                                                      math.nan, acc, acc)
        name = STREAM_OF_ID.get(msgid)
        return None if name is None else self.build_stream(vehicle, name, self._now)

    def build_stream(self, vehicle: int, name: str, now_s: float) -> Any:
        """One stream's message for one vehicle at ``now_s`` (the builders live in ``messages``)."""
        return stream_message(self, vehicle, name, now_s)
