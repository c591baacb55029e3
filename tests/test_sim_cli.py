"""`mavformation-sim` command line: spawn from a mission, the endpoints line, argument errors, clean exit."""

from __future__ import annotations

import asyncio
import math
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mavformation_sim.cli import build_parser, config_from_args, spawn_from_mission

from mavformation.bridge import Fleet
from mavformation.state import Setpoint
from tests.bridge_peer import run
from tests.sim_harness import StartSim, loopback_sim, running_sim
from tests.support import MISSIONS, free_udp_block


def test_spawn_from_mission_puts_the_formation_at_the_start() -> None:
    spawn, origin = spawn_from_mission(MISSIONS / "u_trap.toml", None)
    assert spawn.shape == (7, 3) and np.all(spawn[:, 2] == 0.0)
    # start (x east 8, y north 50) + leader (4, 0) - bounding-box centre (1, 0) -> north 50, east 11
    assert spawn[0] == pytest.approx((50.0, 11.0, 0.0))
    assert (origin.lat_deg, origin.lon_deg, origin.alt_m) == (47.397742, 8.545594, 488.0)
    args = build_parser().parse_args(["--spawn-from", str(MISSIONS / "u_trap.toml")])
    config = config_from_args(args)
    assert config.count == 7 and config.spawn_yaw_rad == pytest.approx(np.full(7, np.pi / 2))


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--count", "20"], "overlap the GCS port"),
        (["--count", "2", "--outage", "5:1:2"], "does not exist"),
        (["--count", "2", "--loss", "1.5"], "loss probability"),
        (["--count", "300"], r"system ids are 1\.\.254; for more, start several simulators"),
        (["--count", "7", "--base-port", "65533"], r"--base-port 65533: vehicle 6 would use port 65539"),
    ],
)
def test_bad_arguments_name_the_problem(argv: list[str], message: str) -> None:
    with pytest.raises(SystemExit, match=message):
        config_from_args(build_parser().parse_args(argv))


@pytest.mark.parametrize(("argv", "message"), [
    (["--gcs-port", "-1"], "argument --gcs-port: must lie in 0..65535, got -1"),
    (["--tcp-port", "-2"], "argument --tcp-port: must lie in -1..65535, got -2"),
    (["--base-port", "0"], "argument --base-port: must lie in 1..65535, got 0"),
    (["--radio-port", "70000"], "argument --radio-port: must lie in 0..65535, got 70000"),
    (["--bind-port", "x"], "argument --bind-port: expected a port number, got 'x'"),
])
def test_a_port_out_of_range_is_a_usage_error_naming_the_flag(
        argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        build_parser().parse_args(argv)
    assert info.value.code == 2 and message in capsys.readouterr().err


@pytest.mark.integration
def test_more_vehicles_than_system_ids_is_a_clear_error() -> None:
    """One sim is one MAVLink network: `--count 300` and `bench --vehicles 300` say so (no struct.error)."""
    for module, argv in (("mavformation_sim", ["--count", "300"]),
                         ("mavformation_sim.bench", ["--vehicles", "300", "--extra", ""])):
        done = subprocess.run([sys.executable, "-m", module, *argv], capture_output=True, text=True,
                              timeout=60, check=False)
        assert done.returncode != 0 and "1..254" in done.stderr and "Traceback" not in done.stderr


def test_mismatched_count_and_bad_mission(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="formation has 7 positions"):
        spawn_from_mission(MISSIONS / "u_trap.toml", 3)
    bad = tmp_path / "bad.toml"
    bad.write_text(
        "start = [0.0, 0.0]\n[formation]\npositions = [[0.0, 0.0]]\n[vehicles]\nhome_lat_deg = 1.0\n"
    )
    with pytest.raises(SystemExit, match=r"vehicles\.home_lon_deg"):
        spawn_from_mission(bad, None)


@pytest.mark.integration
def test_ready_line_then_clean_sigint_shutdown() -> None:
    with loopback_sim(2, stop_signal=signal.SIGINT) as sim:
        ready = sim.ready
        assert ready["event"] == "ready" and ready["count"] == 2
        assert ready["vehicles"][1]["mavsdk_url"] == f"udpin://127.0.0.1:{sim.base + 1}"
    assert sim.returncode == 0
    assert sim.stats["event"] == "stats" and sim.stats["sim_time_s"] >= 0.0


@pytest.mark.integration
def test_clean_sigterm_shutdown_with_stats() -> None:
    with loopback_sim(1) as sim:
        assert sim.ready["vehicles"][0]["offboard"]["remote"] == f"127.0.0.1:{sim.base}"
    # the harness stops the sim with SIGTERM: exit code 0 and the stats line last
    assert sim.returncode == 0 and sim.stats["event"] == "stats"


@pytest.mark.integration
def test_lag_is_reported_when_the_cpu_cannot_keep_up() -> None:
    """A sim that loses wall time (here: frozen with SIGSTOP, as a starved CPU would) falls behind
    instead of catching up in a burst, keeps running, and reports the achieved real-time factor.

    Nothing here depends on how fast the machine is: load only lowers the achieved factor further."""
    frozen_s = 2.0
    started = time.monotonic()
    with loopback_sim(1) as sim, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        gcs.bind(("127.0.0.1", sim.base))
        gcs.settimeout(60.0)  # a hang guard: telemetry flows within a second
        gcs.recv(65536)  # telemetry is sent from the physics loop: the sim clock is running
        sim.proc.send_signal(signal.SIGSTOP)
        time.sleep(frozen_s)
        sim.proc.send_signal(signal.SIGCONT)
        sim.log.until("CPU cannot keep up", timeout_s=60.0)  # due ~1 s after SIGCONT; a hang guard
        assert sim.proc.poll() is None
    wall_s = time.monotonic() - started
    assert "CPU cannot keep up: achieved real-time factor" in sim.stderr
    assert sim.stats["real_time_factor"] < 1.0
    # the frozen wall time is lost, except for the short backlog the loop may still run (0.5 s)
    assert sim.stats["sim_time_s"] < wall_s - frozen_s + 0.5 + 0.1


@pytest.mark.integration
def test_home_flag_and_ardupilot_tcp_ports_at_5760_plus_10i(sim: StartSim) -> None:
    tcp_base = free_udp_block(11)  # below the ephemeral range, so also free for TCP in practice
    ready = sim(2, "--flavour", "ardupilot", "--home", "40.5,-3.25,650", "--tcp-port", str(tcp_base)).ready
    assert ready["origin"] == {"lat_deg": 40.5, "lon_deg": -3.25, "alt_m": 650.0}
    assert [v["tcp"] for v in ready["vehicles"]] == [f"127.0.0.1:{tcp_base}", f"127.0.0.1:{tcp_base + 10}"]
    assert [v["sysid"] for v in ready["vehicles"]] == [1, 2] and ready["flavour"] == "ardupilot"


VELOCITY_STEP_M_S = 2.0
STEP_WINDOW_S = 12.0  # vehicle seconds the velocity step is given at most


async def _velocity_step_rise_s(dynamics: str) -> float:
    """Vehicle seconds a sim started with `--dynamics` takes to reach 90 % of a 2 m/s OFFBOARD velocity
    step north (inf: not within STEP_WINDOW_S), measured from its own LOCAL_POSITION_NED over the bridge."""
    base = free_udp_block(1)
    args = ["--dynamics", dynamics, "--speedup", "2", "--base-port", str(base), "--bind-port", "0",
            "--gcs-port", "0", "--tcp-port", "-1", "--param", "COM_OF_LOSS_T=5"]  # a starved test process
    with running_sim(*args):
        fleet = await Fleet.open(f"udpin://127.0.0.1:{base}", [1], message_rates_hz={32: 50.0})
        async with fleet:
            await fleet.wait_healthy(10.0)
            await fleet.takeoff(4.0, timeout_s=30.0)
            here = fleet.snapshot()[0].position_ned_m
            await fleet.enter_offboard(lambda: [Setpoint(1, here)])
            step = [Setpoint(1, None, np.array([VELOCITY_STEP_M_S, 0.0, 0.0]))]
            start = fleet.vehicle_time_s()
            rise = math.inf
            while math.isinf(rise) and (now := fleet.vehicle_time_s()) - start < STEP_WINDOW_S:
                fleet.send_setpoints(step)
                if fleet.snapshot()[0].velocity_ned_m_s[0] >= 0.9 * VELOCITY_STEP_M_S:
                    rise = now - start
                await asyncio.sleep(0.05 / max(fleet.vehicle_clock_rate(), 1.0))
            await fleet.hold()
            return rise


@pytest.mark.integration
def test_calibrated_dynamics_change_the_velocity_response() -> None:
    """`--dynamics calibrated` (PX4 SIH's drag, taken back by the velocity integrator on a ~7 s scale;
    docs/calibration.md) rises far slower to a velocity step (~7.7 s) than the ideal P loop (~1.3 s)."""
    rises: dict[str, float] = {}

    async def main() -> None:
        for dynamics in ("ideal", "calibrated"):
            rises[dynamics] = await _velocity_step_rise_s(dynamics)

    run(main(), timeout_s=180.0)
    print(f"velocity step rise: {rises}")
    assert rises["ideal"] < 2.5 and 5.0 < rises["calibrated"] < STEP_WINDOW_S


@pytest.mark.integration
def test_calibrated_dynamics_serve_the_ardupilot_flavour(sim: StartSim) -> None:
    """ArduCopter's model (command shaping + cascade, recorded against ArduCopter SITL) is served too;
    its tracking is checked against the recorded traces in tests/test_sim_calibration.py."""
    ready = sim(1, "--flavour", "ardupilot", "--dynamics", "calibrated", "--tcp-port", "-1").ready
    assert ready["flavour"] == "ardupilot" and len(ready["vehicles"]) == 1
