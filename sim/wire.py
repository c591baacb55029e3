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
import re
import struct
from typing import Any

import numpy as np
import numpy.typing as npt

os.environ.setdefault("MAVLINK20", "1")

from fastcrc import crc16
from pymavlink.dialects.v20 import ardupilotmega as mavlink

_BODY = struct.Struct("<BBBBBBHB")  # len, incompat, compat, seq, sysid, compid, msgid low 16, msgid high 8
_CRC = struct.Struct("<H")
_TOKEN = re.compile(r"(\d*)([a-zA-Z?])")  # one struct item (with its repeat count) per message field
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

_LAYOUTS: dict[int, tuple[tuple[str, str], ...]] = {}  # per message id, filled on first use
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


def _layout(message_class: Any) -> tuple[tuple[str, str], ...]:
    """(attribute, kind) per field in wire order: kind "array" (numeric, one struct item per element),
    "chars" (one ``s`` item; pymavlink keeps the raw bytes in ``_<name>_raw``) or "scalar"."""
    layout = _LAYOUTS.get(message_class.id)
    if layout is not None:
        return layout
    codes = _TOKEN.findall(message_class.unpacker.format.lstrip("<"))
    fields = zip(message_class.ordered_fieldnames, message_class.array_lengths, codes, strict=True)
    layout = _LAYOUTS[message_class.id] = tuple(
        (f"_{name}_raw", "chars") if code == "s" else (name, "array" if length > 0 else "scalar")
        for name, length, (_, code) in fields
    )
    return layout


def frame_message(msg: Any, seq: int, sysid: int, compid: int = 1) -> bytes:
    """Frame a pymavlink message with the given sequence number and source ids (the bytes ``msg.pack``
    gives, without building a codec per call)."""
    cls = type(msg)
    values: list[Any] = []
    for attribute, kind in _layout(cls):
        if kind == "array":
            values.extend(getattr(msg, attribute))
        else:
            values.append(getattr(msg, attribute))
    return frame(cls.unpacker.pack(*values), cls.id, cls.crc_extra, seq=seq, sysid=sysid, compid=compid)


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
        # one structured buffer and its field views per batch size: taking a field view costs more
        # than filling it, and the batch sizes repeat every step
        self._buffers: dict[int, tuple[npt.NDArray[np.void], list[npt.NDArray[Any]]]] = {}

    def frames(
        self,
        seqs: npt.NDArray[np.integer[Any]],
        sysids: npt.NDArray[np.integer[Any]],
        columns: dict[str, npt.ArrayLike],
    ) -> list[bytes]:
        """k frames: ``seqs``/``sysids`` of length k, ``columns`` maps every field name to k values."""
        k = len(seqs)
        buffer = self._buffers.get(k)
        if buffer is None:
            rows = np.empty(k, dtype=self._dtype)
            buffer = self._buffers[k] = (rows, [rows[name] for name in self._names])
        rows, views = buffer
        for view, name in zip(views, self._names, strict=True):
            view[...] = columns[name]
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
