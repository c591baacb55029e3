"""Preflight and the real-endpoint paths: the checks against the real simulator (go, vehicles elsewhere,
a too-short offboard-loss timeout, a 30 % lossy link, ArduPilot on one radio port), the JSON schema,
`fly --dry-run`, and whole flights over one shared radio port and over a serial link (a pty pair)."""

from __future__ import annotations

import contextlib
import json
import os
import re
import select
import socket
import threading
import tty
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavformation.bridge.endpoints import Endpoint
from mavformation.bridge.shared import FrameSplitter, header_sysid
from mavformation.cli import main
from mavformation.errors import MissionError
from mavformation.fleetfile import parse_fleet
from mavformation.mission import load_mission
from mavformation.preflight import (
    Check,
    Expectations,
    PreflightReport,
    PreflightSettings,
    VehicleReport,
    expectations,
)
from mavformation.preflight.checks import accuracy, failsafe, failsafe_action, geofence
from mavformation.preflight.probe import VehicleFacts
from tests.flight_cases import read_tlog, short_mission
from tests.sim_harness import running_sim
from tests.support import MISSIONS, free_udp_block

U_TRAP = MISSIONS / "u_trap.toml"
SYSIDS = list(range(1, 8))


def _preflight(tmp_path: Path, capsys: pytest.CaptureFixture[str], mission: Path, *args: str
               ) -> tuple[int, dict[str, Any], str]:
    report = tmp_path / "preflight.json"
    code = main(["preflight", str(mission), "--json", str(report), *args])
    return code, json.loads(report.read_text()), capsys.readouterr().out


def _failed(report: dict[str, Any]) -> dict[int, list[str]]:
    return {v["sysid"]: [c["name"] for c in v["checks"] if not c["ok"]] for v in report["vehicles"]}


def _external_sim(mission: Path, *args: str) -> contextlib.AbstractContextManager[Any]:
    """A simulator the test starts itself, vehicle i sending to base + i (`sim.base`)."""
    base = free_udp_block(7)
    return _with_base(running_sim("--spawn-from", str(mission), "--base-port", str(base), "--bind-port", "0",
                                  "--gcs-port", "0", "--gcs-bind-port", "0", "--tcp-port", "-1", *args), base)


@contextlib.contextmanager
def _with_base(sim: contextlib.AbstractContextManager[Any], base: int) -> Iterator[Any]:
    with sim as running:
        running.base = base
        yield running


# ------------------------------------------------------------------------------------------- units
def test_the_json_report_has_exactly_the_documented_schema_and_the_table_names_each_failure() -> None:
    ok, bad = Check("gps", True, "fix 3 sats 12", "3D fix"), Check("home", False, "40.1 m off", "far away")
    report = PreflightReport((VehicleReport(1, (ok,)), VehicleReport(2, (ok, bad))))
    data = report.as_dict()
    assert data == {"go": False, "vehicles": [
        {"sysid": 1, "go": True, "checks": [{"name": "gps", "ok": True, "value": "fix 3 sats 12",
                                             "detail": "3D fix"}]},
        {"sysid": 2, "go": False, "checks": [ok.as_dict(), {"name": "home", "ok": False,
                                                            "value": "40.1 m off", "detail": "far away"}]}]}
    table = report.table()
    assert "! 40.1 m off" in table and "sysid 2 home: far away" in table and "NO-GO: 1 of 2" in table
    assert report.reason() == "preflight NO-GO: sysid 2: home (far away)"


def _expect(offboard_loss_timeout_s: float | None = None) -> Expectations:
    mission = load_mission(U_TRAP)
    return expectations(mission, SYSIDS, ["auto"] * 7,
                        PreflightSettings(offboard_loss_timeout_s=offboard_loss_timeout_s))


@pytest.mark.parametrize(("flavour", "params", "check", "ok", "value"), [
    ("ardupilot", {"FS_GCS_ENABLE": 0, "GUID_TIMEOUT": 3.0}, failsafe, True, "GUID_TIMEOUT 3 s"),
    ("ardupilot", {"FS_GCS_ENABLE": 1, "FS_GCS_TIMEOUT": 0.6, "GUID_TIMEOUT": 3.0}, failsafe, False,
     "no window"),
    ("ardupilot", {"FS_GCS_ENABLE": 3, "FS_GCS_TIMEOUT": 5.0, "GUID_TIMEOUT": 3.0}, failsafe, True,
     "window 4.5 s"),
    ("px4", {"COM_OF_LOSS_T": 1.0, "NAV_DLL_ACT": 0}, failsafe, True, "window 0.5 s"),
    ("px4", {"COM_OF_LOSS_T": 8.0, "NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 2.0}, failsafe, True, "window 1.5 s"),
    ("px4", {"COM_OBL_RC_ACT": 6}, failsafe_action, False, "COM_OBL_RC_ACT 6"),
    ("px4", {"COM_OBL_RC_ACT": 5}, failsafe_action, True, "hold"),
    ("px4", {"GF_ACTION": 1}, geofence, False, "GF_ACTION 1"),
    ("ardupilot", {"FENCE_ENABLE": 0}, geofence, False, "off"),
    ("px4", {}, geofence, False, "unreadable"),
])
def test_the_parameter_checks_follow_flys_rules(flavour: str, params: dict[str, float], check: Any,
                                                ok: bool, value: str) -> None:
    values = {k: float(v) for k, v in params.items()}
    facts = VehicleFacts(sysid=1, flavour=flavour, messages={}, params=values, param_errors={}, rtt_s=None)
    got = check(facts, _expect()) if check is failsafe else check(facts)
    assert (got.ok, got.value) == (ok, value), got


def _accuracy_facts(flavour: str, estimator_m: float | None, h_acc_mm: int) -> VehicleFacts:
    messages: dict[str, Any] = {"GPS_RAW_INT": mavlink.MAVLink_gps_raw_int_message(
        0, 3, 0, 0, 0, 90, 130, 0, 0, 12, 0, h_acc_mm, 800, 150, 0, 0)}
    if estimator_m is not None:
        messages["ESTIMATOR_STATUS"] = mavlink.MAVLink_estimator_status_message(
            0, 0x3FF, 0.1, 0.05, 0.05, 0.1, 0.0, float("nan"), estimator_m, estimator_m)
    return VehicleFacts(sysid=1, flavour=flavour, messages=messages, params={}, param_errors={}, rtt_s=None)


@pytest.mark.parametrize(("facts", "margin_m", "ok", "value", "source"), [
    (_accuracy_facts("px4", 0.29, 900), 0.10, False, "0.29 m", "ESTIMATOR_STATUS"),  # PX4 SIH's figures
    (_accuracy_facts("px4", 0.29, 900), 0.60, True, "0.29 m", "ESTIMATOR_STATUS"),
    (_accuracy_facts("px4", None, 900), 0.60, False, "0.90 m", "GPS_RAW_INT h_acc"),  # no estimator answer
    (_accuracy_facts("ardupilot", None, 40), 0.10, True, "0.04 m", "GPS_RAW_INT h_acc"),
    (_accuracy_facts("ardupilot", None, 0), 0.10, False, "unknown", "neither"),
])
def test_the_accuracy_check_fits_two_vehicles_errors_into_the_plans_margin(
        facts: VehicleFacts, margin_m: float, ok: bool, value: str, source: str) -> None:
    mission = load_mission(U_TRAP, settings=[f"formation.separation_m={1.6 - margin_m}",
                                             f"formation.separation_margin_m={margin_m}"])
    got = accuracy(facts, expectations(mission, SYSIDS, ["auto"] * 7, PreflightSettings()))
    assert (got.ok, got.value) == (ok, value) and got.detail.startswith(source), got


@pytest.mark.integration
def test_vehicles_that_know_their_position_too_poorly_for_the_formation_are_no_go(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The built-in sim states SIM_POS_ACC (PX4 flavour: in ESTIMATOR_STATUS, as PX4 does); 0.29 m is what
    PX4 SIH states, and the U-trap's 0.10 m of margin above d_sep cannot hold two such vehicles apart."""
    poor = ("--sim-param", "3:SIM_POS_ACC=0.29")
    code, report, out = _preflight(tmp_path, capsys, U_TRAP, *poor)
    assert code == 1 and _failed(report) == {**{s: [] for s in SYSIDS}, 4: ["accuracy"]}, out
    assert "sysid 4 accuracy: ESTIMATOR_STATUS: a pair of vehicles each 0.29 m off" in out
    wider = ("--set", "formation.separation_m=1.0", "--set", "formation.separation_margin_m=0.6")
    code, report, out = _preflight(tmp_path, capsys, U_TRAP, *poor, *wider)
    assert code == 0 and report["go"] is True, out


def test_serial_endpoints_parse_with_a_default_baud_and_name_bad_ones() -> None:
    assert Endpoint.parse("serial:///dev/ttyUSB0?baud=921600") == Endpoint("serial", "/dev/ttyUSB0", 921600)
    assert Endpoint.parse("serial:///dev/ttyACM0").url == "serial:///dev/ttyACM0?baud=57600"
    with pytest.raises(ValueError, match="expected serial:///DEVICE"):
        Endpoint.parse("serial://ttyUSB0:57600")


def test_a_byte_stream_is_cut_into_frames_routed_by_their_sysid() -> None:
    frames = []
    for sysid in (1, 2, 1, 3):
        mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        frames.append(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav))
    stream = b"\x00garbage" + b"".join(frames)
    splitter, got = FrameSplitter(), []
    for k in range(0, len(stream), 7):  # in pieces that never line up with the frames
        got += splitter.feed(stream[k:k + 7])
    assert got == frames and [header_sysid(f) for f in got] == [1, 2, 1, 3]


@pytest.mark.parametrize(("fleet", "message"), [
    ({"vehicle": [{"sysid": 1}]}, "vehicle[0].endpoint: missing required key"),
    ({"vehicle": [{"sysid": 1, "endpoint": "serial:/dev/x"}]}, "vehicle[0].endpoint: endpoint"),
    ({"vehicle": [{"sysid": 0, "endpoint": "udpin://0.0.0.0:1"}]}, "vehicle[0].sysid: must be an integer"),
    ({"vehicle": [{"sysid": 1, "endpoint": "udpin://0.0.0.0:14540", "flavor": "px4"}]},
     "vehicle[0].flavor: unknown key"),
    ({"vehicle": [{"sysid": 1, "endpoint": "udpin://0.0.0.0:1"}, {"sysid": 1, "endpoint": "udpin://0.0.0.0:2"}]},
     "vehicle.sysid: appears twice (got 1)"),
])
def test_fleet_file_errors_name_the_key_and_the_value(fleet: dict[str, Any], message: str) -> None:
    with pytest.raises(MissionError, match=re.escape("fleet.toml: " + message)):
        parse_fleet(fleet, "fleet.toml")


def test_a_fleet_of_the_wrong_size_is_a_one_line_usage_error(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    fleet = tmp_path / "fleet.toml"
    fleet.write_text('[[vehicle]]\nsysid = 1\nendpoint = "serial:///dev/ttyUSB0"\n', encoding="utf-8")
    assert main(["preflight", str(U_TRAP), "--fleet", str(fleet)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"mavformation preflight: error: {fleet}: vehicle: 1 vehicles for a mission of 7", err


# ------------------------------------------------------------------------------- against the sim
@pytest.mark.integration
def test_preflight_against_the_simulator_is_go_with_every_check_of_every_vehicle(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, report, out = _preflight(tmp_path, capsys, U_TRAP)
    assert code == 0 and report["go"] is True, out
    assert [v["sysid"] for v in report["vehicles"]] == SYSIDS
    names = ["heartbeat", "firmware", "sysid", "disarmed", "gps", "accuracy", "estimator", "battery", "home",
             "failsafe",
             "failsafe action", "geofence", "speed limit", "round trip", "link loss", "signing"]
    for vehicle in report["vehicles"]:
        assert set(vehicle) == {"sysid", "go", "checks"} and vehicle["go"] is True
        assert [c["name"] for c in vehicle["checks"]] == names
        assert all(set(c) == {"name", "ok", "value", "detail"} and c["ok"] for c in vehicle["checks"])
    checks = {c["name"]: c for c in report["vehicles"][0]["checks"]}
    assert checks["heartbeat"]["value"] == "quadrotor px4" and checks["firmware"]["value"] == "1.15.0"
    assert checks["failsafe"]["value"] == "window 5 s"  # COM_OF_LOSS_T 5.5 s, as fly sets it
    assert float(checks["home"]["value"].split()[0]) < 0.5
    assert "GO: 7 of 7 vehicles ready" in out


@pytest.mark.integration
def test_vehicles_spawned_at_another_missions_start_are_no_go_each_named(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    connect = ["--connect", "udpin://127.0.0.1:{BASE+i}", "--offboard-loss-timeout", "5.5"]
    with _external_sim(MISSIONS / "stair_corridor.toml") as sim:
        connect[1] = connect[1].replace("BASE", str(sim.base))
        code, report, out = _preflight(tmp_path, capsys, U_TRAP, *connect)
        # fly runs the same checks first and stays on the ground
        flown = main(["fly", str(U_TRAP), *connect, "--out", str(tmp_path / "run"), "--rerun", "off"])
    assert code == 1 and report["go"] is False
    assert _failed(report) == {s: ["home"] for s in SYSIDS}
    for s in SYSIDS:
        assert f"sysid {s} home: 37." in out and "m from its start slot (> 2 m)" in out, out
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert flown == 1 and summary["phase"] == "preflight", summary["outcome"]
    assert summary["reason"].startswith("preflight NO-GO: sysid 1: home (37.")
    assert summary["safe_state"] == "on the ground (never armed)"
    assert not any(v["armed"] for v in summary["vehicles"])


@pytest.mark.integration
def test_a_vehicle_with_a_too_short_offboard_loss_timeout_is_no_go_by_name(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with _external_sim(U_TRAP, "--param", "4:COM_OF_LOSS_T=0.6") as sim:
        code, report, out = _preflight(tmp_path, capsys, U_TRAP, "--connect",
                                       f"udpin://127.0.0.1:{{{sim.base}+i}}")
    assert code == 1 and _failed(report) == {**{s: [] for s in SYSIDS}, 5: ["failsafe"]}, out
    (check,) = [c for c in report["vehicles"][4]["checks"] if c["name"] == "failsafe"]
    assert check["detail"].startswith("COM_OF_LOSS_T 0.6 s leaves no stale window"), check
    assert "fly --offboard-loss-timeout" in check["detail"]


@pytest.mark.integration
def test_preflight_passes_through_a_30_percent_lossy_link(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    code, report, out = _preflight(tmp_path, capsys, U_TRAP, "--loss", "0.3", "--delay-ms", "50")
    assert code == 0 and report["go"], out
    losses = [float(c["value"].split()[0]) for v in report["vehicles"] for c in v["checks"]
              if c["name"] == "link loss"]
    assert all(10 <= loss <= 50 for loss in losses), losses  # it was lossy, and measured so


@pytest.mark.integration
def test_an_ardupilot_fleet_on_one_radio_port_is_go(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    code, report, out = _preflight(tmp_path, capsys, U_TRAP, "--sim-flavour", "ardupilot", "--sim-radio")
    assert code == 0 and report["go"], out
    checks = {c["name"]: c["value"] for c in report["vehicles"][6]["checks"]}
    assert checks["heartbeat"] == "quadrotor ardupilot" and checks["geofence"] == "on"
    assert checks["speed limit"] == "5 m/s"  # WPNAV_SPEED 500 cm/s


# ------------------------------------------------------------------------------------------- fly
@pytest.mark.integration
def test_fly_dry_run_checks_and_arms_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_dir = tmp_path / "run"
    code = main(["fly", str(short_mission(tmp_path)), "--dry-run", "--speedup", "4", "--out", str(out_dir),
                 "--rerun", "off"])
    out = capsys.readouterr().out
    assert code == 0, out
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["dry_run"] and summary["preflight"]["go"] and summary["success"]
    assert summary["reason"].startswith("dry run: preflight go (7 vehicles)")
    # ... then every vehicle got its mission, fence and rally point: one accepted MISSION_ACK each
    assert "; waypoint plans, fences and rally points uploaded and verified in " in summary["reason"]
    tlog = read_tlog(out_dir / "flight.tlog")
    assert all(tlog.counts[(sysid, "MISSION_ACK")] >= 3 for sysid in range(1, 8)), tlog.counts
    assert summary["safe_state"] == "on the ground (never armed)"
    assert all(not v["armed"] and v["landed_state"] == "ON_GROUND" for v in summary["vehicles"])
    assert "GO: 7 of 7 vehicles ready" in out


@pytest.mark.integration
def test_a_fleet_on_one_shared_radio_port_flies_the_mission(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    out_dir = tmp_path / "run"
    code = main(["fly", str(short_mission(tmp_path)), "--sim-radio", "--speedup", "4", "--out", str(out_dir),
                 "--rerun", "off"])
    out = capsys.readouterr().out
    summary = json.loads((out_dir / "summary.json").read_text())
    assert code == 0 and summary["success"], out
    assert summary["preflight"]["go"] and "fleet: preflight: go" in "\n".join(summary["events"])
    assert summary["safe_state"] == "all landed"


def _pty_radio(master: int, udp: socket.socket, stop: threading.Event) -> None:
    """A serial radio: bytes from the pty go to the simulator's radio port (once it has spoken), datagrams
    from it go into the pty; what the pty cannot take at once is dropped, as a radio's buffer would."""
    sim: tuple[str, int] | None = None
    while not stop.is_set():
        ready, _, _ = select.select([master, udp], [], [], 0.1)
        if udp in ready:
            data, sim = udp.recvfrom(65536)
            with contextlib.suppress(BlockingIOError):
                os.write(master, data)
        if master in ready:
            try:
                data = os.read(master, 65536)
            except OSError:  # the serial side closed
                return
            if sim is not None:
                udp.sendto(data, sim)


@pytest.mark.integration
def test_a_fleet_file_over_one_serial_link_flies_the_mission(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    mission = short_mission(tmp_path)
    master, slave = os.openpty()
    tty.setraw(slave)  # a serial line carries bytes, no terminal processing
    os.set_blocking(master, False)
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    port = udp.getsockname()[1]
    endpoint = f"serial://{os.ttyname(slave)}?baud=115200"
    fleet = tmp_path / "fleet.toml"
    fleet.write_text("".join(f'[[vehicle]]\nsysid = {s}\nendpoint = "{endpoint}"\nflavour = "px4"\n'
                             f'slot = {s - 1}\n\n' for s in SYSIDS), encoding="utf-8")
    stop = threading.Event()
    radio = threading.Thread(target=_pty_radio, args=(master, udp, stop), daemon=True)
    radio.start()
    out_dir = tmp_path / "run"
    try:
        # real time: an external simulator runs free, and a loaded box must keep up with it
        with _external_sim(mission, "--radio-port", str(port)):
            code = main(["fly", str(mission), "--fleet", str(fleet), "--offboard-loss-timeout", "5.5",
                         "--out", str(out_dir), "--rerun", "off"])
    finally:
        stop.set()
        radio.join(5)
        udp.close()
        os.close(master)
        os.close(slave)
    out = capsys.readouterr().out
    summary = json.loads((out_dir / "summary.json").read_text())
    assert code == 0 and summary["success"], out
    assert summary["preflight"]["go"] and summary["safe_state"] == "all landed"
    assert summary["settings"]["connect"] == ",".join([endpoint] * 7)  # one serial link, seven vehicles
