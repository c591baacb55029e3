"""End to end over real loopback UDP with the real simulator: signed flights of the shipped missions, an
unsigned ground refused by a signed fleet, and a spoofer impersonating sysid 1 on the ground's own port
for 10 s mid-maneuver (signed and unsigned): the flight succeeds, the formation keeps its separation,
and the ground never sends a datagram to the spoofer."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from mavformation_sim.ports import loopback_argv

from mavformation.bridge.signing import IFLAG_SIGNED, SigningKey, new_key_file
from mavformation.mission import load_mission
from mavformation.runtime.simproc import SimOptions
from mavformation.telemetry.tlog import iter_frames
from tests.flight_cases import SPEEDUP, fly
from tests.sim_harness import running_sim
from tests.support import HOST, MISSIONS, ROOT, free_udp_block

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


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_a_spoofer_on_the_grounds_port_cannot_steer_the_fleet(tmp_path: Path, key_path: Path,
                                                              signed: bool) -> None:
    mission = load_mission(U_TRAP)
    # the ground's own sim in lockstep, so a busy box slows the flight instead of breaking it; at 4x
    # the spoofer's 10 s of frames fall inside the maneuver (~70 sim s)
    sim = SimOptions(speedup=4.0, signing_key=key_path if signed else None)
    flight: dict[str, object] = {"signing": SigningKey.from_file(key_path)} if signed else {}
    spoofers: list[subprocess.Popen[str]] = []

    def on_stage(line: str) -> None:
        if line.startswith("connecting to ") and not spoofers:
            # its own process (a thread would share the ground's interpreter) on vehicle 1's port
            port = re.search(r"udpin://[0-9.]+:([0-9]+)", line)
            assert port is not None, line
            spoofers.append(subprocess.Popen([sys.executable, "-m", "tests.spoofer", HOST, port[1], "500"],
                                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                             cwd=ROOT))
        elif line.startswith("maneuver (vehicle time ") and spoofers:
            stdin = spoofers[0].stdin
            assert stdin is not None
            stdin.write(f"go {1000 * float(line.split()[-2]):.0f}\n")
            stdin.flush()

    try:
        result = fly(tmp_path, U_TRAP, sim=sim, flight=flight, stage=on_stage)
    finally:
        out = spoofers[0].communicate(timeout=60)[0] if spoofers else ""  # closing its stdin ends it
    assert spoofers, "the flight never said where it connects"
    attack = json.loads(out)
    frames = {bytes.fromhex(f) for f in attack["frames"]}
    summary = result.summary
    assert summary["success"], summary["outcome"]
    assert summary["min_separation_m"] >= mission.formation.separation_m
    assert attack["sent"] > 500 and attack["received"] == 0  # never a setpoint (or anything) to it
    recorded = {frame for _, frame in iter_frames(result.run_dir / "flight.tlog")}
    assert not frames & recorded  # the tlog (and the recording) holds none of its frames
    refused = summary["security"]["rejected_by_sysid"]["1"]
    assert refused["unsigned" if signed else "wrong_address"] >= attack["sent"] // 2
    events = summary["events"]
    offboard = next(i for i, e in enumerate(events) if "OFFBOARD on every vehicle" in e)
    assert any("sysid 1: link refused" in e for e in events[offboard:])  # it came mid-maneuver
