"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) answered the way an autopilot without those files answers it.

The sim has no file system. Ground stations try FTP first for bulk transfers — MAVProxy and QGC fetch
``@PARAM/param.pck`` and component metadata that way — and fall back to the plain protocols only when
the request fails. Without an answer they wait out their FTP timeout (about 12 s in MAVProxy) before
downloading the parameter list, so every request is answered at once: session teardown with ACK (there
is nothing to tear down), anything else with NAK ``FileNotFound`` for opens and listings, ``UnknownCommand``
otherwise — the replies the MAVLink FTP spec gives for a missing file and an unsupported opcode.
"""

from __future__ import annotations

import struct
from typing import Any

from .wire import mavlink

_HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst_complete, pad, offset
OP_TERMINATE_SESSION, OP_RESET_SESSIONS = 1, 2
OP_LIST_DIRECTORY, OP_OPEN_FILE_RO, OP_OPEN_FILE_WO, OP_CREATE_FILE = 3, 4, 11, 6
OP_LIST_DIRECTORY_WITH_TIME = 16
OP_ACK, OP_NAK = 128, 129
ERR_UNKNOWN_COMMAND, ERR_FILE_NOT_FOUND = 7, 10
_NOT_FOUND_OPS = frozenset(
    {OP_LIST_DIRECTORY, OP_OPEN_FILE_RO, OP_OPEN_FILE_WO, OP_CREATE_FILE, OP_LIST_DIRECTORY_WITH_TIME}
)


def ftp_reply(msg: Any, peer: tuple[int, int]) -> Any | None:
    """The FILE_TRANSFER_PROTOCOL answer to one request (None for a malformed or reply-type payload)."""
    payload = bytes(msg.payload)
    if len(payload) < _HEADER.size:
        return None
    seq, session, opcode, _, _, _, _, offset = _HEADER.unpack_from(payload)
    if opcode in (OP_ACK, OP_NAK):
        return None  # a reply, not a request: not ours to answer
    if opcode in (OP_TERMINATE_SESSION, OP_RESET_SESSIONS):
        result, data = OP_ACK, b""
    else:
        result = OP_NAK
        data = bytes((ERR_FILE_NOT_FOUND if opcode in _NOT_FOUND_OPS else ERR_UNKNOWN_COMMAND,))
    header = _HEADER.pack((seq + 1) & 0xFFFF, session, result, len(data), opcode, 0, 0, offset)
    body = (header + data).ljust(251, b"\0")
    return mavlink.MAVLink_file_transfer_protocol_message(0, peer[0], peer[1], list(body))
