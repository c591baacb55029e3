"""Latest-value store of one vehicle's telemetry messages (everything but HEARTBEAT and STATUSTEXT).

LOCAL_POSITION_NED gives position/velocity and, with its time_boot_ms, the vehicle clock sample the
state carries; EXTENDED_SYS_STATE the landed state; GLOBAL_POSITION_INT and HOME_POSITION are kept for
geodetic work (frames.py converts).
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass, field

import numpy as np

from mavformation.bridge.codec import Message
from mavformation.state import FloatArray, LandedState, vec3

_NAN3 = (math.nan, math.nan, math.nan)
Triple = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class GlobalPosition:
    """GLOBAL_POSITION_INT in SI units: degrees, metres AMSL / above home, NED m/s."""

    time_boot_ms: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    relative_alt_m: float
    velocity_ned_m_s: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "velocity_ned_m_s", vec3(self.velocity_ned_m_s, "velocity_ned_m_s"))


@dataclass(frozen=True, slots=True)
class HomePosition:
    """HOME_POSITION: geodetic home (deg, deg, m AMSL) and its LOCAL_NED position."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    position_ned_m: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_ned_m", vec3(self.position_ned_m, "position_ned_m"))


@dataclass(slots=True)
class PositionTrack:
    """Every LOCAL_POSITION_NED received, in arrival order: what a safety verdict may use (a position
    is only ever a reported one). Compact (40 bytes a sample) and O(1) to append on the receive path."""

    _data: array[float] = field(default_factory=lambda: array("d"))

    def append(self, vehicle_s: float, ground_s: float, north_m: float, east_m: float, down_m: float) -> None:
        self._data.extend((vehicle_s, ground_s, north_m, east_m, down_m))

    def __len__(self) -> int:
        return len(self._data) // 5

    def samples(self) -> FloatArray:
        """(K, 5) columns: vehicle time (time_boot, s), ground arrival time (s), north, east, down (m)."""
        return np.frombuffer(self._data, dtype=np.float64).reshape(-1, 5).copy()


@dataclass(slots=True)
class VehicleTelemetry:
    """Mutable latest values; `update` returns the message's time_boot_ms if it is a clock sample.

    Kept as plain floats / raw messages: `update` runs for every high-rate message, value objects are
    only built when asked for.
    """

    position_ned_m: Triple = _NAN3
    velocity_ned_m_s: Triple = _NAN3
    local_time_ms: int | None = None
    local_ground_s: float = -math.inf  # ground time the latest LOCAL_POSITION_NED arrived
    local_count: int = 0
    landed_state: LandedState = LandedState.UNKNOWN
    home: HomePosition | None = None
    track: PositionTrack | None = None  # every position sample, when someone asked for it
    mission_current_seq: int = -1  # MISSION_CURRENT.seq (wire numbering; -1 before the first)
    mission_reached_seq: int = -1  # the latest MISSION_ITEM_REACHED.seq
    _global_msg: Message | None = None

    @property
    def global_position(self) -> GlobalPosition | None:
        """The latest GLOBAL_POSITION_INT in SI units (None before the first)."""
        msg = self._global_msg
        if msg is None:
            return None
        return GlobalPosition(
            time_boot_ms=int(msg.time_boot_ms),
            lat_deg=msg.lat / 1e7,
            lon_deg=msg.lon / 1e7,
            alt_amsl_m=msg.alt / 1000.0,
            relative_alt_m=msg.relative_alt / 1000.0,
            velocity_ned_m_s=np.array([msg.vx, msg.vy, msg.vz], dtype=np.float64) / 100.0,
        )

    def update(self, msg: Message, ground_s: float) -> int | None:
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            self.position_ned_m = (msg.x, msg.y, msg.z)
            self.velocity_ned_m_s = (msg.vx, msg.vy, msg.vz)
            self.local_time_ms = int(msg.time_boot_ms)
            self.local_ground_s = ground_s
            self.local_count += 1
            if self.track is not None:
                self.track.append(self.local_time_ms / 1000.0, ground_s, msg.x, msg.y, msg.z)
            return self.local_time_ms
        if kind == "EXTENDED_SYS_STATE":
            try:
                self.landed_state = LandedState(int(msg.landed_state))
            except ValueError:
                self.landed_state = LandedState.UNKNOWN
            return None
        if kind == "GLOBAL_POSITION_INT":
            self._global_msg = msg
            return int(msg.time_boot_ms)
        if kind == "HOME_POSITION":
            self.home = HomePosition(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0,
                                     vec3((msg.x, msg.y, msg.z), "HOME_POSITION"))
            return None
        if kind == "MISSION_CURRENT":
            self.mission_current_seq = int(msg.seq)
            return None
        if kind == "MISSION_ITEM_REACHED":
            self.mission_reached_seq = int(msg.seq)
            return None
        if kind == "SYSTEM_TIME":
            return int(msg.time_boot_ms)
        return None
