"""One UDP endpoint shared by several vehicles, demultiplexed by MAVLink system id.

Every PX4 SITL instance sends its GCS link to 14550; a telemetry radio or mavlink-router puts a whole
fleet on one port. `SharedUdpEndpoint` owns that socket and hands each datagram to the link of the
vehicle whose sysid is in the first frame's header; each vehicle keeps its own parser and its own
reply address (the source its datagrams come from), through a `UdpView` that looks like a transport.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from mavformation.bridge.endpoints import Endpoint
from mavformation.bridge.transport import Address, Receiver, UdpTransport, open_transport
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
        return self._owner.udp.local

    def send(self, data: bytes) -> bool:
        return self._owner.udp.send_to(data, self._remote)

    def adopt_remote(self, address: Address) -> None:
        if not self._fixed:
            self._remote = address

    def close(self) -> None:
        self._owner.detach(self._sysid)


class SharedUdpEndpoint:
    """A udpin/udpout endpoint several vehicle links use; closed when the last one detaches."""

    def __init__(self, endpoint: Endpoint) -> None:
        if endpoint.scheme not in ("udpin", "udpout"):
            raise ValueError(f"{endpoint.url}: only UDP endpoints can be shared by several vehicles")
        self.endpoint = endpoint
        self._udp: UdpTransport | None = None
        self._routes: dict[int, Receiver] = {}
        self._unknown: set[int | None] = set()

    @property
    def udp(self) -> UdpTransport:
        if self._udp is None:
            raise LinkError(f"{self.endpoint.url}: shared endpoint is not open")
        return self._udp

    async def attach(self, sysid: int, receiver: Receiver) -> UdpView:
        """Route `sysid`'s datagrams to `receiver`; opens the socket on first use."""
        if sysid in self._routes:
            raise LinkError(f"{self.endpoint.url}: sysid {sysid} is attached twice")
        if self._udp is None:
            transport = await open_transport(self.endpoint, self._route)
            assert isinstance(transport, UdpTransport)  # udpin/udpout checked in __init__
            self._udp = transport
        self._routes[sysid] = receiver
        return UdpView(self, sysid, self._udp.remote)

    def detach(self, sysid: int) -> None:
        self._routes.pop(sysid, None)
        if not self._routes and self._udp is not None:
            self._udp.close()
            self._udp = None

    def _route(self, data: bytes, source: Address | None, datagram: bool) -> None:
        sysid = header_sysid(data)
        receiver: Callable[[bytes, Address | None, bool], None] | None = self._routes.get(sysid or -1)
        if receiver is not None:
            receiver(data, source, datagram)
        elif sysid not in self._unknown:
            self._unknown.add(sysid)
            logger.info("%s: ignoring datagrams from sysid %s (not in the fleet)", self.endpoint.url, sysid)
