"""Sans-I/O MAVLink 2 codec: bytes in -> messages out, messages -> bytes.

One `Codec` per peer (skybrush's channel habit): it owns a pymavlink `MAVLink(None, ...)` object used
only for parsing and for its header fields (`seq`, source ids). Nothing here touches a socket or a
clock, so the same code serves the live links, the tests and the tlog reader (the `.tlog` format
itself lives in `mavformation/telemetry/tlog.py`, which decodes frames with `Codec.parse_datagram`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavformation.bridge.fastpath import frame_end, pack_setpoint, try_decode
from mavformation.bridge.signing import (
    UNSIGNED_ALLOWED,
    SigningKey,
    Stream,
    Verifier,
    frame_msg_id,
    is_signed,
)

logger = logging.getLogger(__name__)

Message = Any  # a pymavlink MAVLink_message (the dialect module is untyped for mypy)

GCS_SYSID = 245  # MAVSDK's ground-station identity (docs/mavlink.md §3); 255 is the other common choice
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1



@dataclass(slots=True)
class CodecStats:
    """Receive-side error counters of one codec (bad input is counted, never raised)."""

    frames_in: int = 0
    frames_out: int = 0
    bad_crc: int = 0
    garbage_bytes: int = 0
    truncated: int = 0
    other_errors: int = 0
    unknown_ids: int = 0
    signed_in: int = 0  # authentic signed frames, or (without a key) signed frames seen at all
    unsigned: int = 0  # with a key: unsigned frames dropped
    bad_signature: int = 0
    replayed: int = 0  # signed, but with a timestamp not newer than the stream's (or a minute old)


@dataclass(slots=True)
class Codec:
    """The MAVLink 2 state of one peer: a parser and the outgoing sequence number.

    Attributes:
        src_system / src_component:  the ids our frames carry (GCS 245/190 by default).
        stats:                       counters of received/sent frames and of rejected input.
        signing:                     the fleet key: every frame out is signed (one stream, the next
                                     free link id), every frame in must be signed and authentic
                                     (except RADIO_STATUS, as the spec allows).
    """

    src_system: int = GCS_SYSID
    src_component: int = GCS_COMPID
    stats: CodecStats = field(default_factory=CodecStats)
    signing: SigningKey | None = None
    mav: Any = field(init=False, repr=False)
    _stream: Stream | None = field(init=False, repr=False, default=None)
    _verifier: Verifier | None = field(init=False, repr=False, default=None)

    def __post_init__(self) -> None:
        for name in ("src_system", "src_component"):
            value = getattr(self, name)
            if not 0 <= value <= 255:
                raise ValueError(f"Codec.{name}: must be 0..255, got {value}")
        self.mav = mavlink.MAVLink(None, srcSystem=self.src_system, srcComponent=self.src_component)
        # robust parsing turns bad CRC and garbage into MAVLink_bad_data values instead of exceptions
        self.mav.robust_parsing = True
        if self.signing is not None:
            self._stream, self._verifier = self.signing.stream(), self.signing.verifier()

    def _admit(self, frame: bytes) -> bool:
        """The signing gate of one received frame: counts and refuses what the key does not cover."""
        signed = is_signed(frame)
        if self._verifier is None:
            self.stats.signed_in += signed
            return True
        if not signed:
            if frame_msg_id(frame) in UNSIGNED_ALLOWED:
                return True
            self.stats.unsigned += 1
            return False
        problem = self._verifier.check(frame)
        if problem is None:
            self.stats.signed_in += 1
            return True
        setattr(self.stats, problem, getattr(self.stats, problem) + 1)
        return False

    # ---------------------------------------------------------------- receive
    def parse(self, data: bytes) -> list[Message]:
        """Feed a byte-stream chunk (TCP, file); partial frames are kept for the next call."""
        out: list[Message] = []
        messages = self.mav.parse_buffer(data) or []
        for msg in messages:
            if isinstance(msg, mavlink.MAVLink_bad_data):
                self._count_bad(msg)
                continue
            if not self._admit(bytes(msg.get_msgbuf())):
                continue
            if isinstance(msg, mavlink.MAVLink_unknown):
                self.stats.unknown_ids += 1
            self.stats.frames_in += 1
            out.append(msg)
        return out

    def parse_datagram(self, data: bytes) -> list[Message]:
        """Parse one UDP datagram; a frame cut off at its end is dropped, not glued to the next one.

        Complete MAVLink 2 frames of the high-rate telemetry messages take the fast path
        (`fastpath.py`); the rest of the datagram goes through pymavlink. Both pass the signing gate.
        """
        out: list[Message] = []
        offset = 0
        while (end := frame_end(data, offset)) is not None:
            frame = data if offset == 0 and end == len(data) else data[offset:end]
            offset = end
            fast = try_decode(frame)
            if fast is None:
                out.extend(self.parse(frame))
            elif fast is False:
                self.stats.bad_crc += 1
            elif self._admit(frame):
                self.stats.frames_in += 1
                out.append(fast)
        if offset < len(data):
            out.extend(self.parse(data[offset:] if offset else data))
        if self.mav.buf_len() > 0:
            self.stats.truncated += 1
            self.drop_partial()
        return out

    def drop_partial(self) -> None:
        """Forget a partly received frame (end of a datagram, or a TCP connection that was replaced)."""
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2

    def _count_bad(self, msg: Message) -> None:
        reason = str(getattr(msg, "reason", ""))
        if "CRC" in reason:
            self.stats.bad_crc += 1
        elif "prefix" in reason:
            self.stats.garbage_bytes += len(msg.get_msgbuf())
        else:
            self.stats.other_errors += 1
        logger.debug("codec %d/%d dropped bad input: %s", self.src_system, self.src_component, reason)

    # ---------------------------------------------------------------- send
    def encode(self, msg: Message) -> bytes:
        """Pack `msg` as MAVLink 2 with our ids and the current seq, then bump seq (pack() does not)."""
        return self._sent(msg.pack(self.mav))

    def _sent(self, frame: bytes) -> bytes:
        """Count a packed frame, bump seq (pack() does not), sign it when there is a key."""
        self.mav.seq = (self.mav.seq + 1) % 256
        self.stats.frames_out += 1
        return frame if self._stream is None else self._stream.sign(frame)

    def heartbeat_gcs(self) -> bytes:
        return self.encode(
            self.mav.heartbeat_encode(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
        )

    def command_long(
        self,
        target_system: int,
        command: int,
        params: Sequence[float],
        *,
        target_component: int = AUTOPILOT_COMPID,
        confirmation: int = 0,
    ) -> bytes:
        """COMMAND_LONG with exactly 7 params (NaN allowed: PX4 reads NaN as "use the default")."""
        p = _seven(params)
        return self.encode(
            self.mav.command_long_encode(target_system, target_component, command, confirmation, *p)
        )

    def command_int(
        self,
        target_system: int,
        command: int,
        params: Sequence[float],
        *,
        frame: int = mavlink.MAV_FRAME_GLOBAL_INT,
        target_component: int = AUTOPILOT_COMPID,
    ) -> bytes:
        """COMMAND_INT: params 1-4 float, 5-6 int32 (lat/lon 1e7), 7 float."""
        p = _seven(params)
        x, y = (0 if math.isnan(v) else int(v) for v in (p[4], p[5]))
        return self.encode(
            self.mav.command_int_encode(
                target_system, target_component, frame, command, 0, 0, p[0], p[1], p[2], p[3], x, y, p[6]
            )
        )

    def set_position_target_local_ned(
        self,
        target_system: int,
        *,
        time_boot_ms: int,
        type_mask: int,
        position_ned_m: Sequence[float] | None,
        velocity_ned_m_s: Sequence[float] | None = None,
        acceleration_ned_m_s2: Sequence[float] | None = None,
        yaw_rad: float | None = None,
        target_component: int = AUTOPILOT_COMPID,
    ) -> bytes:
        """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED; ignored fields are sent as 0."""
        x, y, z = _triple(position_ned_m)
        vx, vy, vz = _triple(velocity_ned_m_s)
        ax, ay, az = _triple(acceleration_ned_m_s2)
        fields = {
            "time_boot_ms": time_boot_ms & 0xFFFFFFFF, "target_system": target_system,
            "target_component": target_component, "coordinate_frame": mavlink.MAV_FRAME_LOCAL_NED,
            "type_mask": type_mask, "x": x, "y": y, "z": z, "vx": vx, "vy": vy, "vz": vz,
            "afx": ax, "afy": ay, "afz": az, "yaw": 0.0 if yaw_rad is None else yaw_rad, "yaw_rate": 0.0,
        }
        return self._sent(pack_setpoint(self.mav.seq, self.src_system, self.src_component, fields))

    def param_request_read(self, target_system: int, name: str) -> bytes:
        return self.encode(
            self.mav.param_request_read_encode(target_system, AUTOPILOT_COMPID, _param_id(name), -1)
        )

    def param_set(self, target_system: int, name: str, wire_value: float, param_type: int) -> bytes:
        return self.encode(
            self.mav.param_set_encode(
                target_system, AUTOPILOT_COMPID, _param_id(name), wire_value, param_type
            )
        )


def _seven(params: Sequence[float]) -> list[float]:
    if len(params) != 7:
        raise ValueError(f"MAVLink command params: expected 7 values, got {len(params)}")
    return [float(v) for v in params]


def _triple(value: Sequence[float] | None) -> tuple[float, float, float]:
    if value is None:
        return (0.0, 0.0, 0.0)
    a, b, c = (float(v) for v in value)
    return (a, b, c)


def _param_id(name: str) -> bytes:
    raw = name.encode("ascii")
    if not 0 < len(raw) <= 16:
        raise ValueError(f"MAVLink param name must be 1..16 ASCII characters, got {name!r}")
    return raw


def param_name(msg: Message) -> str:
    """The param_id of a PARAM_VALUE as str (pymavlink may give bytes or str, NUL-padded)."""
    raw = msg.param_id
    text = raw.decode("ascii", errors="replace") if isinstance(raw, bytes | bytearray) else str(raw)
    return text.rstrip("\x00")


def message_name(msg_id: int) -> str:
    """'LOCAL_POSITION_NED' for 32; 'MSG_<id>' for ids the dialect does not know."""
    cls = mavlink.mavlink_map.get(msg_id)
    return str(cls.msgname) if cls is not None else f"MSG_{msg_id}"


def command_name(command: int) -> str:
    """'MAV_CMD_NAV_TAKEOFF' for 22; 'MAV_CMD_<n>' for unknown numbers."""
    entry = mavlink.enums["MAV_CMD"].get(command)
    return str(entry.name) if entry is not None else f"MAV_CMD_{command}"


def result_name(result: int) -> str:
    """'TEMPORARILY_REJECTED' for 1 (MAV_RESULT_ prefix dropped)."""
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return str(entry.name).removeprefix("MAV_RESULT_") if entry is not None else f"RESULT_{result}"


def decode_frames(data: bytes) -> list[Message]:
    """Decode a byte string of back-to-back raw MAVLink frames (bad ones are dropped)."""
    return Codec().parse(data)
