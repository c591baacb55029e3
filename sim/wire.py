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

_BODY = struct.Struct("<BBBBBBHB")  # len, incompat, compat, seq, sysid, compid, msgid low 16, msgid high 8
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
__all__ = ["BatchPacker", "MAVLinkMessage", "frame", "frame_message", "mavlink", "new_codec"]


def new_codec(sysid: int, compid: int) -> mavlink.MAVLink:
    """A sans-I/O pymavlink codec (parser) for one link: robust parsing, our own ids."""
    codec = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    codec.robust_parsing = True
    return codec


def frame(payload: bytes, msgid: int, crc_extra: int, *, seq: int, sysid: int, compid: int = 1) -> bytes:
    """One MAVLink 2 frame around an encoded payload (trailing zero bytes truncated, as MAVLink 2 asks)."""
    payload = payload.rstrip(b"\x00") or b"\x00"
    body = _BODY.pack(len(payload), 0, 0, seq, sysid, compid, msgid & 0xFFFF, msgid >> 16) + payload
    crc: int = crc16.mcrf4xx(body + bytes((crc_extra,)), 0xFFFF)
    return b"\xfd" + body + _CRC.pack(crc)


def frame_message(msg: Any, seq: int, sysid: int, compid: int = 1) -> bytes:
    """Frame a pymavlink message with the given sequence number and source ids."""
    cls = type(msg)
    if any(cls.array_lengths):
        codec = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        codec.seq = seq
        packed: bytes = msg.pack(codec)
        return packed
    payload = cls.unpacker.pack(*(getattr(msg, name) for name in cls.ordered_fieldnames))
    return frame(payload, cls.id, cls.crc_extra, seq=seq, sysid=sysid, compid=compid)


class BatchPacker:
    """Frames many instances of one scalar-only message type at once from field columns."""

    def __init__(self, message_class: Any, compid: int = 1) -> None:
        if any(message_class.array_lengths):
            raise ValueError(f"{message_class.msgname} has array fields; use frame_message() for it")
        formats = message_class.unpacker.format.lstrip("<")
        names = message_class.ordered_fieldnames
        self._dtype = np.dtype([(n, "<" + _NUMPY_OF_STRUCT[c]) for n, c in zip(names, formats, strict=True)])
        self._names: tuple[str, ...] = tuple(names)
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
        """k frames: ``seqs``/``sysids`` of length k, ``columns`` maps every field name to k values."""
        rows = np.empty(len(seqs), dtype=self._dtype)
        for name in self._names:
            rows[name] = columns[name]
        blob = rows.tobytes()
        size, compid, lo, hi = self.size, self._compid, self._msgid & 0xFFFF, self._msgid >> 16
        extra = bytes((self._crc_extra,))
        body_pack, crc_pack, crc = _BODY.pack, _CRC.pack, crc16.mcrf4xx
        out: list[bytes] = []
        start = 0
        for seq, sysid in zip(seqs.tolist(), sysids.tolist(), strict=True):
            # the same framing as frame(), inlined: this loop runs ~30 k times a second
            payload = blob[start : start + size].rstrip(b"\x00") or b"\x00"
            start += size
            body = body_pack(len(payload), 0, 0, seq, sysid, compid, lo, hi) + payload
            out.append(b"\xfd" + body + crc_pack(crc(body + extra, 0xFFFF)))
        return out
