"""The few fields telemetry reads straight from raw MAVLink frames, as a bridge frame tap sees them.

A tap is called for every frame the ground station receives (up to ~200 per vehicle-second at 20 Hz
and speed-up 20), so decoding through pymavlink there would cost more than the recording itself;
these readers touch only the header and, for LOCAL_POSITION_NED, one fixed little-endian payload.
Frames reaching a tap were already checked (CRC, length) by the bridge's codec. MAVLink 2 drops the
trailing zero bytes of a payload, so a short payload is padded back before unpacking.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

from mavformation.telemetry.tlog import MAGIC_V1, MAGIC_V2

LOCAL_POSITION_NED_ID = 32
_LOCAL_POSITION_NED = struct.Struct("<I6f")  # time_boot_ms, x, y, z, vx, vy, vz


class Header(NamedTuple):
    seq: int
    sysid: int
    compid: int
    msgid: int
    payload_start: int
    payload_len: int


def header(frame: bytes) -> Header | None:
    """The header of a v1 or v2 frame; None for anything else."""
    if len(frame) >= 12 and frame[0] == MAGIC_V2:
        return Header(frame[4], frame[5], frame[6], frame[7] | frame[8] << 8 | frame[9] << 16, 10, frame[1])
    if len(frame) >= 8 and frame[0] == MAGIC_V1:
        return Header(frame[2], frame[3], frame[4], frame[5], 6, frame[1])
    return None


class LocalPosition(NamedTuple):
    """LOCAL_POSITION_NED: vehicle clock (s), position and velocity in LOCAL_NED (m, m/s)."""

    sysid: int
    time_boot_s: float
    ned_m: tuple[float, float, float]
    velocity_ned_m_s: tuple[float, float, float]


def local_position(frame: bytes) -> LocalPosition | None:
    """The LOCAL_POSITION_NED in `frame`, or None if it carries another message (checked on the
    message id bytes first: this runs for every received frame)."""
    msgid_v2 = frame[7] | frame[8] << 8 | frame[9] << 16 if len(frame) >= 12 else -1
    if frame[0] == MAGIC_V2 and msgid_v2 == LOCAL_POSITION_NED_ID:
        start, sysid = 10, frame[5]
    elif frame[0] == MAGIC_V1 and len(frame) >= 8 and frame[5] == LOCAL_POSITION_NED_ID:
        start, sysid = 6, frame[3]
    else:
        return None
    payload = frame[start: start + frame[1]]
    if len(payload) < _LOCAL_POSITION_NED.size:
        payload = payload.ljust(_LOCAL_POSITION_NED.size, b"\0")
    t_ms, x, y, z, vx, vy, vz = _LOCAL_POSITION_NED.unpack_from(payload)
    return LocalPosition(sysid, t_ms * 1e-3, (x, y, z), (vx, vy, vz))
