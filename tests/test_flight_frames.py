"""Per-vehicle frames, vehicle limits and the separation guard, end to end against the real simulator:
every vehicle reports LOCAL_POSITION_NED from its own EKF origin (homes scattered over 50 m), the
ground maps them through the mission's anchor; a vehicle with a lower speed limit is flown within it;
a vehicle whose origin is unknown is not flown."""

from __future__ import annotations

import asyncio
import json
import re
from pathlib import Path

import numpy as np
import pytest

from mavformation.bridge import Fleet
from mavformation.bridge.origins import learn_frames
from mavformation.cli import main
from mavformation.errors import LinkError
from mavformation.mission import load_mission
from mavformation.runtime.simproc import SimOptions
from tests.bridge_peer import FAST, Peer
from tests.flight_cases import SPEEDUP, flight_positions, fly, read_tlog
from tests.support import MISSIONS
from tests.telemetry_cases import entity_paths, read_rows

pytestmark = pytest.mark.integration

SCATTER_M = 50.0


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
@pytest.mark.parametrize("name", ["u_trap", "stair_corridor", "random_dense"])
def test_missions_fly_safely_with_every_vehicle_in_its_own_frame(tmp_path: Path, name: str,
                                                                  flavour: str) -> None:
    path = MISSIONS / f"{name}.toml"
    mission = load_mission(path)
    sim = SimOptions(speedup=SPEEDUP, flavour=flavour, origin_scatter_m=SCATTER_M)  # type: ignore[arg-type]
    summary = fly(tmp_path, path, sim=sim, flavour=flavour).summary
    assert summary["success"], summary["outcome"]
    assert summary["min_separation_m"] >= mission.formation.separation_m
    assert summary["min_clearance_m"] > 0.0
    assert summary["max_dpf_m"] is not None and summary["max_dpf_m"] <= 1.0
    frames = summary["vehicle_setup"]["frames"]
    assert {f["source"] for f in frames} == {"GPS_GLOBAL_ORIGIN"}
    origins = np.array([f["origin_ned_m"] for f in frames])
    assert float(np.max(np.ptp(origins[:, :2], axis=0))) > SCATTER_M / 3  # the frames really differ
    # the tlog, read back apart from the bridge: each vehicle's own LOCAL_NED through its HOME_POSITION
    tlog = read_tlog(Path(summary["files"]["tlog"]))
    for xy in flight_positions(tlog, mission.vehicles.home):
        assert float(np.min(mission.world.distance(xy))) > mission.formation.vehicle_radius_m


def test_the_u_trap_keeps_its_separation_on_the_px4_dynamics_calibrated_against_px4_sitl(
        tmp_path: Path) -> None:
    # the vehicles lag by up to ~0.6 m and their velocity integrators overshoot when the guard holds:
    # the guard's prediction has to cover it (docs/calibration.md, last section)
    path = MISSIONS / "u_trap.toml"
    mission = load_mission(path)
    sim = SimOptions(speedup=SPEEDUP, origin_scatter_m=SCATTER_M, dynamics="calibrated")
    summary = fly(tmp_path, path, sim=sim).summary
    assert summary["success"], summary["outcome"]
    assert summary["min_separation_m"] >= mission.formation.separation_m
    assert summary["max_dpf_m"] is not None and summary["max_dpf_m"] <= 1.0


def test_a_fleet_taking_off_away_from_its_slots_assembles_without_a_close_pair(tmp_path: Path) -> None:
    path = MISSIONS / "u_trap.toml"
    mission = load_mission(path)
    # every vehicle takes off up to 8 m from its slot (clear of the traps, 20 m away), in its own frame
    sim = SimOptions(speedup=SPEEDUP, origin_scatter_m=SCATTER_M, spawn_scatter_m=16.0)
    # (preflight refuses a home more than 2 m from its slot, a fleet set down where it is meant to be: the
    # assembly from afar is what is under test, so it is skipped as `fly --skip-preflight` would)
    result = fly(tmp_path, path, sim=sim, preflight=False, rerun=None)  # (None: the default flight.rrd)
    summary = result.summary
    assert summary["success"], summary["outcome"]
    assembly = summary["assembly"]
    assert assembly["duration_s"] > 8.0  # the vehicles really flew in from afar
    assert assembly["min_planned_separation_m"] >= assembly["required_m"] - 1e-3
    # judged on what the vehicles reported while assembling, not on the plan
    assert assembly["flown_min_separation_m"] >= mission.formation.separation_m
    assert summary["min_separation_m"] >= mission.formation.separation_m
    assert summary["min_clearance_m"] > 0.0
    assert any(e.endswith("sidesteps") and "assembly planned" in e for e in summary["events"])
    # the plan is in the recording and the run directory's scene, one track per vehicle
    assert "/world/plan/assembly" in entity_paths(result.run_dir / "flight.rrd")
    scene = json.loads((result.run_dir / "scene.json").read_text(encoding="utf-8"))
    assert len(scene["assembly_xy_m"]) == mission.formation.count


@pytest.mark.parametrize(("flavour", "param", "value"), [("px4", "MPC_XY_VEL_MAX", 1.2),
                                                        ("ardupilot", "WPNAV_SPEED", 120.0)])
def test_a_slow_vehicle_is_flown_within_its_limit_and_the_guard_holds_the_formation(
        tmp_path: Path, flavour: str, param: str, value: float) -> None:
    path = MISSIONS / "u_trap.toml"
    mission = load_mission(path)
    slow = SimOptions(speedup=SPEEDUP, flavour=flavour, origin_scatter_m=SCATTER_M,  # type: ignore[arg-type]
                      params=(f"3:{param}={value:g}",))
    # the limits read at connect slow the whole maneuver down to the slow vehicle
    for sub in ("limited", "guarded"):
        (tmp_path / sub).mkdir()
    # (preflight refuses a vehicle slower than the cruise speed, conservatively: here the flight is what
    # is under test, so it is skipped as `fly --skip-preflight` would)
    summary = fly(tmp_path / "limited", path, sim=slow, flavour=flavour, preflight=False).summary
    assert summary["success"], summary["outcome"]
    limit = summary["vehicle_setup"]["progress_limit"]
    assert limit["speed_limit_m_s"] == pytest.approx(1.2)
    assert limit["factor"] < 1.0
    assert limit["factor"] * limit["required_speed_m_s"] <= limit["margin"] * 1.2 + 1e-3  # rounded
    assert summary["min_separation_m"] >= mission.formation.separation_m
    # told to ignore the limit (the maneuver may use 10x it), the vehicle falls behind: the run-time
    # guard slows and holds the progress instead of letting a pair close
    summary = fly(tmp_path / "guarded", path, sim=slow, flavour=flavour, preflight=False,
                  flight={"limit_margin": 10.0}).summary
    guard = summary["guard"]
    assert guard["interventions"] >= 1 and guard["slowed_s"] > 0.0 and guard["min_rate"] < 1.0
    assert any("separation guard" in e for e in summary["events"])
    assert summary["min_separation_m"] >= mission.formation.separation_m, summary["outcome"]
    assert summary["min_clearance_m"] > 0.0


def test_a_vehicle_whose_origin_is_unknown_is_not_flown() -> None:
    async def main() -> None:
        peer = await Peer.start(sysid=4)  # answers nothing about where its LOCAL_NED frame lies
        beat = asyncio.create_task(peer.beat_forever())
        fleet = await Fleet.open([f"udpout://127.0.0.1:{peer.port}"], [4], options=FAST,
                                 discovery_timeout_s=5.0)
        try:
            await fleet.wait_healthy(5.0)
            with pytest.raises(LinkError, match=r"origin unknown for #0 sysid 4"):
                await learn_frames(fleet, (47.4, 8.5, 488.0), timeout_s=1.0)
            asked = {int(m.param1) for m in peer.of_type("COMMAND_LONG") if m.command == 512}
            assert asked == {49, 242}  # GPS_GLOBAL_ORIGIN and HOME_POSITION were requested
        finally:
            beat.cancel()
            await fleet.close()
            assert peer.transport is not None
            peer.transport.close()

    asyncio.run(asyncio.wait_for(main(), 20.0))


def test_a_replay_draws_every_vehicle_where_it_flew(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """A flight whose vehicles report from EKF origins scattered over 50 m, replayed from its tlog:
    with the mission, every replayed position is the flight's own recording of it (flight.rrd, the
    ground's mission-frame positions, compared from arming on: the live sink records the positions
    it receives before the ground has learnt the frames in each vehicle's own); without, the same fleet
    in the lowest sysid's frame."""
    path = MISSIONS / "u_trap.toml"
    rrd = tmp_path / "flight.rrd"
    sim = SimOptions(speedup=SPEEDUP, origin_scatter_m=SCATTER_M)
    summary = fly(tmp_path, path, sim=sim, rerun=("save", str(rrd))).summary
    assert summary["success"], summary["outcome"]
    tlog = summary["files"]["tlog"]
    origins = {f["sysid"]: np.array(f["origin_ned_m"]) for f in summary["vehicle_setup"]["frames"]}
    lowest = origins[min(origins)]
    # the frames really differ (by more than the fleet's spacing): a replay in the vehicles' own frames
    # would not match the recording anywhere
    assert float(np.max(np.ptp(np.stack(list(origins.values()))[:, :2], axis=0))) > SCATTER_M / 3
    t_events, texts = read_rows(rrd, "/events", "TextLog:text")
    armed = min(t for t, row in zip(t_events, texts, strict=True) if any(x.endswith(": armed") for x in row))
    for args, shift_ne in (([], lowest[:2]), (["--mission", str(path)], np.zeros(2))):
        out = tmp_path / f"replay{len(args)}.rrd"
        assert main(["replay", tlog, *args, "--rerun", "save", str(out)]) == 0
        # the safety figures from the tlog alone agree with the flight's verdict (the replay samples at
        # the control ticks, the verdict at every report: a little farther apart, never closer)
        closest = re.search(r"closest pair (\d+\.\d+) m", capsys.readouterr().out)
        assert closest is not None
        printed = float(closest.group(1))  # to 0.01 m
        assert summary["min_separation_m"] - 0.005 <= printed < summary["min_separation_m"] + 0.05
        for sysid in origins:
            t_all, cells = read_rows(rrd, f"/world/uav/{sysid}/pos", "Points2D:positions")
            t_live, live = t_all[t_all >= armed], [c for t, c in zip(t_all, cells, strict=True) if t >= armed]
            t_rep, rep = read_rows(out, f"/world/uav/{sysid}/pos", "Points2D:positions")
            at = {round(t * 1000): row[0] for t, row in zip(t_rep, rep, strict=True)}
            assert t_live.size > 100 and set(at) >= {round(t * 1000) for t in t_live}
            flown = np.array([row[0] for row in live])  # (east, north) in the mission frame
            np.testing.assert_allclose([at[round(t * 1000)] for t in t_live], flown - shift_ne[::-1],
                                       atol=5e-3)
