"""Exported waypoint plans: MAVSDK (a third-party implementation) reads every `.plan` and `.waypoints`
file with its own importers and the items survive a round trip through the simulator; export -> import
gives the same world (and the same planned path); every vehicle's waypoints follow its reference."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

from mavformation.cli import main
from mavformation.mission import Mission, load_mission
from mavformation.planning.pipeline import plan_tape
from mavformation.runtime.prepare import prepare_flight
from mavformation.waypoints.export import FINAL_ACCEPT_M, ExportSettings, schedules
from mavformation.waypoints.fence import to_core
from mavformation.waypoints.items import NAV_WAYPOINT, WaypointItem
from mavformation.waypoints.qgc_plan import read_plan
from mavformation.waypoints.wpl import parse_wpl
from tests.sim_harness import loopback_sim

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
SHIPPED = ("u_trap", "stair_corridor", "random_dense")


def _export(root: Path, *options: str) -> dict[str, Path]:
    for name in SHIPPED:
        assert main(["export", str(MISSIONS / f"{name}.toml"), *options, "--out", str(root / name)]) == 0
    return {name: root / name for name in SHIPPED}


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every shipped mission's QGroundControl `.plan` files, by mission name."""
    return _export(tmp_path_factory.mktemp("plan"))


@pytest.fixture(scope="module")
def exported_wpl(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The same as Mission Planner `.waypoints` files (only the MAVSDK test reads them)."""
    return _export(tmp_path_factory.mktemp("wpl"), "--format", "wpl")


def _same_world(a: Mission, b: Mission) -> None:
    assert (a.world.bounds.bbox == pytest.approx(b.world.bounds.bbox, abs=1e-6))
    assert len(a.world.obstacles) == len(b.world.obstacles)
    bounds = a.world.bounds
    grid = np.stack(np.meshgrid(np.linspace(bounds.xmin, bounds.xmax, 121),
                                np.linspace(bounds.ymin, bounds.ymax, 121)), axis=-1).reshape(-1, 2)
    assert np.max(np.abs(a.world.signed_distance(grid) - b.world.signed_distance(grid))) < 1e-6
    assert a.start_xy_m == pytest.approx(b.start_xy_m, abs=1e-6)
    assert a.goal_xy_m == pytest.approx(b.goal_xy_m, abs=1e-6)


@pytest.mark.parametrize("name", SHIPPED)
def test_export_then_import_gives_the_same_world_and_plan(name: str, exported: dict[str, Path],
                                                          tmp_path: Path) -> None:
    original = load_mission(MISSIONS / f"{name}.toml")
    out = tmp_path / "back.toml"
    assert main(["import", str(exported[name] / "uav1.plan"), "--out", str(out),
                 "--formation", str(MISSIONS / f"{name}.toml")]) == 0
    imported = load_mission(out)
    _same_world(original, imported)
    assert imported.vehicles.altitude_m == original.vehicles.altitude_m
    assert imported.formation.positions_m.tolist() == original.formation.positions_m.tolist()

    def plan(m: Mission) -> float:
        out = plan_tape(m.free_space(), m.start_xy_m, m.goal_xy_m, original.planner,
                        np.random.default_rng(original.planner.seed), time.perf_counter)
        assert out.tape is not None
        return out.tape.length_m

    assert plan(dataclasses.replace(imported, planner=original.planner)) == pytest.approx(plan(original),
                                                                                         rel=1e-6)


@pytest.mark.parametrize("name", SHIPPED)
def test_every_vehicle_flies_its_reference_on_time(name: str, exported: dict[str, Path]) -> None:
    mission = load_mission(MISSIONS / f"{name}.toml")
    maneuver = prepare_flight(mission, time.perf_counter).maneuver
    assert maneuver is not None
    settings = ExportSettings()
    home = (mission.vehicles.home_lat_deg, mission.vehicles.home_lon_deg, mission.vehicles.home_alt_m)
    times = np.linspace(0.0, maneuver.duration_s, 400)
    refs = np.stack([maneuver.reference_at_time(float(t)).position_m for t in times])  # (T, N, 2)
    for i, legs in enumerate(schedules(maneuver, settings)):
        plan, _ = read_plan(exported[name] / f"uav{mission.vehicles.sysid_of(i)}.plan")
        timed = [(item, t) for item, t in zip(plan.mission, plan.arrival_s, strict=True)
                 if item.command == NAV_WAYPOINT]
        assert [t for _, t in timed] == pytest.approx(legs.times_s.tolist())
        assert timed[-1][1] == pytest.approx(maneuver.duration_s)
        # the switch points (where the autopilot turns to the next leg) are the reference at those times
        on_time = np.array([maneuver.reference_at_time(float(t)).position_m[i] for t in legs.times_s])
        assert np.max(np.hypot(*(legs.switch_m - on_time).T)) < 1e-9
        # each file waypoint lies its acceptance radius (param2) beyond its switch point
        xy = to_core(np.array([[item.lat_deg, item.lon_deg] for item, _ in timed]), home)
        radius = np.array([item.params[1] for item, _ in timed])
        gaps = np.hypot(*(xy - legs.switch_m).T)
        assert gaps[1:-1] == pytest.approx(radius[1:-1], abs=0.01)
        assert gaps[-1] < 0.01 and radius[-1] == pytest.approx(FINAL_ACCEPT_M)
        # between switch points the time-aligned legs stay within the tolerance of the reference (tested
        # on the 0.1 s samples the legs are cut on; between them the curvature may add a little)
        chord = np.stack([np.interp(times, legs.times_s, legs.switch_m[:, k]) for k in (0, 1)], axis=1)
        assert np.max(np.hypot(*(refs[:, i] - chord).T)) <= 1.05 * settings.tolerance_m


def _raw(item: Any) -> tuple[int, int, bool, tuple[float, ...], int, int, float]:
    params = (item.param1, item.param2, item.param3, item.param4)
    return (item.command, item.frame, bool(item.autocontinue), params, item.x, item.y, item.z)


def _ours(item: WaypointItem) -> tuple[int, int, bool, tuple[float, ...], int, int, float]:
    return (item.command, item.frame, item.autocontinue, item.params, round(item.lat_deg * 1e7),
            round(item.lon_deg * 1e7), item.alt_m)


def _assert_same(theirs: list[Any], ours: tuple[WaypointItem, ...], what: str) -> None:
    assert len(theirs) == len(ours), what
    for k, (a, b) in enumerate(zip(theirs, ours, strict=True)):
        ra, rb = _raw(a), _ours(b)
        assert ra[:3] == rb[:3] and ra[4:6] == rb[4:6], (what, k, ra, rb)
        for x, y in [*zip(ra[3], rb[3], strict=True), (ra[6], rb[6])]:
            close = (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, rel=1e-6, abs=1e-4)
            assert close, (what, k, ra, rb)


@pytest.mark.integration
def test_mavsdk_imports_every_exported_plan_and_the_items_round_trip_through_the_simulator(
        exported: dict[str, Path], exported_wpl: dict[str, Path]) -> None:
    async def main_async(port: int) -> None:
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        await m.__aenter__()
        try:
            await m.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await m.first_autopilot(timeout_s=10)
            raw = MissionRawAsync(system)
            for name in SHIPPED:
                for path in sorted(exported[name].glob("uav*.plan")):
                    ours, _ = read_plan(path)
                    data = await raw.import_qgroundcontrol_mission(str(path))
                    _assert_same(data.mission_items, ours.mission, f"{path} mission (import)")
                    _assert_same(data.geofence_items, ours.fence, f"{path} fence (import)")
                    _assert_same(data.rally_items, ours.rally, f"{path} rally (import)")
                    await raw.upload_mission(data.mission_items)
                    await raw.upload_geofence(data.geofence_items)
                    await raw.upload_rally_points(data.rally_items)
                    _assert_same(await raw.download_mission(), ours.mission, f"{path} mission (sim)")
                    _assert_same(await raw.download_geofence(), ours.fence, f"{path} fence (sim)")
                    _assert_same(await raw.download_rallypoints(), ours.rally, f"{path} rally (sim)")
                for path in sorted(exported_wpl[name].glob("uav?.waypoints")):
                    home, items = parse_wpl(path.read_text(), str(path), has_home=True)
                    data = await raw.import_mission_planner_mission(str(path))
                    # MAVSDK keeps the file's home line 0 (ArduPilot numbering)
                    _assert_same(data.mission_items[1:], items, f"{path} (import)")
                    assert home is not None and data.mission_items[0].x == round(home[0] * 1e7)
            timing = json.loads((exported_wpl["u_trap"] / "timing.json").read_text())
            assert set(timing["arrival_s"]) == {f"uav{k}" for k in range(1, 8)}
        finally:
            await m.__aexit__(None, None, None)

    with loopback_sim(1, "--speedup", "2") as sim:
        asyncio.run(main_async(sim.base))


def test_bad_plan_files_are_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "m.toml")
    cases = {
        "not json": ("{", "not valid JSON"),
        "wrong type": ('{"fileType": "Mission", "version": 1}', 'fileType: must be "Plan"'),
        "no fence": ('{"fileType": "Plan", "version": 1, "mission": {"version": 2, "items": [], '
                     '"plannedHomePosition": [47.0, 8.0, 400.0]}, "geoFence": {"version": 2}}',
                     "the geofence has no inclusion polygon"),
        "bad item": ('{"fileType": "Plan", "version": 1, "mission": {"version": 2, "items": [{"type": '
                     '"ComplexItem"}], "plannedHomePosition": [47.0, 8.0, 400.0]}}',
                     "mission.items[0].type: only SimpleItem is supported"),
    }
    for name, (text, message) in cases.items():
        path = tmp_path / f"{name.replace(' ', '_')}.plan"
        path.write_text(text)
        assert main(["import", str(path), "--out", out]) == 2, name
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (name, err)
