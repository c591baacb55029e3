"""End to end over real loopback UDP with the real simulator: signed flights of the shipped missions, an
unsigned ground refused by a signed fleet, and a spoofer impersonating sysid 1 on the ground's own port
for 10 s mid-maneuver (signed and unsigned): the flight succeeds, the formation keeps its separation,
and the ground never sends a datagram to the spoofer."""

from __future__ import annotations

import random
import socket
import threading
import time
from pathlib import Path

import pytest
from mavformation_sim.ports import loopback_argv
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavformation.bridge.signing import IFLAG_SIGNED, SigningKey, new_key_file
from mavformation.mission import load_mission
from mavformation.runtime.simproc import SimOptions
from mavformation.telemetry.tlog import iter_frames
from tests.flight_cases import SPEEDUP, fly
from tests.sim_harness import running_sim
from tests.support import HOST, MISSIONS, free_udp_block

pytestmark = pytest.mark.integration

U_TRAP = MISSIONS / "u_trap.toml"


@pytest.fixture
def key_path(tmp_path: Path) -> Path:
    path = tmp_path / "fleet.key"
    new_key_file(path)
    return path


@pytest.mark.parametrize("name", ["u_trap", "stair_corridor", "random_dense"])
def test_every_mission_flies_signed(tmp_path: Path, key_path: Path, name: str) -> None:
    path = MISSIONS / f"{name}.toml"
    result = fly(tmp_path, path, sim=SimOptions(speedup=SPEEDUP, signing_key=key_path),
                 flight={"signing": SigningKey.from_file(key_path)})
    summary = result.summary
    assert summary["success"], summary["outcome"]
    assert summary["min_separation_m"] >= load_mission(path).formation.separation_m
    security = summary["security"]
    assert security["signing"] is True and not any(security["rejected"].values())
    frames = [frame for _, frame in iter_frames(result.run_dir / "flight.tlog")]
    assert len(frames) > 1000 and all(f[0] == 0xFD and f[2] & IFLAG_SIGNED for f in frames)
    assert (key_path.parent / "fleet.key.timestamps").exists()  # the next run starts after these


def test_an_unsigned_ground_is_refused_at_connect_by_a_signed_fleet(tmp_path: Path, key_path: Path) -> None:
    count = load_mission(U_TRAP).formation.count
    base = free_udp_block(count)
    signed_sim = ("--spawn-from", str(U_TRAP), "--signing-key", str(key_path))
    with running_sim(*loopback_argv(count, base), *signed_sim):
        result = fly(tmp_path, U_TRAP, connect=f"udpin://{HOST}:{{{base}+i}}", flavour="px4")
    summary = result.summary
    assert not summary["success"] and summary["phase"] == "connect"
    assert "the vehicles require signing" in summary["reason"] and "--signing-key" in summary["reason"]
    assert summary["safe_state"] == "not connected"


class Spoofer(threading.Thread):
    """A second socket speaking as sysid 1 to the ground's port: wild positions and "disarmed"
    HEARTBEATs at ~50 Hz from `start_s` for `duration_s` (wall); counts what the ground sends it."""

    def __init__(self, ground: tuple[str, int], start_s: float, duration_s: float) -> None:
        super().__init__(daemon=True)
        self.ground, self.start_s, self.duration_s = ground, start_s, duration_s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((HOST, 0))
        self.sock.settimeout(0.02)
        self.sent = self.received = 0
        self.stop = threading.Event()

    def run(self) -> None:
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        rng = random.Random(1)
        t0 = time.monotonic()
        while not self.stop.is_set():
            with_attack = self.start_s <= time.monotonic() - t0 < self.start_s + self.duration_s
            if with_attack:
                x, y = rng.uniform(-150, 150), rng.uniform(-150, 150)
                boot_ms = int((time.monotonic() - t0) * 2000)
                frames = [mav.local_position_ned_encode(boot_ms, x, y, -5.0, 30.0, -30.0, 0.0).pack(mav),
                          mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav)]  # base_mode 0: disarmed
                for frame in frames:
                    self.sock.sendto(frame, self.ground)
                    self.sent += 1
            try:
                self.sock.recvfrom(65535)
                self.received += 1
            except TimeoutError:
                pass


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_a_spoofer_on_the_grounds_port_cannot_steer_the_fleet(tmp_path: Path, key_path: Path,
                                                              signed: bool) -> None:
    mission = load_mission(U_TRAP)
    count = mission.formation.count
    base = free_udp_block(count)
    # an external sim runs free (no lockstep), so at 4x a busy 2-core box starves the ground's loop
    # (half its ticks overran in a trial, and δpf grew to a breach before the spoofer started): 2x
    sim_args = ["--spawn-from", str(U_TRAP), "--speedup", "2"]
    flight: dict[str, object] = {"offboard_loss_timeout_s": 5.5, "stale_abort_s": 5.0}
    if signed:
        sim_args += ["--signing-key", str(key_path)]
        flight["signing"] = SigningKey.from_file(key_path)
    spoofer = Spoofer((HOST, base), start_s=14.0, duration_s=10.0)  # the maneuver starts at ~10 s wall
    with running_sim(*loopback_argv(count, base), *sim_args):
        spoofer.start()
        try:
            result = fly(tmp_path, U_TRAP, connect=f"udpin://{HOST}:{{{base}+i}}", flavour="px4",
                         flight=flight)
        finally:
            spoofer.stop.set()
            spoofer.join(5)
    summary = result.summary
    assert summary["success"], summary["outcome"]
    assert summary["min_separation_m"] >= mission.formation.separation_m
    assert spoofer.sent > 500 and spoofer.received == 0  # never a setpoint (or anything) to the spoofer
    refused = summary["security"]["rejected_by_sysid"]["1"]
    assert refused["unsigned" if signed else "wrong_address"] >= spoofer.sent // 2
    events = summary["events"]
    offboard = next(i for i, e in enumerate(events) if "OFFBOARD on every vehicle" in e)
    assert any("sysid 1: link refused" in e for e in events[offboard:])  # it came mid-maneuver
