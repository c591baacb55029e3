"""The link's guards without a key, over loopback UDP with scripted pymavlink vehicles: binding to the
discovering address against an impostor, the position plausibility gate, and a lone contradicting
HEARTBEAT that has to be repeated."""

from __future__ import annotations

import asyncio

import pytest

from mavformation.bridge.link import VehicleLink
from tests.bridge_peer import FAST, Peer, run

pytestmark = pytest.mark.integration


async def _udpin_pair() -> tuple[VehicleLink, Peer]:
    link = VehicleLink("udpin://127.0.0.1:0", options=FAST)
    await link.open()
    assert link.local_address is not None
    peer = await Peer.start(sysid=1)
    peer.remote = link.local_address
    peer.heartbeat()
    assert await link.wait_discovered(5.0) == 1
    return link, peer


async def _close(link: VehicleLink, *peers: Peer) -> None:
    await link.close()
    for peer in peers:
        assert peer.transport is not None
        peer.transport.close()


def test_an_impostor_from_another_address_is_dropped_and_never_answered() -> None:
    async def main() -> None:
        link, peer = await _udpin_pair()
        impostor = await Peer.start(sysid=1)
        impostor.remote = link.local_address
        for k in range(20):
            impostor.send(impostor.codec.mav.local_position_ned_encode(9000 + k, 80.0, -60.0, -3.0, 0, 0, 0))
            impostor.heartbeat()
        peer.send(peer.codec.mav.local_position_ned_encode(5000, 1.0, 2.0, -3.0, 0, 0, 0))
        assert await link.wait_for(lambda: link.telemetry.local_count == 1, 5.0)
        await asyncio.sleep(0.4)  # several GCS heartbeats (every 0.1 s) go out meanwhile
        assert link.telemetry.position_ned_m == (1.0, 2.0, -3.0)
        assert link.guard.wrong_address == 40
        assert impostor.of_type("HEARTBEAT") == [] and peer.of_type("HEARTBEAT")
        await _close(link, peer, impostor)

    run(main())


def test_an_impossible_jump_is_not_believed_and_the_real_track_passes() -> None:
    async def main() -> None:
        link, peer = await _udpin_pair()
        send = peer.codec.mav.local_position_ned_encode
        peer.send(send(1000, 1.0, 2.0, -3.0, 0, 0, 0))
        peer.send(send(1100, 60.0, 2.0, -3.0, 0, 0, 0))  # 59 m in 0.1 s
        peer.send(send(1200, 1.5, 2.0, -3.0, 0, 0, 0))  # the real vehicle, 0.5 m on
        peer.send(send(1300, float("nan"), 2.0, -3.0, 0, 0, 0))
        tel = link.telemetry
        assert await link.wait_for(lambda: (link.guard.implausible, tel.local_count) == (2, 2), 5.0)
        assert link.telemetry.position_ned_m == (1.5, 2.0, -3.0) and link.telemetry.local_time_ms == 1200
        await _close(link, peer)

    run(main())


def test_a_lone_contradicting_heartbeat_must_be_repeated() -> None:
    async def main() -> None:
        link, peer = await _udpin_pair()
        peer.base_mode = 129  # armed
        peer.heartbeat()
        peer.heartbeat()
        assert await link.wait_for(lambda: link.armed and link.heartbeat_repeated, 5.0)
        peer.base_mode = 1  # one forged "disarmed"
        peer.heartbeat()
        assert await link.wait_for(lambda: not link.armed, 5.0)
        assert not link.heartbeat_repeated  # the loop does not abort on it
        peer.heartbeat()
        assert await link.wait_for(lambda: link.heartbeat_repeated, 5.0)  # repeated: now it is real
        await _close(link, peer)

    run(main())
