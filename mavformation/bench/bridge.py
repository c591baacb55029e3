"""bridge: per-message cost of the MAVLink bridge (decode paths, loopback receive, setpoint send, snapshot).

Prints microseconds per operation: pymavlink parsing vs the bridge's fast path for the high-rate
telemetry, a real loopback UDP link ingesting LOCAL_POSITION_NED datagrams (sendto + receive + state
update), `send_setpoint`, and `VehicleLink.state()`. The sizing rule of thumb: a fleet at speed-up K
with N vehicles streaming LOCAL_POSITION_NED at R Hz costs N * K * R * (receive µs) per wall second.

The signing table repeats the link measurements with a MAVLink 2 signing key on both ends and prices one
control tick of the ground at 7 vehicles: per vehicle 1.25 LOCAL_POSITION_NED received (the flight asks
for 1.25 x the control rate), one setpoint sent and one state read, unsigned vs signed.
"""

from __future__ import annotations

import argparse
import asyncio
import functools
import os
import socket
import time
from collections.abc import Callable

import numpy as np

from mavformation.bridge.codec import Codec
from mavformation.bridge.link import VehicleLink
from mavformation.bridge.link_types import LinkOptions
from mavformation.bridge.signing import SigningKey
from mavformation.state import Setpoint


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--messages", type=int, default=20000, help="messages per measurement")


def _per_call_us(fn: Callable[[], object], count: int) -> float:
    start = time.perf_counter()
    for _ in range(count):
        fn()
    return (time.perf_counter() - start) / count * 1e6


def _decode_rows(count: int) -> list[tuple[str, float, float]]:
    vehicle = Codec(1, 1)
    samples = {
        "LOCAL_POSITION_NED": vehicle.encode(
            vehicle.mav.local_position_ned_encode(1234, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3)
        ),
        "GLOBAL_POSITION_INT": vehicle.encode(
            vehicle.mav.global_position_int_encode(1234, 473977420, 85455940, 493000, 5000, 10, -20, 3, 9000)
        ),
        "HEARTBEAT": vehicle.encode(vehicle.mav.heartbeat_encode(2, 12, 157, 0x00060000, 4)),
    }
    rows = []
    for name, frame in samples.items():
        slow, fast = Codec(), Codec()
        slow_us = _per_call_us(functools.partial(slow.parse, frame), count)
        fast_us = _per_call_us(functools.partial(fast.parse_datagram, frame), count)
        rows.append((name, slow_us, fast_us))
    return rows


TICK_VEHICLES = 7
POSITIONS_PER_TICK = 1.25  # LOCAL_POSITION_NED at 1.25 x the control rate (runtime/flight.py)
ROUNDS = 3


async def _link_rows(count: int, key: SigningKey | None = None) -> list[tuple[str, float]]:
    vehicle = Codec(1, 1, signing=key)
    link = VehicleLink("udpin://127.0.0.1:0", options=LinkOptions(signing=key))
    await link.open()
    assert link.local_address is not None
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 22)
    sender.bind(("127.0.0.1", 0))
    sender.sendto(vehicle.encode(vehicle.mav.heartbeat_encode(2, 12, 1, 0x03040000, 3)), link.local_address)
    await link.wait_discovered(5.0)
    frames = [vehicle.encode(vehicle.mav.local_position_ned_encode(k, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0))
              for k in range(count)]
    start = time.perf_counter()
    batch = 200  # stay well inside the socket buffers; yield so the link reads each batch
    for k in range(0, count, batch):
        for frame in frames[k : k + batch]:
            sender.sendto(frame, link.local_address)
        await asyncio.sleep(0)
    await link.wait_for(lambda: link.telemetry.local_count >= count, 10.0)
    receive_us = (time.perf_counter() - start) / max(link.telemetry.local_count, 1) * 1e6
    received = link.telemetry.local_count
    setpoint = Setpoint(1, np.array([1.0, 2.0, -3.0]), np.array([0.5, 0.0, 0.0]), np.zeros(3))
    send_us = _per_call_us(lambda: link.send_setpoint(setpoint), min(count, 5000))
    state_us = _per_call_us(link.state, count)
    await link.close()
    sender.close()
    return [
        (f"loopback receive of LOCAL_POSITION_NED ({received}/{count} arrived), incl. sendto", receive_us),
        ("send_setpoint (pack + sendto)", send_us),
        ("VehicleLink.state()", state_us),
    ]


def _signing_rows(count: int) -> list[tuple[str, float | None, float]]:
    """(operation, unsigned µs or None, signed µs): sign, verify + decode, the links, one ground tick."""
    key = SigningKey(os.urandom(32))
    plain, signer = Codec(1, 1), Codec(1, 1, signing=key)
    lpn = plain.mav.local_position_ned_encode(1234, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3)
    stream = key.stream()
    unsigned_frame = plain.encode(lpn)
    sign_us = _per_call_us(functools.partial(stream.sign, unsigned_frame), count)
    frames = iter([signer.encode(lpn) for _ in range(count)])  # each verifies once (no replays)
    ground = Codec(signing=key)
    verify_us = _per_call_us(lambda: ground.parse_datagram(next(frames)), count)
    decode_us = _per_call_us(functools.partial(Codec().parse_datagram, unsigned_frame), count)
    # alternated and the best of ROUNDS kept: on a shared box the load moves between two measurements
    runs: list[list[list[tuple[str, float]]]] = [[], []]
    for _ in range(ROUNDS):
        runs[0].append(asyncio.run(_link_rows(count)))
        runs[1].append(asyncio.run(_link_rows(count, key)))
    unsigned, signed = ([(rows[0][k][0], min(r[k][1] for r in rows)) for k in range(len(rows[0]))]
                        for rows in runs)
    rows: list[tuple[str, float | None, float]] = [
        ("sign one frame (CRC + SHA-256)", None, sign_us),
        ("parse_datagram of LOCAL_POSITION_NED (verify + decode)", decode_us, verify_us),
    ]
    rows += [(name.split(" (")[0], a, b) for (name, a), (_, b) in zip(unsigned, signed, strict=True)]

    def tick(link: list[tuple[str, float]]) -> float:
        receive, send, state = (us for _, us in link)
        return TICK_VEHICLES * (POSITIONS_PER_TICK * receive + send + state)

    rows.append((f"ground tick at {TICK_VEHICLES} vehicles", tick(unsigned), tick(signed)))
    return rows


def run(args: argparse.Namespace) -> int:
    print("| message | pymavlink parse [µs] | bridge parse_datagram [µs] |")
    print("|---|---|---|")
    for name, slow_us, fast_us in _decode_rows(args.messages):
        print(f"| {name} | {slow_us:.2f} | {fast_us:.2f} |")
    print()
    print("| operation | µs per call |")
    print("|---|---|")
    for name, us in asyncio.run(_link_rows(args.messages)):
        print(f"| {name} | {us:.2f} |")
    print()
    print("| MAVLink 2 signing | unsigned [µs] | signed [µs] | signing adds |")
    print("|---|---|---|---|")
    for name, plain_us, signed_us in _signing_rows(args.messages):
        extra = "" if plain_us is None else f"{100.0 * (signed_us / plain_us - 1.0):+.1f} %"
        print(f"| {name} | {'' if plain_us is None else f'{plain_us:.2f}'} | {signed_us:.2f} | {extra} |")
    return 0
