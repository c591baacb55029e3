"""MAVLink 2 framing for the simulator: the pymavlink dialect, a per-link codec and fast batch packers.

pymavlink's ``msg.pack(mav)`` costs ~10 µs per message in Python object handling. Telemetry at 50 Hz for
100 vehicles on two links is ~20 k messages/s, so the high-rate streams are framed here from NumPy
structured arrays (one ``tobytes`` per batch, then a header + ``fastcrc`` CRC per frame). The frame layout
is MAVLink 2 (0xFD, len, incompat, compat, seq, sysid, compid, msgid[3], payload, crc16); payloads are
truncated of trailing zeros as the MAVLink 2 spec asks. The message metadata (wire order, struct format,
CRC extra) comes from the pymavlink dialect classes, so nothing of the message definitions is copied.
"""

from __future__ import annotations

import os
import struct
from typing import Any

import numpy as np
import numpy.typing as npt

os.environ.setdefault("MAVLINK20", "1")

from fastcrc import crc16
from pymavlink.dialects.v20 import ardupilotmega as mavlink

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_NUMPY_OF_STRUCT = {
    "B": "u1",
    "b": "i1",
    "H": "u2",
    "h": "i2",
    "I": "u4",
    "i": "i4",
    "Q": "u8",
    "q": "i8",
    "f": "f4",
    "d": "f8",
}

MAVLinkMessage = mavlink.MAVLink_message
__all__ = ["BatchPacker", "MAVLinkMessage", "mavlink", "new_codec", "pack"]


def new_codec(sysid: int, compid: int) -> mavlink.MAVLink:
    """A sans-I/O pymavlink codec for one link: robust parsing, MAVLink 2 framing, our own ids."""
    codec = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    codec.robust_parsing = True
    return codec


def pack(codec: mavlink.MAVLink, msg: Any) -> bytes:
    """Frame one pymavlink message with the link's sequence number, then advance the sequence."""
    frame: bytes = msg.pack(codec)
    codec.seq = (codec.seq + 1) & 0xFF
    return frame


def _crc(data: bytes, crc_extra: int) -> int:
    value: int = crc16.mcrf4xx(data + bytes((crc_extra,)), 0xFFFF)
    return value


class BatchPacker:
    """Frames many instances of one scalar-only message type at once.

    ``frames(codec_seqs, sysids, columns)`` takes the field columns (dict name -> array of length k), the
    per-frame sequence numbers and source system ids, and returns k frames. Source component is 1.
    """

    def __init__(self, message_class: Any, compid: int = 1) -> None:
        if any(message_class.array_lengths):
            raise ValueError(f"{message_class.msgname} has array fields; use pack() for it")
        formats = message_class.unpacker.format.lstrip("<")
        self._dtype = np.dtype(
            [
                (name, "<" + _NUMPY_OF_STRUCT[char])
                for name, char in zip(message_class.ordered_fieldnames, formats, strict=True)
            ]
        )
        self._names: tuple[str, ...] = tuple(message_class.ordered_fieldnames)
        self._msgid: int = int(message_class.id)
        self._crc_extra: int = int(message_class.crc_extra)
        self._compid = compid
        self.size: int = self._dtype.itemsize

    def frames(
        self,
        seqs: npt.NDArray[np.integer[Any]],
        sysids: npt.NDArray[np.integer[Any]],
        columns: dict[str, npt.ArrayLike],
    ) -> list[bytes]:
        count = len(seqs)
        rows = np.empty(count, dtype=self._dtype)
        for name in self._names:
            rows[name] = columns[name]
        blob = rows.tobytes()
        size = self.size
        msgid_low, msgid_high = self._msgid & 0xFFFF, self._msgid >> 16
        out: list[bytes] = []
        for k in range(count):
            payload = blob[k * size : (k + 1) * size].rstrip(b"\x00") or b"\x00"
            head = _HEADER.pack(
                0xFD, len(payload), 0, 0, int(seqs[k]), int(sysids[k]), self._compid, msgid_low, msgid_high
            )
            body = head[1:] + payload
            out.append(head[:1] + body + _CRC.pack(_crc(body, self._crc_extra)))
        return out
