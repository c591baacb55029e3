"""The runtime's pieces that need no vehicles: the assembly move, the recorder's δpf, the run
directory and table, free ports, the simulator process failing to start, and the flight's traced plan."""

from __future__ import annotations

import asyncio
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavformation.errors import LinkError
from mavformation.formation.metrics import min_separation_m
from mavformation.formation.shape import build_shape
from mavformation.formation.stress import build_graph
from mavformation.geometry import Circle
from mavformation.maneuver_pipeline import plan_maneuver
from mavformation.mission import load_mission
from mavformation.runtime.assembly import Assembly
from mavformation.runtime.prepare import prepare_flight
from mavformation.runtime.simproc import SimOptions, SimProcess, free_port_block
from mavformation.runtime.summary import FlightRecorder, format_table, run_directory
from mavformation.world import Bounds, World
from tests.support import MISSIONS, LineReader

FORMATION = load_mission(MISSIONS / "u_trap.toml").formation
OFFSETS = FORMATION.positions_m - np.array([1.0, 0.0])  # box centre of the docs/algorithms.md §4.4 design


@settings(max_examples=60, deadline=None)
@given(theta=st.floats(-math.pi, math.pi), s_par=st.floats(0.75, 1.0), s_perp=st.floats(0.375, 1.0),
       u=st.floats(0.0, 1.0))
def test_assembly_never_squeezes_below_its_end_shape(theta: float, s_par: float, s_perp: float,
                                                     u: float) -> None:
    assembly = Assembly(offsets_m=OFFSETS, center_from_m=np.array([5.0, 5.0]),
                        center_to_m=np.array([7.0, 4.0]), theta_from_rad=0.0, theta_to_rad=theta,
                        s_par_to=s_par, s_perp_to=s_perp, duration_s=4.0, fit_residual_m=0.0,
                        residuals_m=np.zeros_like(OFFSETS))
    end = min_separation_m(assembly.targets_at(4.0))
    assert min_separation_m(assembly.targets_at(4.0 * u)) >= end - 1e-9
    np.testing.assert_allclose(assembly.targets_at(0.0), OFFSETS + np.array([5.0, 5.0]), atol=1e-12)
    commands = assembly.commands(4.0 * u)
    assert commands.velocity_m_s.shape == OFFSETS.shape
    if u in (0.0, 1.0):  # smoothstep: at rest at both ends
        np.testing.assert_allclose(commands.velocity_m_s, 0.0, atol=1e-2)


def test_recorder_computes_dpf_from_fresh_ticks_only() -> None:
    world = World(Bounds(0.0, 50.0, 0.0, 50.0), (Circle(np.array([20.0, 16.0]), 1.0),))
    graph = build_graph(build_shape(FORMATION))
    recorder = FlightRecorder(world=world, graph=graph, vehicle_radius_m=0.3, rate_hz=20.0,
                              dpf_settle_s=1.0)
    nominal = OFFSETS + np.array([10.0, 10.0])
    for k in range(40):
        t = k / 20.0
        positions = nominal + np.array([0.25 * k, 0.0])
        if k == 30:
            positions[4, 1] += 0.5  # a follower off its place (δpf 0.5 m)
        if k == 35:
            positions[2, 1] += 3.0  # a stale tick: the formation holds, its positions are not judged
        recorder.record(t, t, positions, fresh=k != 35)
    numbers = recorder.numbers()
    assert numbers["max_dpf_m"] == pytest.approx(0.5, abs=1e-3)
    assert numbers["max_dpf_all_m"] == pytest.approx(0.5, abs=1e-3)
    stats = recorder.loop_stats()
    assert stats["ticks"] == 40 and stats["stale_ticks"] == 1
    assert stats["period_vehicle_ms"]["mean"] == pytest.approx(50.0)
    recorder.note_overrun(0.03)
    assert recorder.loop_stats()["overruns"] == 1 and recorder.loop_stats()["overrun_s"] == 0.03


def test_run_directories_are_unique_and_the_table_has_every_row(tmp_path: Path) -> None:
    a = run_directory("u_trap", None, root=tmp_path, now=0.0)
    b = run_directory("u_trap", None, root=tmp_path, now=0.0)
    assert a != b and a.is_dir() and b.is_dir() and b.name.startswith(a.name)
    assert run_directory("x", tmp_path / "given") == tmp_path / "given"
    table = format_table([{"mission": "u_trap", "success": True, "min_clearance_m": 0.5},
                          {"mission": "apf", "success": False, "reason": "stalled"}]).splitlines()
    assert len(table) == 4 and "yes" in table[2] and "NO" in table[3] and "stalled" in table[3]


def test_the_flight_plan_keeps_both_trees_and_tracing_does_not_change_the_path() -> None:
    mission = load_mission(MISSIONS / "u_trap.toml")
    prepared = prepare_flight(mission, clock=time.perf_counter)
    untraced = plan_maneuver(mission, time.perf_counter)
    assert len(prepared.plan.trees) == 2 and not untraced.planned.result.trees
    assert all(tree.edges_xy_m().shape[0] > 10 for tree in prepared.plan.trees)
    assert prepared.planned.tape is not None and untraced.planned.tape is not None
    np.testing.assert_array_equal(prepared.plan.path_xy_m, untraced.planned.result.path_xy_m)
    np.testing.assert_array_equal(prepared.planned.tape.xy_m, untraced.planned.tape.xy_m)


@pytest.mark.integration
def test_free_port_block_is_bindable() -> None:
    socks = []
    with free_port_block(7) as block:
        try:
            for port in range(block.base, block.base + 7):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", port))
        finally:
            for s in socks:
                s.close()


@pytest.mark.integration
def test_a_reserved_port_block_is_not_handed_out_again_until_released() -> None:
    """Two flights probing the same ports at once (parallel sweep workers) get disjoint blocks: the
    reservation, not the bind probe, decides while the first block's ground side is not bound yet."""
    with free_port_block(7, start=26000) as first, free_port_block(7, start=26000) as second:
        assert second.base >= first.base + 7
    with free_port_block(7, start=first.base) as again:
        assert again.base == first.base


@pytest.mark.integration
def test_a_simulator_that_cannot_start_is_a_link_error_with_its_stderr(tmp_path: Path) -> None:
    async def start() -> None:
        await SimProcess.start(tmp_path / "missing.toml", 7, SimOptions(), log_path=tmp_path / "sim.log",
                               ready_timeout_s=30.0)

    with pytest.raises(LinkError, match=r"did not become ready.*missing\.toml"):
        asyncio.run(start())


_GROUND = """
import asyncio, sys
from mavformation.runtime.simproc import SimOptions, SimProcess

async def main() -> None:
    sim = await SimProcess.start(sys.argv[1], 1, SimOptions())
    print(sim.process.pid, flush=True)
    await asyncio.sleep(600)

asyncio.run(main())
"""


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in {"Z", "X"}  # exited (a zombie waits for its new parent to reap it)


@pytest.mark.integration
def test_the_simulator_exits_when_the_ground_process_is_killed(tmp_path: Path) -> None:
    """SIGKILL of `fly` cannot stop the sim it started (own session); the sim's --parent-pid watchdog does."""
    ground = subprocess.Popen([sys.executable, "-c", _GROUND, str(MISSIONS / "u_trap.toml")],
                              stdout=subprocess.PIPE, text=True)
    sim_pid = None
    try:
        sim_pid = int(LineReader(ground.stdout).line(timeout_s=120.0))
        assert not _gone(sim_pid)
        ground.kill()
        ground.wait()
        end = time.monotonic() + 60.0  # a hang guard: the watchdog polls every 0.5 s
        while not _gone(sim_pid) and time.monotonic() < end:
            time.sleep(0.05)
        assert _gone(sim_pid), "the simulator outlived the ground process that started it"
    finally:
        ground.kill()
        if sim_pid is not None and not _gone(sim_pid):
            os.kill(sim_pid, signal.SIGKILL)
