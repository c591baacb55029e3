"""MAVLink 2 signing of one simulated vehicle, as an autopilot does it (the simulator's own code: it
shares none with the ground side, like a real PX4 / ArduPilot).

With a key the vehicle signs every frame it sends (one stream per link: link id = link row) and
ignores, and counts, every frame that is unsigned (except RADIO_STATUS, which the spec lets a radio
inject), badly signed, or signed with a timestamp not newer than its stream's last one (a new stream
may start at most a minute behind the vehicle's clock). A stream's timestamp moves only after its
signature checked out. SETUP_SIGNING installs a key (and the initial timestamp); it is taken
unsigned only while the vehicle has no key, an all-zero key switches signing off.
"""

from __future__ import annotations

import hashlib
import stat
import time
from collections import Counter
from pathlib import Path

from fastcrc import crc16

from .wire import mavlink

_EPOCH_2015_S = 1420070400.0
_TICKS_PER_S = 100_000
_WINDOW = 60 * _TICKS_PER_S
_ALLOWED_UNSIGNED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})


def read_key_file(path: Path) -> bytes:
    """The 32-byte key of a 64-hex-character key file; ValueError naming the file otherwise."""
    mode = path.stat().st_mode
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ValueError(f"{path}: signing key is accessible by group/others (mode {stat.S_IMODE(mode):04o})")
    try:
        key = bytes.fromhex(path.read_text(encoding="ascii").strip())
    except ValueError:
        key = b""
    if len(key) != 32:
        raise ValueError(f"{path}: a signing key is 64 hex characters")
    return key


def _ticks() -> int:
    return int((time.time() - _EPOCH_2015_S) * _TICKS_PER_S)


class VehicleSigning:
    """The key, the outgoing timestamps and the incoming streams of one vehicle."""

    def __init__(self, key: bytes | None, counters: Counter[str]) -> None:
        self.key = key
        self.counters = counters
        self._last_out = -1
        self._streams: dict[tuple[int, int, int], int] = {}

    def sign(self, frame: bytes, link_id: int) -> bytes:
        """`frame` (unsigned MAVLink 2) signed on stream `link_id`; unchanged without a key."""
        if self.key is None:
            return frame
        msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        body = frame[1:2] + bytes((frame[2] | 1,)) + frame[3:-2]
        crc = crc16.mcrf4xx(body + bytes((mavlink.mavlink_map[msg_id].crc_extra,)), 0xFFFF)
        self._last_out = max(_ticks(), self._last_out + 1)
        signed = b"\xfd" + body + crc.to_bytes(2, "little")
        tail = bytes((link_id & 0xFF,)) + self._last_out.to_bytes(6, "little")
        return signed + tail + hashlib.sha256(self.key + signed + tail).digest()[:6]

    def admit(self, msgbuf: bytes, msg_id: int) -> bool:
        """Whether a received frame may be handled (counted under its reason if not)."""
        if self.key is None:
            return True
        if len(msgbuf) < 25 or msgbuf[0] != 0xFD or not msgbuf[2] & 1:
            if msg_id in _ALLOWED_UNSIGNED:
                return True
            self.counters["unsigned"] += 1
            return False
        cut = len(msgbuf) - 6
        if hashlib.sha256(self.key + msgbuf[:cut]).digest()[:6] != msgbuf[cut:]:
            self.counters["bad_signature"] += 1
            return False
        stamp = int.from_bytes(msgbuf[cut - 6 : cut], "little")
        stream = (msgbuf[-13], msgbuf[5], msgbuf[6])
        last = self._streams.get(stream)
        if (stamp <= last) if last is not None else (stamp + _WINDOW < max(_ticks(), self._last_out)):
            self.counters["replayed"] += 1
            return False
        self._streams[stream] = stamp
        return True

    def setup(self, msg: mavlink.MAVLink_setup_signing_message) -> None:
        """Apply SETUP_SIGNING (`admit` let it through: signed with the current key, or no key yet)."""
        key = bytes(msg.secret_key)
        self.key = None if not any(key) else key
        self._last_out = max(self._last_out, int(msg.initial_timestamp))
        self._streams.clear()
        self.counters["setup_signing"] += 1
