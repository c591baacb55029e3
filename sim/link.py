"""Links of the simulated vehicles: UDP on the PX4 port scheme, TCP (ArduPilot), one shared radio port,
and seeded impairment.

A UDP link binds a local port and sends to a default remote port until a valid MAVLink frame arrives;
from then on it answers that frame's sender (PX4's "partner" behaviour, bound: `server.py` refuses other
senders while the partner is heard), so both `udpin` clients (that listen on 14540+i / 14550) and
`udpout` clients (that send to 14580+i / 18570+i) work.

Impairment is per vehicle and per direction ("up" = vehicle to ground, "down" = ground to vehicle):
a loss probability per datagram, a delay with uniform jitter (sim seconds), and outage windows in sim
time during which the vehicle neither sends nor hears anything. Each direction of each vehicle has its
own ``np.random.Generator`` seeded from (seed, vehicle, direction), so a run is reproducible.
"""

from __future__ import annotations

import asyncio
import logging
import math
import socket
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .wire import mavlink, new_codec

log = logging.getLogger(__name__)
Address = tuple[str, int]


@dataclass(frozen=True, slots=True)
class Impairment:
    """One direction's impairment: loss probability, delay and jitter in sim seconds, outage windows."""

    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    outages_s: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss <= 1.0:
            raise ValueError(f"loss probability must be in [0, 1], got {self.loss}")
        if (
            self.delay_s < 0.0
            or self.jitter_s < 0.0
            or (self.jitter_s > self.delay_s + 1e-12 and self.delay_s > 0)
        ):
            raise ValueError(
                f"delay/jitter must be >= 0 and jitter <= delay, got {self.delay_s}, {self.jitter_s}"
            )
        for t1, t2 in self.outages_s:
            if not t2 > t1 >= 0.0:
                raise ValueError(f"outage window must satisfy 0 <= t1 < t2, got {t1}, {t2}")

    @property
    def is_clear(self) -> bool:
        return self.loss == 0.0 and self.delay_s == 0.0 and not self.outages_s


class ImpairedPath:
    """Decides, per datagram, whether it is dropped and how long it is delayed."""

    def __init__(self, impairment: Impairment, rng: np.random.Generator) -> None:
        self.impairment = impairment
        self._rng = rng
        self._clear = impairment.is_clear
        self.dropped = 0

    def delay_or_drop(self, now_s: float) -> float | None:
        """None to drop the datagram, else its delay in sim seconds (0 = now)."""
        if self._clear:  # the common case, once per datagram: no generator, no RNG draw
            return 0.0
        imp = self.impairment
        if any(t1 <= now_s < t2 for t1, t2 in imp.outages_s) or (
            imp.loss > 0 and self._rng.random() < imp.loss
        ):
            self.dropped += 1
            return None
        if imp.delay_s == 0.0:
            return 0.0
        return max(0.0, imp.delay_s + imp.jitter_s * (2.0 * self._rng.random() - 1.0))


def path_pair(vehicle: int, seed: int, up: Impairment, down: Impairment) -> tuple[ImpairedPath, ImpairedPath]:
    """The (up, down) paths of one vehicle, each with its own seeded generator."""
    return (
        ImpairedPath(up, np.random.default_rng([seed, vehicle, 0])),
        ImpairedPath(down, np.random.default_rng([seed, vehicle, 1])),
    )


def receive_all(sock: socket.socket) -> tuple[list[tuple[bytes, Address]], int]:
    """Every datagram waiting on a non-blocking socket, and 1 if reading stopped on an error (an ICMP
    port-unreachable from an earlier send surfaces here), else 0."""
    datagrams: list[tuple[bytes, Address]] = []
    while True:
        try:
            data, addr = sock.recvfrom(65536)
        except (BlockingIOError, InterruptedError):
            return datagrams, 0
        except OSError:
            return datagrams, 1
        datagrams.append((data, addr))


class Link:
    """One MAVLink link of a vehicle (UDP or TCP): a parser for what arrives, a way to send frames."""

    def __init__(self, vehicle: int, row: int, name: str, sysid: int) -> None:
        self.vehicle = vehicle
        self.row = row
        self.name = name
        self.parser = new_codec(sysid, 1)
        self.send_errors = 0
        self.truncated = 0
        self.closed = False

    def send(self, frame: bytes) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def parse(self, data: bytes, datagram: bool) -> list[mavlink.MAVLink_message]:
        """Decode bytes; for datagrams a trailing partial frame is discarded (and counted)."""
        messages = self.parser.parse_buffer(data) or []
        if datagram and self.parser.buf_len() > 0:
            self.truncated += 1
            self.parser.buf = bytearray()
            self.parser.buf_index = 0
            self.parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        return messages


class UdpSocket:
    """A non-blocking UDP socket bound on ``bind`` that sends to ``default_remote`` until told otherwise
    (one vehicle's link, or the radio port carrying all of them)."""

    def __init__(self, bind: Address, default_remote: Address) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(bind)
        self.bound: Address = self.sock.getsockname()
        self.remote: Address = default_remote
        self.default_remote = default_remote
        self.send_errors = 0
        self.closed = False

    def send(self, frame: bytes) -> None:
        try:
            self.sock.sendto(frame, self.remote)
        except OSError:
            self.send_errors += 1

    def receive_all(self) -> list[tuple[bytes, Address]]:
        datagrams, failed = receive_all(self.sock)
        self.send_errors += failed
        return datagrams

    def close(self) -> None:
        self.closed = True
        self.sock.close()


class UdpLink(UdpSocket, Link):
    """A UDP link bound on ``bind``; sends to ``default_remote`` until it has heard a partner."""

    def __init__(
        self, vehicle: int, row: int, name: str, sysid: int, *, bind: Address, default_remote: Address
    ) -> None:
        Link.__init__(self, vehicle, row, name, sysid)
        UdpSocket.__init__(self, bind, default_remote)
        self.partner: Address | None = None  # the sender of the last valid frame, and when (wall s)
        self.partner_heard = -math.inf


class RadioPort(UdpSocket):
    """One UDP socket carrying every vehicle's link, as a telemetry radio or mavlink-router does: each
    vehicle's frames leave from it (with that vehicle's own sequence numbers), and what the ground sends
    is routed by each frame's target_system — 0 or no target (a GCS HEARTBEAT) reaches every vehicle.
    It sends to ``default_remote`` until it hears a partner, then answers the latest sender."""

    def __init__(self, *, bind: Address, default_remote: Address) -> None:
        super().__init__(bind, default_remote)
        self.links: dict[int, RadioLink] = {}  # by sysid
        self._parser = new_codec(0, 0)
        self.bad_frames = 0

    def route(self, data: bytes) -> list[tuple[RadioLink, bytes]]:
        """The frames of one datagram, each paired with every vehicle link it is for."""
        out: list[tuple[RadioLink, bytes]] = []
        for msg in self._parser.parse_buffer(data) or []:
            if msg.get_type() == "BAD_DATA":
                self.bad_frames += 1
                continue
            target = int(getattr(msg, "target_system", 0))
            links = self.links.values() if target == 0 else filter(None, [self.links.get(target)])
            out += [(link, bytes(msg.get_msgbuf())) for link in links]
        self._parser.buf = bytearray()  # a datagram never continues in the next one
        self._parser.buf_index = 0
        return out



class RadioLink(Link):
    """One vehicle's share of a ``RadioPort``."""

    def __init__(self, vehicle: int, row: int, sysid: int, port: RadioPort) -> None:
        super().__init__(vehicle, row, "radio", sysid)
        self.port = port
        port.links[sysid] = self

    def send(self, frame: bytes) -> None:
        self.port.send(frame)


class TcpLink(Link, asyncio.Protocol):
    """One accepted TCP connection (ArduPilot SERIAL0 style: 5760 + 10 i)."""

    def __init__(
        self,
        vehicle: int,
        row: int,
        sysid: int,
        on_data: Callable[[TcpLink, bytes], None],
        on_close: Callable[[TcpLink], None],
    ) -> None:
        Link.__init__(self, vehicle, row, "tcp", sysid)
        self._on_data = on_data
        self._on_close = on_close
        self.transport: asyncio.Transport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport

    def data_received(self, data: bytes) -> None:
        self._on_data(self, data)

    def connection_lost(self, exc: Exception | None) -> None:
        self.closed = True
        self._on_close(self)

    def send(self, frame: bytes) -> None:
        if self.transport is not None and not self.closed:
            if self.transport.get_write_buffer_size() > (1 << 20):
                self.send_errors += 1  # a client that does not read: drop rather than grow without bound
                return
            self.transport.write(frame)
