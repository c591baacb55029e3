"""Safe on a busy machine and through faults, against the real simulator and real signals.

Every flight here runs the built-in simulator in lockstep (the default), so none of them depends on how
busy the machine is: a late ground makes the simulated vehicles wait. What each test checks comes from
the run's summary.json, flight.rrd and flight.tlog and, where the question is what the vehicles did,
from the simulator's own GCS link heard by an independent pymavlink ground station."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from mavformation.bench.flights import busy_cores
from mavformation.mission import load_mission
from mavformation.runtime.failsafe import FAILSAFE_MARGIN_S
from mavformation.runtime.flight import STALE_ABORT_S
from mavformation.runtime.session import FlyRequest, fly_mission
from mavformation.runtime.simproc import Outage, SimOptions, SimProcess
from tests.flight_cases import SPEEDUP, GcsListener, fly, read_tlog, short_mission
from tests.support import MISSIONS, free_udp_block

pytestmark = pytest.mark.integration
SYSIDS = set(range(1, 8))
HANG_S = 240.0  # wall bounds below only catch a hang; the flights' own bounds are in ground time
PX4_OFFBOARD = "OFFBOARD"


def _fly_cli(tmp_path: Path, mission: Path, *args: str) -> subprocess.Popen[bytes]:
    """`mavformation fly` as its own process (so that it can be signalled), output to files."""
    out = (tmp_path / "fly.out").open("wb")
    return subprocess.Popen([sys.executable, "-m", "mavformation.cli", "fly", str(mission), "--out",
                             str(tmp_path / "run"), "--rerun", "save", str(tmp_path / "flight.rrd"), *args],
                            stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT)


@contextmanager
def _flying_offboard(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[bytes], int, GcsListener]]:
    """`fly` (its own process) on the short mission with a GCS listener on the simulator's GCS link;
    yields (fly, the simulator's pid, the listener) once every vehicle is seen flying OFFBOARD."""
    gcs = GcsListener(free_udp_block(1))
    fly_proc = _fly_cli(tmp_path, short_mission(tmp_path), "--speedup", "4", "--gcs-port", str(gcs.port))
    try:
        sim = _simulator_of(fly_proc.pid)
        assert gcs.wait(_all_offboard, HANG_S), gcs.last()
        yield fly_proc, sim, gcs
    finally:
        fly_proc.kill()
        gcs.close()


def _simulator_of(pid: int) -> int:
    """The built-in simulator's pid: the child process of `fly`."""
    end = time.monotonic() + HANG_S
    while time.monotonic() < end:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
        if children:
            return int(children[0])
        time.sleep(0.05)
    raise AssertionError("fly started no simulator")


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in {"Z", "X"}


def _all_offboard(gcs: GcsListener) -> bool:
    last = gcs.last()
    return set(last) == SYSIDS and all(mode == PX4_OFFBOARD and armed for mode, armed in last.values())


def _verified(rrd: Path) -> None:
    result = subprocess.run([Path(sys.executable).with_name("rerun"), "rrd", "verify", str(rrd)],
                            check=False, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def _summary(tmp_path: Path) -> dict[str, Any]:
    return dict(json.loads((tmp_path / "run" / "summary.json").read_text()))


def test_a_20x_flight_with_every_core_busy_still_ends_safe(tmp_path: Path) -> None:
    mission = short_mission(tmp_path)
    with busy_cores(True, HANG_S) as busy:
        assert busy == (os.cpu_count() or 1)
        summary = fly(tmp_path, mission, speedup=20.0).summary
    assert summary["success"], summary["outcome"]
    assert summary["min_separation_m"] >= 1.5 and summary["min_clearance_m"] > 0.0
    assert summary["max_dpf_m"] <= 1.0
    # lockstep: every tick exactly one period of vehicle time after the last, none late, and the
    # simulator waited for the ground instead of flying on
    loop, period = summary["loop"], summary["loop"]["period_vehicle_ms"]
    assert loop["overruns"] == 0 and (period["mean"], period["std"], period["max"]) == (50.0, 0.0, 50.0)
    assert summary["sim_lockstep"]["wait_wall_s"] > 0.0 and summary["lockstep"]["grants"] > loop["ticks"]
    assert summary["safety"]["unobserved"] == []


def test_the_simulator_killed_mid_flight_is_an_abort_with_a_summary(tmp_path: Path) -> None:
    with _flying_offboard(tmp_path) as (fly_proc, sim, _gcs):
        killed = time.monotonic()
        os.kill(sim, signal.SIGKILL)
        code = fly_proc.wait(HANG_S)
        took = time.monotonic() - killed
    assert code == 1
    # the ground's own bounds: the silence watchdog (3 s) or the simulator's exit, then make-safe gives
    # every vehicle up after 1.5 s of silence (twice: HOLD, then LAND) - the "within 10 s"
    assert took < 10.0, took
    summary = _summary(tmp_path)
    assert not summary["success"]
    assert "the simulator exited" in summary["reason"] or "no telemetry from any vehicle" in summary["reason"]
    assert summary["safe_state"].startswith("all unreachable (left to its own failsafe: OFFBOARD")
    _verified(tmp_path / "flight.rrd")
    assert read_tlog(tmp_path / "run" / "flight.tlog").counts[(1, "LOCAL_POSITION_NED")] > 50


def test_sigterm_to_fly_leaves_every_vehicle_holding_and_writes_the_results(tmp_path: Path) -> None:
    with _flying_offboard(tmp_path) as (fly_proc, sim, gcs):
        fly_proc.send_signal(signal.SIGTERM)
        code = fly_proc.wait(HANG_S)
        assert gcs.wait(lambda _g: _gone(sim), 30.0)  # fly stopped its simulator on the way out
    assert code == 1
    # what the simulator itself said last, on its own GCS link: every vehicle holding, still armed
    assert gcs.last() == {sysid: ("LOITER", True) for sysid in SYSIDS}
    summary = _summary(tmp_path)
    assert summary["reason"] == "interrupted (SIGTERM)" and not summary["success"]
    assert summary["safe_state"] == "all HOLD"
    out = (tmp_path / "fly.out").read_text()
    assert out.count("flight FAILED in") == 1 and "interrupted (SIGTERM); vehicles: all HOLD" in out
    _verified(tmp_path / "flight.rrd")
    assert read_tlog(tmp_path / "run" / "flight.tlog").last_mode == {s: "LOITER" for s in SYSIDS}


def test_fly_sigkilled_makes_the_simulator_land_its_vehicles_and_exit(tmp_path: Path) -> None:
    with _flying_offboard(tmp_path) as (fly_proc, sim, gcs):
        killed = time.monotonic()
        fly_proc.kill()
        fly_proc.wait(HANG_S)
        assert gcs.wait(lambda _g: _gone(sim), HANG_S), "the simulator outlived fly"
    after = [(sysid, mode, armed) for t, sysid, mode, armed in gcs.heartbeats if t > killed]
    for sysid in SYSIDS:
        seen = [(mode, armed) for s, mode, armed in after if s == sysid]
        assert ("LAND", True) in seen, (sysid, seen)  # switched to LAND in the air ...
        assert seen[-1] == ("LAND", False), (sysid, seen)  # ... and disarmed on the ground before exiting


def _abort_time(summary: dict[str, Any]) -> float:
    (line,) = [e for e in summary["events"] if "aborted:" in e]
    return float(line.split()[0])


@pytest.mark.parametrize("outage_s", [3.0, 40.0])
def test_an_outage_shorter_than_the_window_resumes_and_a_longer_one_aborts_first(
        tmp_path: Path, outage_s: float) -> None:
    """3 s: held, then resumed; 40 s (silent through the whole make-safe, too): the ground aborts at 5 s of
    silence, half a second before the vehicle's COM_OF_LOSS_T fires, and leaves it to that failsafe."""
    mission = short_mission(tmp_path)
    start = 20.0  # sim seconds: mid-maneuver
    sim = SimOptions(speedup=SPEEDUP, outages=(Outage(3, start, start + outage_s),))
    # the outage is scheduled on the vehicles' clock: no preflight, which would move the maneuver later
    summary = fly(tmp_path, mission, sim=sim, preflight=False).summary
    window, vehicle_timeout = summary["failsafe"]["abort_after_s"], summary["failsafe"]["vehicle_timeout_s"]
    assert (window, vehicle_timeout) == (STALE_ABORT_S, STALE_ABORT_S + FAILSAFE_MARGIN_S)
    events = summary["events"]
    assert any("sysid 4: link stale: the formation holds" in e for e in events)
    (gap,) = summary["safety"]["unobserved"]
    assert gap["sysid"] == 4 and gap["from_s"] == pytest.approx(start, abs=0.1)
    if outage_s < window:
        assert summary["success"], summary["outcome"]
        assert any("sysid 4: link back: the formation resumes" in e for e in events)
        assert gap["to_s"] == pytest.approx(start + outage_s, abs=0.1)
        assert "offboard_loss_failsafe" not in summary["sim_counters"]  # the vehicle never gave up
    else:
        assert summary["reason"].startswith(f"aborted: sysid 4 silent for {window:.1f} s (> {window:g} s "
                                            "stale window; COM_OF_LOSS_T (set) 5.5 s"), summary["reason"]
        # the ground's controlled abort came first; the vehicle's own failsafe only after it
        assert _abort_time(summary) < start + vehicle_timeout
        assert summary["sim_counters"]["offboard_loss_failsafe"] == 1
        assert summary["safe_state"] == ("sysids 1,2,3,5,6,7 HOLD; sysid 4 unreachable (left to its own "
                                         "failsafe: OFFBOARD when last heard)")


@pytest.mark.parametrize("name", ["u_trap", "stair_corridor", "random_dense"])
def test_every_mission_succeeds_at_30_percent_loss_and_50_ms_each_way(tmp_path: Path, name: str) -> None:
    mission = load_mission(MISSIONS / f"{name}.toml")
    sim = SimOptions(speedup=SPEEDUP, loss=0.3, delay_ms=50.0)
    summary = fly(tmp_path, MISSIONS / f"{name}.toml", sim=sim).summary
    assert summary["success"], summary["outcome"]
    assert summary["min_separation_m"] >= mission.formation.separation_m
    assert summary["min_clearance_m"] > 0.0 and summary["max_dpf_m"] <= 1.0
    counters = summary["sim_counters"]
    assert counters["dropped_up"] > 1000 and counters["dropped_down"] > 1000  # it really was that lossy


def _force_disarm(gcs_port: int, bind: tuple[str, int], sysid: int, done: list[str]) -> None:
    """A second GCS that, once `sysid` has flown OFFBOARD for 2 s of its own clock (three 1 Hz HEARTBEATs),
    force-disarms it (a kill switch), again at each HEARTBEAT that still shows it armed."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", dialect="common", source_system=250)
    try:
        offboard = 0
        end = time.monotonic() + HANG_S  # a hang guard: everything below runs on the vehicle's HEARTBEATs
        while time.monotonic() < end and "flight over" not in done:
            msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if msg is None or msg.get_srcSystem() != sysid or msg.get_srcComponent() != 1:
                continue
            armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if offboard >= 3 and not armed:
                done.append("disarmed")
                return
            if offboard < 3:
                offboard = offboard + 1 if mavutil.mode_string_v10(msg) == PX4_OFFBOARD and armed else 0
            if offboard >= 3:
                conn.last_address = bind
                conn.mav.command_long_send(sysid, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                           0, 21196, 0, 0, 0, 0, 0)
    finally:
        conn.close()


def test_a_vehicle_disarmed_in_flight_is_a_failsafe_abort(tmp_path: Path) -> None:
    mission = short_mission(tmp_path)
    gcs_port = free_udp_block(1)

    async def scenario() -> dict[str, Any]:
        # a free-running sim (the pilot needs its own GCS link): at 4x the ground once fell behind it under
        # the suite's load and a pair breached before the disarm, so 2x
        sim = await SimProcess.start(mission, 7, SimOptions(speedup=2.0, gcs_port=gcs_port),
                                     log_path=tmp_path / "sim.log")
        done: list[str] = []
        host, port = sim.ready["vehicles"][2]["gcs"]["bind"].rsplit(":", 1)
        pilot = threading.Thread(target=_force_disarm, args=(gcs_port, (host, int(port)), 3, done))
        pilot.start()
        try:
            request = FlyRequest(mission_path=mission, connect=",".join(sim.endpoints), flavour="px4",
                                 out=tmp_path / "run", rerun=("off",),
                                 flight={"offboard_loss_timeout_s": STALE_ABORT_S + FAILSAFE_MARGIN_S,
                                         "wait_landed": False})
            return (await fly_mission(request)).summary
        finally:
            done.append("flight over")
            await asyncio.to_thread(pilot.join)
            await sim.stop()

    summary = asyncio.run(asyncio.wait_for(scenario(), HANG_S))
    assert not summary["success"]
    assert summary["reason"] == "aborted: failsafe: sysid 3 left OFFBOARD (disarmed)", summary["reason"]
    assert summary["safe_state"].startswith("all HOLD") and "sysid 3 disarmed" in summary["safe_state"]
