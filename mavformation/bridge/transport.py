"""The byte pipes under a vehicle link: UDP listen (udpin), UDP send-first (udpout), TCP client (tcpout),
serial port (serial: a telemetry radio, an autopilot's USB).

Each transport hands received bytes to a callback and offers a synchronous `send(bytes)` (a non-blocking
`sendto`/`write`), so the control path never awaits. Framing stays in the codec: datagrams are parsed
one by one, TCP as a stream.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
from collections.abc import Callable
from typing import Any, Protocol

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


class UdpTransport:
    """udpin: bind HOST:PORT and reply to the sender. udpout: ephemeral socket sending to HOST:PORT.

    A plain non-blocking socket on the loop's reader callback, drained in one go: asyncio's datagram
    transport reads a single datagram per loop iteration, which drops telemetry at high rates (a sim at
    speed-up 20 sends a few thousand datagrams per second per vehicle).
    """

    RECEIVE_BUFFER_BYTES = 4 << 20
    MAX_DATAGRAMS_PER_WAKEUP = 256  # bounded (~5 ms of parsing) so busy links cannot starve the control loop

    def __init__(self, sock: socket.socket, receiver: Receiver, remote: Address | None, fixed: bool,
                 name: str) -> None:
        self._sock = sock
        self._receiver = receiver
        self._remote = remote
        self._fixed = fixed
        self._name = name
        self._loop = asyncio.get_running_loop()
        self._closed = False
        self.send_errors = 0
        self._loop.add_reader(sock.fileno(), self._drain)

    @classmethod
    def bind(cls, local: Address, receiver: Receiver, remote: Address | None, name: str) -> UdpTransport:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setblocking(False)
            with contextlib.suppress(OSError):  # a smaller buffer than asked for is still usable
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, cls.RECEIVE_BUFFER_BYTES)
            sock.bind(local)
        except OSError:
            sock.close()
            raise
        return cls(sock, receiver, remote, fixed=remote is not None, name=name)

    @property
    def remote(self) -> Address | None:
        return self._remote

    @property
    def local(self) -> Address:
        host, port = self._sock.getsockname()[:2]
        return (str(host), int(port))

    def _drain(self) -> None:
        for _ in range(self.MAX_DATAGRAMS_PER_WAKEUP):
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                # ICMP port unreachable and the like: the peer may come up later; keep the socket
                logger.debug("%s: socket error %s", self._name, exc)
                return
            self._receiver(data, (str(addr[0]), int(addr[1])), True)

    def send(self, data: bytes) -> bool:
        return self.send_to(data, self._remote)

    def send_to(self, data: bytes, remote: Address | None) -> bool:
        if remote is None or self._closed:
            return False
        try:
            self._sock.sendto(data, remote)
        except (BlockingIOError, InterruptedError):
            self.send_errors += 1  # socket buffer full: a setpoint is superseded by the next one anyway
            return False
        except OSError as exc:
            self.send_errors += 1
            logger.debug("%s: send failed: %s", self._name, exc)
            return False
        return True

    def adopt_remote(self, address: Address) -> None:
        if not self._fixed:
            self._remote = address

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._loop.remove_reader(self._sock.fileno())
            self._sock.close()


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

    @property
    def lost(self) -> bool:
        """The peer closed the connection (the link then reconnects)."""
        return self._protocol.closed

    def adopt_remote(self, address: Address) -> None:
        """A TCP peer is fixed."""

    def close(self) -> None:
        self._transport.close()


class SerialTransport:
    """A serial device (pyserial, so baud rates and USB adapters work the same on every OS), read on the
    loop's reader callback; a write the port cannot take at once is dropped and counted, like a full
    UDP buffer, so the control path never blocks on a slow radio."""

    READ_BYTES = 4096

    def __init__(self, port: Any, receiver: Receiver, name: str) -> None:
        self._port = port
        self._receiver = receiver
        self._name = name
        self._loop = asyncio.get_running_loop()
        self._closed = False
        self.send_errors = 0
        self._loop.add_reader(port.fileno(), self._drain)

    @classmethod
    def open(cls, device: str, baud: int, receiver: Receiver, name: str) -> SerialTransport:
        import serial  # noqa: PLC0415 - only serial endpoints need pyserial

        try:
            port = serial.Serial(device, baud, timeout=0, write_timeout=0)
        except (serial.SerialException, ValueError) as exc:
            raise OSError(str(exc)) from exc
        return cls(port, receiver, name)

    @property
    def remote(self) -> Address | None:
        return None

    def _drain(self) -> None:
        try:
            data = self._port.read(self.READ_BYTES)
        except OSError as exc:  # pyserial's SerialException is an OSError: the device went away
            logger.warning("%s: serial read failed (%s); closing", self._name, exc)
            self.close()
            return
        if data:
            self._receiver(bytes(data), None, False)

    def send(self, data: bytes) -> bool:
        if self._closed:
            return False
        try:
            self._port.write(data)
        except OSError as exc:  # includes a write timeout: the radio's buffer is full
            self.send_errors += 1
            logger.debug("%s: serial write failed: %s", self._name, exc)
            return False
        return True

    def adopt_remote(self, address: Address) -> None:
        """A serial peer is fixed."""

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._loop.remove_reader(self._port.fileno())
            self._port.close()


async def _resolve(endpoint: Endpoint) -> Address:
    loop = asyncio.get_running_loop()
    try:
        infos = await loop.getaddrinfo(endpoint.host, endpoint.port, family=socket.AF_INET)
    except OSError as exc:
        raise LinkError(f"{endpoint.url}: cannot resolve host {endpoint.host!r}: {exc}") from exc
    host, port = infos[0][4][:2]
    return (str(host), int(port))


async def open_transport(endpoint: Endpoint, receiver: Receiver
                         ) -> UdpTransport | TcpTransport | SerialTransport:
    """Open the pipe for `endpoint`; LinkError (naming the URL) if the OS refuses."""
    loop = asyncio.get_running_loop()
    name = endpoint.url
    try:
        if endpoint.scheme == "serial":
            return SerialTransport.open(endpoint.host, endpoint.port, receiver, name)
        if endpoint.scheme == "udpin":
            return UdpTransport.bind((endpoint.host, endpoint.port), receiver, None, name)
        remote = await _resolve(endpoint)
        if endpoint.scheme == "udpout":
            local_host = "127.0.0.1" if remote[0].startswith("127.") else "0.0.0.0"
            return UdpTransport.bind((local_host, 0), receiver, remote, name)
        stream = _Stream(receiver, name)
        tcp, _ = await loop.create_connection(lambda: stream, remote[0], remote[1])
        return TcpTransport(tcp, stream, remote)
    except OSError as exc:
        raise LinkError(f"{name}: cannot open ({exc})") from exc
