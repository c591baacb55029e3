"""The byte pipes under a vehicle link: UDP listen (udpin), UDP send-first (udpout), TCP client (tcpout).

Each transport hands received bytes to a callback and offers a synchronous `send(bytes)` (a non-blocking
`sendto`/`write`), so the control path never awaits. Framing stays in the codec: datagrams are parsed
one by one, TCP as a stream.
"""

from __future__ import annotations

import asyncio
import logging
import socket
from collections.abc import Callable
from typing import Protocol

from mavformation.bridge.endpoints import Endpoint
from mavformation.errors import LinkError

logger = logging.getLogger(__name__)

Address = tuple[str, int]
# (data, source address or None for streams, is_datagram)
Receiver = Callable[[bytes, Address | None, bool], None]


class Transport(Protocol):
    @property
    def remote(self) -> Address | None: ...

    def send(self, data: bytes) -> bool:
        """Queue `data` for the peer; False if there is no peer (yet) or the pipe is closed."""
        ...

    def adopt_remote(self, address: Address) -> None:
        """udpin: answer this address from now on (the vehicle's latest source)."""
        ...

    def close(self) -> None: ...


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, receiver: Receiver, name: str) -> None:
        self._receiver = receiver
        self._name = name

    def datagram_received(self, data: bytes, addr: tuple[str | object, ...]) -> None:
        self._receiver(data, (str(addr[0]), int(str(addr[1]))), True)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable etc.: the peer may come up later; keep the socket
        logger.debug("%s: socket error %s", self._name, exc)


class UdpTransport:
    """udpin: bind HOST:PORT and reply to the sender. udpout: ephemeral socket sending to HOST:PORT."""

    def __init__(self, transport: asyncio.DatagramTransport, remote: Address | None, fixed: bool) -> None:
        self._transport = transport
        self._remote = remote
        self._fixed = fixed

    @property
    def remote(self) -> Address | None:
        return self._remote

    @property
    def local(self) -> Address:
        host, port = self._transport.get_extra_info("sockname")[:2]
        return (str(host), int(port))

    def send(self, data: bytes) -> bool:
        if self._remote is None or self._transport.is_closing():
            return False
        self._transport.sendto(data, self._remote)
        return True

    def adopt_remote(self, address: Address) -> None:
        if not self._fixed:
            self._remote = address

    def close(self) -> None:
        self._transport.close()


class _Stream(asyncio.Protocol):
    def __init__(self, receiver: Receiver, name: str) -> None:
        self._receiver = receiver
        self._name = name
        self.closed = False

    def data_received(self, data: bytes) -> None:
        self._receiver(data, None, False)

    def connection_lost(self, exc: Exception | None) -> None:
        self.closed = True
        logger.warning("%s: TCP connection closed (%s)", self._name, exc or "by peer")


class TcpTransport:
    def __init__(self, transport: asyncio.Transport, protocol: _Stream, remote: Address) -> None:
        self._transport = transport
        self._protocol = protocol
        self._remote = remote

    @property
    def remote(self) -> Address | None:
        return self._remote

    def send(self, data: bytes) -> bool:
        if self._protocol.closed or self._transport.is_closing():
            return False
        self._transport.write(data)
        return True

    def adopt_remote(self, address: Address) -> None:
        """A TCP peer is fixed."""

    def close(self) -> None:
        self._transport.close()


async def _resolve(endpoint: Endpoint) -> Address:
    loop = asyncio.get_running_loop()
    try:
        infos = await loop.getaddrinfo(endpoint.host, endpoint.port, family=socket.AF_INET)
    except OSError as exc:
        raise LinkError(f"{endpoint.url}: cannot resolve host {endpoint.host!r}: {exc}") from exc
    host, port = infos[0][4][:2]
    return (str(host), int(port))


async def open_transport(endpoint: Endpoint, receiver: Receiver) -> UdpTransport | TcpTransport:
    """Open the pipe for `endpoint`; LinkError (naming the URL) if the OS refuses."""
    loop = asyncio.get_running_loop()
    name = endpoint.url
    try:
        if endpoint.scheme == "udpin":
            dgram, _ = await loop.create_datagram_endpoint(
                lambda: _Datagrams(receiver, name), local_addr=(endpoint.host, endpoint.port),
                family=socket.AF_INET,
            )
            return UdpTransport(dgram, None, fixed=False)
        remote = await _resolve(endpoint)
        if endpoint.scheme == "udpout":
            local_host = "127.0.0.1" if remote[0].startswith("127.") else "0.0.0.0"
            dgram, _ = await loop.create_datagram_endpoint(
                lambda: _Datagrams(receiver, name), local_addr=(local_host, 0), family=socket.AF_INET
            )
            return UdpTransport(dgram, remote, fixed=True)
        stream = _Stream(receiver, name)
        tcp, _ = await loop.create_connection(lambda: stream, remote[0], remote[1])
        return TcpTransport(tcp, stream, remote)
    except OSError as exc:
        raise LinkError(f"{name}: cannot open ({exc})") from exc
