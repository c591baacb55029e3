"""The simulator's side of link security over real loopback UDP: a bound partner that garbage and
strangers cannot take, signed commands (a replay and an unsigned one ignored), SETUP_SIGNING through
`mavformation keys push`, PARAM_SET range checks."""

from __future__ import annotations

import asyncio
import socket
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavformation.bridge import Fleet
from mavformation.bridge.codec import Codec
from mavformation.bridge.link_types import LinkOptions
from mavformation.bridge.signing import SigningKey, new_key_file, now_ticks
from mavformation.cli import main
from mavformation.errors import LinkError
from tests.conftest import StartSim
from tests.support import HOST

pytestmark = pytest.mark.integration


def _socket(port: int = 0) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((HOST, port))
    sock.settimeout(10.0)  # a hang guard, never a measurement
    return sock


def _until(sock: socket.socket, reader: Codec, done: Callable[[Any], bool]) -> list[Any]:
    """Every message read up to and including the first one `done` accepts (a sentinel the test asked
    for after what it checks: loopback keeps the sim's answers in order, so what did not come before the
    sentinel was never sent). The socket's 10 s timeout only ends a hang."""
    got: list[Any] = []
    while True:
        data = sock.recvfrom(65535)[0]
        for m in reader.parse_datagram(data):
            got.append(m)
            if done(m):
                return got


def _is(kind: str) -> Callable[[Any], bool]:
    return lambda m: m.get_type() == kind


def _vehicle_port(ready: dict[str, object], index: int = 0) -> tuple[str, int]:
    vehicles = ready["vehicles"]
    assert isinstance(vehicles, list)
    host, port = vehicles[index]["offboard"]["bind"].split(":")
    return host, int(port)


def _gcs(mav: mavlink.MAVLink) -> bytes:
    return bytes(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav))


def test_the_partner_stays_bound_against_garbage_and_a_second_sender(sim: StartSim) -> None:
    s = sim(1)
    vehicle = _vehicle_port(s.ready)
    ground, stranger = _socket(s.base), _socket()
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    reader = Codec()
    ground.sendto(_gcs(mav), vehicle)
    _until(ground, reader, _is("HEARTBEAT"))
    stranger.sendto(b"\x00 not mavlink at all \xff" * 3, vehicle)
    stranger.sendto(_gcs(mavlink.MAVLink(None, srcSystem=245, srcComponent=190)), vehicle)
    # then the partner asks for something: its answer comes after whatever the stranger's frames caused,
    # and telemetry after the answer still flows to the partner
    ground.sendto(bytes(mav.param_request_read_encode(1, 1, b"MPC_XY_VEL_MAX", -1).pack(mav)), vehicle)
    _until(ground, reader, _is("PARAM_VALUE"))
    _until(ground, reader, _is("LOCAL_POSITION_NED"))
    stranger.setblocking(False)
    with pytest.raises(BlockingIOError):  # ... and never moved to the stranger
        stranger.recvfrom(65535)


def test_signed_commands_answered_replays_and_unsigned_ignored(sim: StartSim, tmp_path: Path) -> None:
    key_path = tmp_path / "k"
    new_key_file(key_path)
    key = SigningKey.from_file(key_path)
    s = sim(1, "--signing-key", str(key_path))
    assert s.ready["signing"] is True
    vehicle = _vehicle_port(s.ready)
    ground = _socket(s.base)
    codec = Codec(signing=key)

    def acks(frame: bytes) -> int:
        """COMMAND_ACKs for `frame`, read up to the PARAM_VALUE a signed request sent after it brings."""
        ground.sendto(frame, vehicle)
        ground.sendto(codec.encode(codec.mav.param_request_read_encode(1, 1, b"MPC_XY_VEL_MAX", -1)), vehicle)
        return sum(1 for m in _until(ground, codec, _is("PARAM_VALUE")) if m.get_type() == "COMMAND_ACK")

    request = codec.command_long(1, mavlink.MAV_CMD_REQUEST_MESSAGE, [148, 0, 0, 0, 0, 0, 0])
    assert acks(request) == 1  # answered, and the answer verified under the key
    assert acks(request) == 0  # the same frame again: its timestamp is not newer
    plain = Codec()
    assert acks(plain.command_long(1, mavlink.MAV_CMD_REQUEST_MESSAGE, [148, 0, 0, 0, 0, 0, 0])) == 0
    assert codec.stats.unsigned == 0 and codec.stats.signed_in > 0


def test_keys_push_provisions_every_vehicle_then_unsigned_is_refused(sim: StartSim, tmp_path: Path) -> None:
    key_path = tmp_path / "k"
    new_key_file(key_path)
    s = sim(2)
    connect = f"udpin://{HOST}:{{{s.base}+i}}"
    assert main(["keys", "push", str(key_path), "--connect", connect, "--sysids", "1,2"]) == 0

    async def unsigned() -> None:
        fleet = await Fleet.open(connect, [1, 2], discovery_timeout_s=5.0)
        await fleet.close()

    with pytest.raises(LinkError, match=r"require signing: sysids \[1, 2\]"):
        asyncio.run(unsigned())
    assert SigningKey.from_file(key_path).stream(0).last > now_ticks() - 60 * 100_000  # stamps kept


def test_param_set_out_of_range_is_refused_with_the_old_value(sim: StartSim) -> None:
    s = sim(1)
    vehicle = _vehicle_port(s.ready)
    ground = _socket(s.base)
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    ground.sendto(_gcs(mav), vehicle)
    ground.sendto(bytes(mav.param_set_encode(1, 1, b"MPC_XY_VEL_MAX", -1e38, 9).pack(mav)), vehicle)
    answer = _until(ground, Codec(), _is("PARAM_VALUE"))[-1]
    assert answer.param_value == 12.0  # refused: the value it kept (PX4's default), not -1e38


def test_a_key_against_unsigned_vehicles_says_why_nothing_is_heard(sim: StartSim, tmp_path: Path) -> None:
    key_path = tmp_path / "k"
    new_key_file(key_path)
    s = sim(1)

    async def signed() -> None:
        options = LinkOptions(signing=SigningKey.from_file(key_path))
        fleet = await Fleet.open(f"udpin://{HOST}:{s.base}", [1], options=options, discovery_timeout_s=2.0)
        await fleet.close()

    with pytest.raises(LinkError, match="unsigned frames dropped: the vehicles do not sign"):
        asyncio.run(signed())


def test_the_simulator_refuses_a_key_file_others_can_read(tmp_path: Path) -> None:
    key_path = tmp_path / "k"
    new_key_file(key_path)
    key_path.chmod(0o644)
    done = subprocess.run([sys.executable, "-m", "mavformation_sim", "--count", "1", "--signing-key",
                           str(key_path)], check=False, capture_output=True, text=True, timeout=60)
    assert done.returncode != 0
    assert str(key_path) in done.stderr and "group/others" in done.stderr
