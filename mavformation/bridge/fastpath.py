"""Fast decoding of the high-rate telemetry messages (LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ATTITUDE).

pymavlink's parser costs ~40 µs per message in Python bookkeeping; at a sim speed-up of 20 a 7-vehicle
fleet sends ~17 k of these per wall second, which would eat a core of a 2-core box. For a complete,
MAVLink 2 frame (signed or not: the signature is the codec's business) of one of these scalar-only
messages, this module checks the CRC (`fastcrc`,
pymavlink's own CRC backend) and unpacks the payload with the dialect's own `struct` layout, giving a
`FastMessage` that offers the part of the pymavlink message API the bridge uses. Everything else (other
messages, MAVLink 1 or malformed frames) goes through pymavlink unchanged.
"""

from __future__ import annotations

import struct
from typing import Any

from fastcrc import crc16
from pymavlink.dialects.v20 import ardupilotmega as mavlink

_MARKER_V2 = 0xFD
_HEADER_LEN = 10
_CRC_LEN = 2
_SIGNATURE_LEN = 13


class _Layout:
    __slots__ = ("crc_extra", "msg_id", "name", "names", "pack", "size", "unpack")

    def __init__(self, cls: Any) -> None:
        if any(cls.array_lengths):
            raise ValueError(f"{cls.msgname}: only scalar-only messages have a fast path")
        self.name: str = cls.msgname
        self.names: tuple[str, ...] = tuple(cls.ordered_fieldnames)
        self.crc_extra: int = cls.crc_extra
        self.size: int = cls.unpacker.size
        self.unpack = cls.unpacker.unpack
        self.pack = cls.unpacker.pack
        self.msg_id: int = cls.id


_LAYOUTS: dict[int, _Layout] = {
    cls.id: _Layout(cls)
    for cls in (mavlink.MAVLink_local_position_ned_message, mavlink.MAVLink_global_position_int_message,
                mavlink.MAVLink_attitude_message)
}


_SETPOINT = _Layout(mavlink.MAVLink_set_position_target_local_ned_message)
_HEADER = struct.Struct("<BBBBBBBHB")


def pack_setpoint(seq: int, src_system: int, src_component: int, fields: dict[str, Any]) -> bytes:
    """SET_POSITION_TARGET_LOCAL_NED framed as pymavlink would (MAVLink 2, trailing zeros trimmed).

    `fields` holds every field of the message by name; byte-identical to pymavlink's `pack` (tested),
    at a fraction of its cost, because the control loop sends one per vehicle per tick.
    """
    layout = _SETPOINT
    payload = layout.pack(*(fields[name] for name in layout.names)).rstrip(b"\x00") or b"\x00"
    header = _HEADER.pack(_MARKER_V2, len(payload), 0, 0, seq, src_system, src_component,
                          layout.msg_id & 0xFFFF, layout.msg_id >> 16)
    body = header[1:] + payload
    crc = crc16.mcrf4xx(body + bytes((layout.crc_extra,)), 0xFFFF)
    return header[:1] + body + bytes((crc & 0xFF, crc >> 8))


class FastMessage:
    """A decoded message with pymavlink's accessors (get_type, get_srcSystem, ...) and its fields."""

    def __init__(self, name: str, frame: bytes, fields: dict[str, Any]) -> None:
        # header bytes of a MAVLink 2 frame: 4 seq, 5 sysid, 6 compid
        self._name = name
        self._src_system = frame[5]
        self._src_component = frame[6]
        self._seq = frame[4]
        self._frame = frame
        self.__dict__.update(fields)

    def get_type(self) -> str:
        return self._name

    def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's spelling
        return self._src_system

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._src_component

    def get_seq(self) -> int:
        return self._seq

    def get_msgbuf(self) -> bytes:
        return self._frame

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"mavpackettype": self._name}
        out.update({k: v for k, v in self.__dict__.items() if not k.startswith("_")})
        return out


def frame_end(data: bytes, offset: int) -> int | None:
    """End offset of the MAVLink 2 frame at `offset` (signed or not), or None if it is not one /
    incomplete / has incompat flags this module does not know."""
    if offset + _HEADER_LEN > len(data) or data[offset] != _MARKER_V2 or data[offset + 2] > 1:
        return None
    end = offset + _HEADER_LEN + data[offset + 1] + _CRC_LEN + _SIGNATURE_LEN * data[offset + 2]
    return end if end <= len(data) else None


def try_decode(frame: bytes) -> FastMessage | bool | None:
    """Decode one complete MAVLink 2 frame (as `frame_end` cut it) if it is a fast-path message.

    Returns the message; False if it is a fast-path message with a bad CRC; None if this module does
    not handle it (the caller then uses pymavlink).
    """
    layout = _LAYOUTS.get(frame[7] | (frame[8] << 8) | (frame[9] << 16))
    if layout is None:
        return None
    payload_end = len(frame) - _CRC_LEN - _SIGNATURE_LEN * (frame[2] & 1)
    wire_crc = frame[payload_end] | (frame[payload_end + 1] << 8)
    if crc16.mcrf4xx(frame[1:payload_end] + bytes((layout.crc_extra,)), 0xFFFF) != wire_crc:
        return False
    payload = frame[_HEADER_LEN:payload_end]
    if len(payload) > layout.size:
        return None  # longer than the known layout (a newer dialect's extensions): let pymavlink judge
    # MAVLink 2 trims trailing zero bytes of the payload; restore them before unpacking
    values = layout.unpack(payload.ljust(layout.size, b"\x00"))
    return FastMessage(layout.name, frame, dict(zip(layout.names, values, strict=True)))
