"""MAVLink 2 message signing on the ground side: the key file, timestamps, signing and verifying frames.

A signed MAVLink 2 frame sets bit 0 of the incompat flags (covered by the CRC) and carries 13 more bytes:
link id (1), timestamp (6, units of 10 µs since 2015-01-01 UTC) and the first 6 bytes of
SHA-256(secret key + the frame up to and including the CRC + link id + timestamp). A receiver keeps the
newest timestamp per stream (link id, sysid, compid) and accepts only a newer one; a stream it has not
seen yet must be at most one minute behind its own clock. Unlike pymavlink's `check_signature`, a
stream's timestamp moves only after the signature checked out, so a forged frame cannot lock the real
sender out by claiming a far-future timestamp.

Timestamps are never reused (the spec's monotonic rule): each stream signs with max(now, last + 1), and
the last one of every link id is kept beside the key (`KEY.timestamps`), so the next run starts after it
even if the wall clock stepped back.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import stat
import time
from dataclasses import dataclass, field
from pathlib import Path

from fastcrc import crc16
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavformation.errors import MavformationError

IFLAG_SIGNED = 0x01
SIGNATURE_LEN = 13
KEY_BYTES = 32
_EPOCH_2015_S = 1420070400.0
_TICKS_PER_S = 100_000  # 10 µs units
REPLAY_WINDOW = 60 * _TICKS_PER_S  # how far behind our clock a new stream may start
# what the spec lets through unsigned: a radio modem injects RADIO_STATUS without knowing the key
UNSIGNED_ALLOWED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})


class KeyFileError(MavformationError):
    """A signing key file is missing, malformed or readable by others (names the file)."""


def now_ticks() -> int:
    """The signing clock now: 10 µs units since 2015-01-01 00:00 UTC."""
    return int((time.time() - _EPOCH_2015_S) * _TICKS_PER_S)


def new_key_file(path: Path) -> None:
    """Write a fresh random 32-byte key as 64 hex characters, mode 0600; refuses an existing file."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise KeyFileError(f"{path}: already exists (a key is never overwritten)") from None
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot create: {exc.strerror}") from None
    with os.fdopen(fd, "w") as out:
        out.write(secrets.token_hex(KEY_BYTES) + "\n")


def read_key(path: Path) -> bytes:
    """The 32-byte secret of a key file; KeyFileError if others may read it or it is not 64 hex chars."""
    try:
        mode = path.stat().st_mode
        text = path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise KeyFileError(f"{path}: cannot read the signing key: {exc}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise KeyFileError(f"{path}: signing key is accessible by group/others (mode "
                           f"{stat.S_IMODE(mode):04o}); run chmod 600 {path}")
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"{path}: a signing key is {2 * KEY_BYTES} hex characters")
    return key


_CRC_EXTRA: dict[int, bytes] = {i: bytes((cls.crc_extra,)) for i, cls in mavlink.mavlink_map.items()}


def is_signed(frame: bytes) -> bool:
    return len(frame) > 2 and frame[0] == 0xFD and bool(frame[2] & IFLAG_SIGNED)


def frame_msg_id(frame: bytes) -> int:
    """The message id of a MAVLink 2 or 1 frame."""
    if frame[0] == 0xFD:
        return frame[7] | (frame[8] << 8) | (frame[9] << 16)
    return frame[5]


@dataclass(slots=True)
class Stream:
    """One outgoing signed stream (one link id): signs frames with never-repeating timestamps."""

    key: bytes
    link_id: int
    last: int  # the newest timestamp used

    def sign(self, frame: bytes) -> bytes:
        """The signed form of an unsigned MAVLink 2 frame (incompat flag set, CRC redone, 13 bytes added)."""
        extra = _CRC_EXTRA.get(frame_msg_id(frame))
        if frame[0] != 0xFD or extra is None:
            raise ValueError("only MAVLink 2 frames of known messages can be signed")
        body = frame[1:2] + bytes((frame[2] | IFLAG_SIGNED,)) + frame[3:-2]
        crc = crc16.mcrf4xx(body + extra, 0xFFFF)
        self.last = max(now_ticks(), self.last + 1)
        signed = b"\xfd" + body + bytes((crc & 0xFF, crc >> 8))
        tail = bytes((self.link_id,)) + self.last.to_bytes(6, "little")
        return signed + tail + hashlib.sha256(self.key + signed + tail).digest()[:6]


@dataclass(slots=True)
class Verifier:
    """Checks incoming signed frames: signature, then the per-stream timestamp (replay) rule."""

    key: bytes
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)

    def check(self, frame: bytes) -> str | None:
        """None if `frame` (signed, complete) is authentic and new; else "bad_signature" or "replayed"."""
        if len(frame) < 12 + SIGNATURE_LEN:
            return "bad_signature"
        cut = len(frame) - 6
        if hashlib.sha256(self.key + frame[:cut]).digest()[:6] != frame[cut:]:
            return "bad_signature"
        link_id = frame[-SIGNATURE_LEN]
        stamp = int.from_bytes(frame[cut - 6:cut], "little")
        stream = (link_id, frame[5], frame[6])
        last = self.streams.get(stream)
        if (stamp <= last) if last is not None else (stamp + REPLAY_WINDOW < now_ticks()):
            return "replayed"
        self.streams[stream] = stamp
        return None


class SigningKey:
    """The fleet key of this process and its outgoing streams' timestamps (kept in `KEY.timestamps`)."""

    def __init__(self, secret: bytes, path: Path | None = None) -> None:
        if len(secret) != KEY_BYTES:
            raise ValueError(f"a signing key is {KEY_BYTES} bytes, got {len(secret)}")
        self.secret = secret
        self.path = path
        self._streams: dict[int, Stream] = {}
        self._stored = self._load()

    @classmethod
    def from_file(cls, path: Path) -> SigningKey:
        return cls(read_key(path), path)

    @property
    def state_path(self) -> Path | None:
        return None if self.path is None else self.path.with_name(self.path.name + ".timestamps")

    def _load(self) -> dict[int, int]:
        if self.state_path is None:
            return {}
        try:
            raw = json.loads(self.state_path.read_text(encoding="utf-8"))
            return {int(k): int(v) for k, v in raw.items()}
        except FileNotFoundError:
            return {}
        except (OSError, ValueError, AttributeError) as exc:
            raise KeyFileError(f"{self.state_path}: unreadable signing timestamps ({exc}); "
                               "delete it only if no frame was signed after the wall clock") from None

    def stream(self, link_id: int | None = None) -> Stream:
        """The outgoing stream of `link_id` (default: the next unused id), starting after its stored stamp."""
        if link_id is None:
            link_id = next(i for i in range(256) if i not in self._streams)
        if link_id not in self._streams:
            self._streams[link_id] = Stream(self.secret, link_id, self._stored.get(link_id, -1))
        return self._streams[link_id]

    def verifier(self) -> Verifier:
        return Verifier(self.secret)

    def save(self) -> None:
        """Persist the newest timestamp of every stream (atomically, mode 0600)."""
        target = self.state_path
        if target is None or not self._streams:
            return
        merged = {**self._stored, **{i: s.last for i, s in self._streams.items() if s.last >= 0}}
        tmp = target.with_name(target.name + ".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as out:
            json.dump({str(k): v for k, v in sorted(merged.items())}, out)
        os.replace(tmp, target)
        self._stored = merged
