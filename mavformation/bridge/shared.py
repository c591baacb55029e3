"""One endpoint shared by several vehicles, demultiplexed by MAVLink system id.

Every PX4 SITL instance sends its GCS link to 14550; a telemetry radio or mavlink-router puts a whole
fleet on one port — a UDP port or a serial device. `SharedUdpEndpoint` owns that transport and hands
each datagram to the link of the vehicle whose sysid is in the first frame's header; a byte stream
(serial, TCP) is first cut into frames (`FrameSplitter`), each routed by its own header. Each vehicle
keeps its own parser and its own reply address (the source its datagrams come from), through a
`UdpView` that looks like a transport.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from mavformation.bridge.endpoints import Endpoint
from mavformation.bridge.transport import (
    Address,
    Receiver,
    SerialTransport,
    TcpTransport,
    UdpTransport,
    open_transport,
)
from mavformation.errors import LinkError

logger = logging.getLogger(__name__)


def header_sysid(data: bytes) -> int | None:
    """The source system id in the header of the MAVLink frame `data` starts with (None if none)."""
    if len(data) >= 6 and data[0] == 0xFD:
        return data[5]
    if len(data) >= 4 and data[0] == 0xFE:
        return data[3]
    return None


class UdpView:
    """One vehicle's share of a `SharedUdpEndpoint` (the Transport protocol of `transport.py`)."""

    def __init__(self, owner: SharedUdpEndpoint, sysid: int, remote: Address | None) -> None:
        self._owner = owner
        self._sysid = sysid
        self._remote = remote
        self._fixed = remote is not None

    @property
    def remote(self) -> Address | None:
        return self._remote

    @property
    def local(self) -> Address:
        pipe = self._owner.transport
        if not isinstance(pipe, UdpTransport):
            raise LinkError(f"{self._owner.endpoint.url}: not a UDP endpoint")
        return pipe.local

    def send(self, data: bytes) -> bool:
        pipe = self._owner.transport
        return pipe.send_to(data, self._remote) if isinstance(pipe, UdpTransport) else pipe.send(data)

    def adopt_remote(self, address: Address) -> None:
        if not self._fixed:
            self._remote = address

    def close(self) -> None:
        self._owner.detach(self._sysid)


class FrameSplitter:
    """Cuts a byte stream into whole MAVLink frames (v1, v2, signed v2); bytes before a start marker are
    skipped. A corrupted length costs the frames it swallows: each piece still has its CRC checked by
    the link's parser, which drops what is not a frame."""

    def __init__(self) -> None:
        self._buffer = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        buf = self._buffer
        buf += data
        frames: list[bytes] = []
        i = 0
        while True:
            while i < len(buf) and buf[i] not in (0xFD, 0xFE):
                i += 1
            if i + 3 > len(buf):
                break
            size = 12 + buf[i + 1] + (13 if buf[i + 2] & 0x01 else 0) if buf[i] == 0xFD else 8 + buf[i + 1]
            if i + size > len(buf):
                break
            frames.append(bytes(buf[i:i + size]))
            i += size
        del buf[:i]
        return frames


class SharedUdpEndpoint:
    """An endpoint several vehicle links use (UDP, or a serial / TCP stream); closed when the last one
    detaches."""

    def __init__(self, endpoint: Endpoint) -> None:
        self.endpoint = endpoint
        self._transport: UdpTransport | TcpTransport | SerialTransport | None = None
        self._routes: dict[int, Receiver] = {}
        self._unknown: set[int | None] = set()
        self._splitter = FrameSplitter()

    @property
    def transport(self) -> UdpTransport | TcpTransport | SerialTransport:
        if self._transport is None:
            raise LinkError(f"{self.endpoint.url}: shared endpoint is not open")
        return self._transport

    async def attach(self, sysid: int, receiver: Receiver) -> UdpView:
        """Route `sysid`'s datagrams to `receiver`; opens the transport on first use."""
        if sysid in self._routes:
            raise LinkError(f"{self.endpoint.url}: sysid {sysid} is attached twice")
        if self._transport is None:
            self._transport = await open_transport(self.endpoint, self._route)
        self._routes[sysid] = receiver
        return UdpView(self, sysid, self._transport.remote if isinstance(self._transport, UdpTransport)
                       else None)

    def detach(self, sysid: int) -> None:
        self._routes.pop(sysid, None)
        if not self._routes and self._transport is not None:
            self._transport.close()
            self._transport = None

    def _route(self, data: bytes, source: Address | None, datagram: bool) -> None:
        for frame in (data,) if datagram else self._splitter.feed(data):
            sysid = header_sysid(frame)
            receiver: Callable[[bytes, Address | None, bool], None] | None = self._routes.get(sysid or -1)
            if receiver is not None:
                receiver(frame, source, True)  # a datagram or one whole frame: parsed on its own
            elif sysid not in self._unknown:
                self._unknown.add(sysid)
                logger.info("%s: ignoring frames from sysid %s (not in the fleet)", self.endpoint.url, sysid)
