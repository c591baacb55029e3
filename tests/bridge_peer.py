"""A scripted MAVLink vehicle on a loopback UDP socket, for the bridge's link and fleet tests.

It is a real pymavlink endpoint driven by the test, so it can misbehave on demand (drop commands,
answer late, refuse, go silent) - behaviour no healthy autopilot produces when asked.
"""

from __future__ import annotations

import asyncio
import random
from collections.abc import Awaitable, Callable, Coroutine
from typing import Any, cast

from mavformation.bridge.codec import Codec
from mavformation.bridge.link_types import LinkOptions
from mavformation.bridge.px4 import custom_mode_of
from mavformation.state import FlightMode

FAST = LinkOptions(command_timeout_s=0.15, command_deadline_s=1.0, refusal_grace_s=0.3, stale_timeout_s=0.6,
                   heartbeat_period_s=0.1)
Reply = Callable[["Peer", Any], Awaitable[None] | None]


def run(coro: Coroutine[Any, Any, None], timeout_s: float = 20.0) -> None:
    asyncio.run(asyncio.wait_for(coro, timeout_s))


class Peer(asyncio.DatagramProtocol):
    """A scripted vehicle (sysid/compid 1 by default) on a loopback UDP socket.

    `loss` / `delay_s` impair both directions (seeded by `seed`): each datagram is dropped with
    probability `loss`, the others delivered `delay_s` later.
    """

    def __init__(self, sysid: int = 1, autopilot: int = 12, *, loss: float = 0.0, delay_s: float = 0.0,
                 seed: int = 0) -> None:
        self.loss = loss
        self.delay_s = delay_s
        self.rng = random.Random(seed * 1000 + sysid)
        self.dropped = 0
        self.codec = Codec(sysid, 1)
        self.autopilot = autopilot
        self.base_mode = 1
        self.custom_mode = custom_mode_of(FlightMode.HOLD)
        self.received: list[Any] = []
        self.handlers: dict[str, Reply] = {}
        self.remote: tuple[str, int] | None = None
        self.transport: asyncio.DatagramTransport | None = None
        self.beating = True
        self.params: dict[str, tuple[float, int]] = {}
        self.tasks: set[asyncio.Future[Any]] = set()
        self.clock_rate = 1.0
        self.position_ned_m = (1.0, 2.0, -3.0)

    @classmethod
    async def start(cls, **kwargs: Any) -> Peer:
        peer = cls(**kwargs)
        await asyncio.get_running_loop().create_datagram_endpoint(lambda: peer, local_addr=("127.0.0.1", 0))
        return peer

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    @property
    def port(self) -> int:
        assert self.transport is not None
        return int(self.transport.get_extra_info("sockname")[1])

    def _impaired(self) -> bool:
        """True if this datagram is lost."""
        if self.loss and self.rng.random() < self.loss:
            self.dropped += 1
            return True
        return False

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self.remote = (str(addr[0]), int(addr[1]))
        if self._impaired():
            return
        if self.delay_s:
            asyncio.get_running_loop().call_later(self.delay_s, self._handle, data)
        else:
            self._handle(data)

    def _handle(self, data: bytes) -> None:
        for msg in self.codec.parse_datagram(data):
            self.received.append(msg)
            handler = self.handlers.get(msg.get_type())
            if handler is not None:
                result = handler(self, msg)
                if asyncio.iscoroutine(result):
                    self.tasks.add(asyncio.ensure_future(result))

    def send(self, msg: Any) -> None:
        assert self.transport is not None and self.remote is not None
        frame, remote, transport = self.codec.encode(msg), self.remote, self.transport
        if self._impaired():
            return
        if self.delay_s:
            asyncio.get_running_loop().call_later(
                self.delay_s, lambda: None if transport.is_closing() else transport.sendto(frame, remote))
        else:
            transport.sendto(frame, remote)

    def heartbeat(self) -> None:
        self.send(self.codec.mav.heartbeat_encode(2, self.autopilot, self.base_mode, self.custom_mode, 3))

    def ack(self, command: int, result: int) -> None:
        self.send(self.codec.mav.command_ack_encode(command, result, 0, 0, 245, 190))

    async def beat_forever(self, period_s: float = 0.05) -> None:
        """HEARTBEAT + LOCAL_POSITION_NED every period; time_boot_ms runs `clock_rate` times real time."""
        loop = asyncio.get_running_loop()
        start = loop.time()
        while True:
            if self.beating and self.remote is not None:
                self.heartbeat()
                boot_ms = int(1000 + 1000 * self.clock_rate * (loop.time() - start))
                x, y, z = self.position_ned_m
                self.send(self.codec.mav.local_position_ned_encode(boot_ms, x, y, z, 0.1, 0.2, -0.3))
            await asyncio.sleep(period_s)

    def of_type(self, kind: str) -> list[Any]:
        return [m for m in self.received if m.get_type() == kind]
