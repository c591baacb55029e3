"""Provisioning the fleet key over the air: SETUP_SIGNING to every vehicle, then a signed round trip.

SETUP_SIGNING has no acknowledgement, so it is sent a few times; the proof that a vehicle took the key
is a new, signed link to it: its HEARTBEAT must verify under the key and a signed REQUEST_MESSAGE must
be acknowledged by a signed COMMAND_ACK. PX4 and ArduPilot both accept SETUP_SIGNING (PX4 on any link
while it has no key; ArduPilot from the GCS link).
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence

from mavformation.bridge.codec import AUTOPILOT_COMPID
from mavformation.bridge.fleet import Fleet
from mavformation.bridge.link_types import LinkOptions
from mavformation.bridge.signing import SigningKey, now_ticks

SETUPS = 3  # SETUP_SIGNING copies per vehicle (no ACK exists; datagrams may be lost)
AUTOPILOT_VERSION = 148


async def push_key(key: SigningKey, endpoints: str | Sequence[str], sysids: Sequence[int], *,
                   timeout_s: float = 10.0) -> list[str]:
    """Give every vehicle `key`; one line per vehicle saying it answered signed. LinkError otherwise."""
    fleet = await Fleet.open(endpoints, sysids, discovery_timeout_s=timeout_s)
    try:
        for _ in range(SETUPS):
            for i in range(len(fleet)):
                link = fleet.link(i)
                codec = link.codec
                setup = codec.mav.setup_signing_encode(link.sysid, AUTOPILOT_COMPID, key.secret, now_ticks())
                link.send_frame(codec.encode(setup))
            await asyncio.sleep(0.2)
    finally:
        await fleet.close()
    signed = await Fleet.open(endpoints, sysids, options=LinkOptions(signing=key),
                              discovery_timeout_s=timeout_s)
    try:
        for i in range(len(signed)):
            await signed.link(i).request_message(AUTOPILOT_VERSION)
        links = [signed.link(i) for i in range(len(signed))]
        return [f"{link.name}: signed round trip ok ({link.codec.stats.signed_in} signed frames verified)"
                for link in links]
    finally:
        await signed.close()
        key.save()
