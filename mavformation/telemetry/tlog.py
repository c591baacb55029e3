"""`.tlog` files exactly as pymavlink and MAVProxy write them, and a reader for any tool's tlog.

A record is an 8-byte big-endian timestamp in microseconds since the Unix epoch followed by one raw
MAVLink v1 (0xFE) or v2 (0xFD) frame. pymavlink clears the two low bits of the timestamp and MAVProxy
stores its link number there, so both are kept as written. The framing (how long a record is) lives
here; turning a frame into a message goes through the bridge's codec, the only pymavlink user on the
ground side (docs/architecture.md §1).
"""

from __future__ import annotations

import logging
import struct
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO, Protocol

log = logging.getLogger(__name__)

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
_V1_OVERHEAD = 8  # magic, len, seq, sysid, compid, msgid, crc(2)
_V2_OVERHEAD = 12  # magic, len, incompat, compat, seq, sysid, compid, msgid(3), crc(2)
_V2_SIGNATURE_LEN = 13
_V2_SIGNED_FLAG = 0x01
_TIMESTAMP = struct.Struct(">Q")
# A record whose timestamp jumps by more than this from the previous one is taken as garbage and
# re-synchronised byte by byte (pymavlink uses the same three-day window).
_RESYNC_WINDOW_US = 3 * 24 * 3600 * 1_000_000


class MavMessage(Protocol):
    """What telemetry needs from a decoded MAVLink message (pymavlink's MAVLink_message)."""

    def get_type(self) -> str: ...
    def get_srcSystem(self) -> int: ...  # noqa: N802 - pymavlink's name
    def get_srcComponent(self) -> int: ...  # noqa: N802 - pymavlink's name
    def get_seq(self) -> int: ...


def frame_length(header: bytes) -> int | None:
    """Total length of the MAVLink frame starting at `header[0]`, or None if it is not a frame start.

    Needs the first 3 bytes for v2 (the incompat flags say whether a signature follows), 2 for v1.
    """
    if len(header) < 2:
        return None
    if header[0] == MAGIC_V1:
        return header[1] + _V1_OVERHEAD
    if header[0] == MAGIC_V2 and len(header) >= 3:
        signed = bool(header[2] & _V2_SIGNED_FLAG)
        return header[1] + _V2_OVERHEAD + (_V2_SIGNATURE_LEN if signed else 0)
    return None


class TlogWriter:
    """Appends (timestamp, frame) records to a `.tlog`, as pymavlink's `setup_logfile` does.

    Writes are buffered and flushed at most every `flush_interval_s` (and on `flush`/`close`), so a
    20 Hz loop pays for a memcpy, not a syscall, per frame, and a crash loses at most that interval.
    """

    def __init__(self, path: str | Path, *, append: bool = False, flush_interval_s: float = 1.0,
                 wall_clock: Callable[[], float] = time.time,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        self._file: BinaryIO = open(self.path, "ab" if append else "wb")  # noqa: SIM115 - closed in close()
        self._flush_interval_s = flush_interval_s
        self._wall_clock = wall_clock
        self._monotonic = monotonic
        self._last_flush = monotonic()
        self.records = 0

    def write(self, frame: bytes, timestamp_us: int | None = None, *, link: int = 0) -> None:
        """Append one raw frame. `timestamp_us` defaults to the wall clock (what MAVProxy stores);
        `link` (0..3) goes into the two low bits, MAVProxy's convention for multi-link logs."""
        length = frame_length(frame[:3])
        if length is None or length != len(frame):
            raise ValueError(f"{self.path}: not one complete MAVLink frame "
                             f"({len(frame)} bytes, starts with {frame[:3].hex()})")
        if not 0 <= link <= 3:
            raise ValueError(f"{self.path}: link must be 0..3 (got {link})")
        stamp = int(self._wall_clock() * 1e6) if timestamp_us is None else int(timestamp_us)
        self._file.write(_TIMESTAMP.pack((stamp & ~3) | link) + frame)
        self.records += 1
        now = self._monotonic()
        if now - self._last_flush >= self._flush_interval_s:
            self.flush()

    def tap(self, timestamp_us: int, direction: str, frame: bytes) -> None:
        """A bridge frame tap (`VehicleLink.add_tap(writer.tap)`): logs both directions, as MAVProxy
        does, so setpoints sent to the vehicles are in the tlog next to their telemetry."""
        self.write(frame, timestamp_us)

    def flush(self) -> None:
        self._file.flush()
        self._last_flush = self._monotonic()

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._file.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def iter_frames(path: str | Path) -> Iterator[tuple[int, bytes]]:
    """Yield (timestamp_us, raw frame) for every record of a tlog written by any tool.

    Garbage between records (a truncated write, a tool that logged a partial frame) is skipped by
    scanning forward for a plausible timestamp followed by a frame start (warned with the byte offset
    of the first skip); a truncated last record ends the iteration with a warning naming its offset.
    """
    data = Path(path).read_bytes()
    pos, end = 0, len(data)
    last_us: int | None = None
    skipped = 0
    first_skip: int | None = None
    while pos + _TIMESTAMP.size + 2 <= end:
        (stamp,) = _TIMESTAMP.unpack_from(data, pos)
        length = frame_length(data[pos + 8: pos + 11])
        plausible = last_us is None or abs(stamp - last_us) <= _RESYNC_WINDOW_US
        if length is None or not plausible or pos + 8 + length > end:
            if length is not None and plausible and last_us is not None and pos + 8 + length > end:
                log.warning("%s: truncated: the record at byte %d needs %d bytes, the file ends %d bytes "
                            "after it; replaying the %d bytes before it", path, pos, 8 + length, end - pos,
                            pos)
                return
            first_skip = pos if first_skip is None else first_skip
            pos += 1
            skipped += 1
            continue
        yield stamp, data[pos + 8: pos + 8 + length]
        last_us = stamp
        pos += 8 + length
    if skipped and last_us is not None:
        log.warning("%s: skipped %d bytes that were not tlog records (the first at byte %d)",
                    path, skipped, first_skip)
    elif pos < end and last_us is not None:
        log.warning("%s: truncated: %d stray bytes at byte %d after the last record", path, end - pos, pos)


def read_tlog(path: str | Path) -> Iterator[tuple[int, Any]]:
    """Yield (timestamp_us, message) for every decodable record; frames with a bad CRC are skipped
    (and counted in the log). Messages are pymavlink's, decoded by the bridge's codec."""
    # imported on use: writing a tlog needs no MAVLink decoding (and no pymavlink import)
    from mavformation.bridge.codec import Codec  # noqa: PLC0415

    codec = Codec()
    bad = 0
    for stamp, frame in iter_frames(path):
        messages = codec.parse_datagram(frame)
        if not messages:
            bad += 1
            continue
        yield stamp, messages[0]
    if bad:
        log.warning("%s: %d frames could not be decoded", path, bad)
