"""Every abort path leaves every vehicle holding or landing: a link cut mid-flight (checked from the
simulator's side by an independent pymavlink GCS listener), Ctrl-C (task cancellation), a vehicle seen
leaving OFFBOARD (a second GCS switches it, over `fly --connect` to a separately started simulator), the
control-loop timeout, and a pure-APF plan that stalls in the U-trap (reported with its stall point,
vehicles left holding), and a refused command (a vehicle left in LAND refuses to arm). Unanswered
commands are covered against scripted peers in tests/test_bridge_link.py."""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from mavformation.cli import main
from mavformation.runtime.failsafe import FAILSAFE_MARGIN_S
from mavformation.runtime.flight import STALE_ABORT_S, Progress
from mavformation.runtime.session import FlyRequest, fly_mission
from mavformation.runtime.simproc import Outage, SimOptions, SimProcess
from tests.flight_cases import SAFE_PX4_MODES, SPEEDUP, fly, listen_modes, read_tlog, short_mission
from tests.sim_harness import running_sim
from tests.support import MISSIONS, free_udp_block

pytestmark = pytest.mark.integration
EXTERNAL_SPEEDUP = 4.0  # a sim the test starts itself runs free: the ground must keep up with it
SYSIDS = set(range(1, 8))
PX4_OFFBOARD_MAIN, PX4_AUTO_MAIN, PX4_AUTO_LOITER_SUB, PX4_AUTO_LAND_SUB = 6, 4, 3, 6


def _external(speedup: float) -> dict[str, object]:
    """What the session sets for its own sim at a speed-up, for a sim the test started itself."""
    return {"offboard_loss_timeout_s": STALE_ABORT_S + FAILSAFE_MARGIN_S,
            "sink_every_ticks": math.ceil(speedup), "wait_landed": False}


def test_cut_link_aborts_and_every_vehicle_ends_holding_or_landing(tmp_path: Path) -> None:
    mission = MISSIONS / "stair_corridor.toml"
    gcs_port = free_udp_block(1)
    # vehicle index 3 (sysid 4, a follower) goes silent in both directions mid-maneuver for 20 sim s: the
    # maneuver runs from ~27-35 s (after the planned assembly, which the guard may slow) to ~65 s
    options = SimOptions(speedup=EXTERNAL_SPEEDUP, outages=(Outage(3, 42.0, 62.0),), gcs_port=gcs_port)

    async def scenario() -> tuple[dict[str, object], dict[int, tuple[str, bool]]]:
        sim = await SimProcess.start(mission, 7, options, log_path=tmp_path / "sim.log")
        try:
            # the outage is scheduled on the vehicles' clock: no preflight, which would move the maneuver
            request = FlyRequest(mission_path=mission, connect=",".join(sim.endpoints), flavour="px4",
                                 out=tmp_path / "run", rerun=("off",), flight=_external(EXTERNAL_SPEEDUP),
                                 preflight=False)
            result = await fly_mission(request)
            # every vehicle as the simulator itself reports it; sysid 4 is heard again once its outage
            # is over (sim time 62 s)
            modes = await asyncio.to_thread(listen_modes, gcs_port, SYSIDS, 120.0)
        finally:
            await sim.stop()
        return result.summary, modes

    summary, modes = asyncio.run(asyncio.wait_for(scenario(), 180.0))
    assert not summary["success"]
    reason = str(summary["reason"])
    assert reason.startswith("aborted: sysid 4 silent for"), reason
    assert summary["phase"] == "maneuver"
    outcome = str(summary["outcome"])
    assert "\n" not in outcome and "sysid 4" in outcome
    assert any("link stale: the formation holds" in e for e in summary["events"])  # type: ignore[attr-defined]
    assert set(modes) == SYSIDS, modes
    for sysid, (mode, _armed) in modes.items():
        assert mode in SAFE_PX4_MODES, (sysid, mode)
    # the six reachable vehicles acknowledged HOLD: their last HEARTBEAT in the tlog says so
    tlog = read_tlog(tmp_path / "run" / "flight.tlog")
    for sysid in SYSIDS - {4}:
        assert tlog.last_mode[sysid] == "LOITER", (sysid, tlog.last_mode[sysid])


def test_ctrl_c_mid_flight_leaves_the_fleet_holding(tmp_path: Path) -> None:
    mission = short_mission(tmp_path)

    async def scenario() -> dict[str, object]:
        started = asyncio.Event()

        def progress(p: Progress) -> None:
            if p.phase == "maneuver" and p.sigma_m > 2.0:
                started.set()

        request = FlyRequest(mission_path=mission, sim=SimOptions(speedup=SPEEDUP), out=tmp_path / "run",
                             rerun=("off",))
        task = asyncio.create_task(fly_mission(request, progress))
        await asyncio.wait_for(started.wait(), 120.0)
        task.cancel()  # what asyncio.run does on SIGINT
        return (await task).summary

    summary = asyncio.run(asyncio.wait_for(scenario(), 180.0))
    assert not summary["success"]
    assert summary["reason"] == "interrupted (Ctrl-C)"
    assert summary["safe_state"] == "all HOLD"
    assert [v["mode"] for v in summary["vehicles"]] == ["HOLD"] * 7  # type: ignore[index, union-attr]


def test_pure_apf_stalls_in_the_u_trap_and_holds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # through the command line: exit code 1, the table and the one-line outcome on stdout
    code = main(["fly", str(MISSIONS / "u_trap.toml"), "--planner", "apf", "--speedup", f"{SPEEDUP:g}",
                 "--out", str(tmp_path / "run"), "--rerun", "off"])
    assert code == 1
    captured = capsys.readouterr()
    out = captured.out
    assert "flight FAILED in end_of_tape: planner apf stalled at (" in out and "vehicles: all HOLD" in out
    # stderr says each step as it starts, before the progress lines
    steps = [ln.removeprefix("mavformation fly: ") for ln in captured.err.splitlines()
             if ln.startswith("mavformation fly: ")]
    assert steps[0].startswith("u_trap: planned and deformed in "), steps
    assert steps[1].startswith("starting the built-in simulator: 7 px4 vehicles at x"), steps
    assert steps[2].startswith("connecting to 7 vehicles (sysids 1..7)"), steps
    assert any(step.startswith("takeoff (vehicle time ") for step in steps), steps
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert not summary["success"]
    assert str(summary["reason"]).startswith("planner apf stalled at ("), summary["reason"]
    x, y = summary["stall_xy_m"]
    assert 26.0 <= x <= 38.0 and 44.0 <= y <= 56.0  # inside trap 1, U(38, 50)
    assert summary["planner"]["status"] == "stalled"
    assert summary["safe_state"] == "all HOLD"
    assert all(v["mode"] == "HOLD" for v in summary["vehicles"])
    # it still flew safely up to the trap
    assert summary["min_clearance_m"] > 0.0
    assert summary["min_separation_m"] >= 1.5
    tlog = read_tlog(tmp_path / "run" / "flight.tlog")
    assert all(tlog.last_mode[s] == "LOITER" for s in SYSIDS)


def _second_gcs(gcs_port: int, gcs_bind: tuple[str, int], sysid: int, *, when_main: int | None,
                mode: tuple[int, int], done: list[str]) -> None:
    """A second GCS (pymavlink) on the sim's GCS link, as a safety pilot's: once `sysid` has sent two
    HEARTBEATs in PX4 main mode `when_main` (a second of its own 1 Hz clock; None: at its first), request
    `mode` (main, sub) at each of its HEARTBEATs until one shows it, or until `done`."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", dialect="common", source_system=250)
    try:
        end = time.monotonic() + 120.0  # a hang guard: everything below runs on the vehicle's HEARTBEATs
        in_mode, sent = 0, False
        while time.monotonic() < end and "flight over" not in done:
            msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if msg is None or msg.get_srcSystem() != sysid or msg.get_srcComponent() != 1:
                continue
            main_mode, sub_mode = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
            if sent and (main_mode, sub_mode) == mode:
                done.append("switched")
                return
            in_mode = in_mode + 1 if when_main is None or main_mode == when_main else 0
            if in_mode >= (1 if when_main is None else 2):
                conn.last_address = gcs_bind  # udpin answers its last sender: aim at this vehicle's link
                conn.mav.command_long_send(sysid, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                                           mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                           mode[0], mode[1], 0, 0, 0, 0)
                sent = True
    finally:
        conn.close()


def test_connect_to_an_external_simulator_and_a_pilot_takeover_is_a_failsafe_abort(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The hardware-in-the-loop path: `fly --connect TEMPLATE` to a sim started on its own with
    `python -m mavformation_sim`; mid-flight a second GCS switches one vehicle to HOLD (what a safety
    pilot or a failsafe does): the flight sees the mode, aborts, and holds every other vehicle."""
    mission = short_mission(tmp_path)
    base, gcs_port = free_udp_block(7), free_udp_block(1)
    with running_sim("--spawn-from", str(mission), "--speedup", "2", "--base-port", str(base),
                     "--bind-port", "0", "--gcs-port", str(gcs_port), "--gcs-bind-port", "0",
                     "--tcp-port", "-1", "--parent-pid", str(os.getpid()), stop_signal=signal.SIGINT) as sim:
        host, port = sim.ready["vehicles"][2]["gcs"]["bind"].rsplit(":", 1)
        done: list[str] = []
        pilot = threading.Thread(target=_second_gcs, args=(gcs_port, (host, int(port)), 3),
                                 kwargs={"when_main": PX4_OFFBOARD_MAIN,
                                         "mode": (PX4_AUTO_MAIN, PX4_AUTO_LOITER_SUB), "done": done})
        pilot.start()
        try:
            code = main(["fly", str(mission), "--connect", f"udpin://127.0.0.1:{{{base}+i}}",
                         "--out", str(tmp_path / "run"), "--rerun", "off"])
        finally:
            done.append("flight over")
            pilot.join()
    assert code == 1
    out = capsys.readouterr().out
    assert "flight FAILED in" in out and "failsafe: sysid 3 left OFFBOARD (mode HOLD)" in out
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["settings"]["connect"] == f"udpin://127.0.0.1:{{{base}+i}}"
    assert summary["safe_state"] == "all HOLD", summary["safe_state"]
    assert [v["mode"] for v in summary["vehicles"]] == ["HOLD"] * 7
    assert summary["min_separation_m"] >= 1.5 and summary["min_clearance_m"] > 0.0


def test_control_loop_timeout_aborts_and_holds(tmp_path: Path) -> None:
    summary = fly(tmp_path, short_mission(tmp_path), speedup=SPEEDUP, flight={"timeout_s": 2.0}).summary
    assert not summary["success"]
    assert str(summary["reason"]).startswith("aborted: timeout: control loop exceeded 2 s"), summary["reason"]
    assert summary["safe_state"] == "all HOLD"
    assert [v["mode"] for v in summary["vehicles"]] == ["HOLD"] * 7


def test_a_refused_command_aborts_and_holds_the_fleet(tmp_path: Path) -> None:
    """A vehicle left in LAND on the ground (by another GCS) refuses to arm, as PX4 does: the take-off
    fails naming it, and every vehicle - the six that took off included - ends holding."""
    mission = short_mission(tmp_path)
    gcs_port = free_udp_block(1)

    async def scenario() -> dict[str, object]:
        sim = await SimProcess.start(mission, 7, SimOptions(speedup=EXTERNAL_SPEEDUP, gcs_port=gcs_port),
                                     log_path=tmp_path / "sim.log")
        try:
            host, port = sim.ready["vehicles"][2]["gcs"]["bind"].rsplit(":", 1)
            done: list[str] = []
            await asyncio.to_thread(_second_gcs, gcs_port, (host, int(port)), 3, when_main=None,
                                    mode=(PX4_AUTO_MAIN, PX4_AUTO_LAND_SUB), done=done)
            assert done == ["switched"]
            request = FlyRequest(mission_path=mission, connect=",".join(sim.endpoints), flavour="px4",
                                 out=tmp_path / "run", rerun=("off",), flight=_external(EXTERNAL_SPEEDUP))
            return (await fly_mission(request)).summary
        finally:
            await sim.stop()

    summary = asyncio.run(asyncio.wait_for(scenario(), 120.0))
    assert not summary["success"]
    reason = str(summary["reason"])
    assert reason.startswith("command refused: takeoff(10.0 m) failed on 1 of 7 vehicles: #2 sysid 3"), reason
    assert "MAV_CMD_COMPONENT_ARM_DISARM on sysid 3: TEMPORARILY_REJECTED" in reason, reason  # PX4's answer
    assert summary["phase"] == "takeoff"
    assert summary["safe_state"] == "all HOLD; sysid 3 disarmed", summary["safe_state"]  # it never armed
    assert [v["mode"] for v in summary["vehicles"]] == ["HOLD"] * 7  # type: ignore[index, union-attr]
