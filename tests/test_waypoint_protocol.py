"""The bridge's mission-protocol client against the real simulator process: upload, download, clear and
set-current of MISSION, FENCE and RALLY plans, on both flavours, on a clean link and at 30 % loss; and the
`upload` / `download` commands for a whole fleet."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from mavformation.bridge import Fleet
from mavformation.bridge.link import VehicleLink
from mavformation.cli import main
from mavformation.waypoints.items import (
    DO_CHANGE_SPEED,
    FENCE_CIRCLE_EXCLUSION,
    FENCE_POLYGON_VERTEX_INCLUSION,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_MISSION,
    NAV_WAYPOINT,
    RALLY_POINT,
    PlanType,
    WaypointItem,
    items_match,
)
from mavformation.waypoints.qgc_plan import read_plan
from tests.sim_harness import loopback_sim
from tests.support import MISSIONS

pytestmark = pytest.mark.integration
LAT, LON = 47.397742, 8.545594
NAN = float("nan")


def _mission(n: int) -> tuple[WaypointItem, ...]:
    speed = WaypointItem(DO_CHANGE_SPEED, FRAME_MISSION, (1.0, 2.5, -1.0, 0.0), 0.0, 0.0, 0.0)
    legs = tuple(WaypointItem(NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.5, 0.0, NAN),
                              LAT + 1e-5 * k, LON + 2e-5 * k, 10.0) for k in range(n))
    return (speed, *legs)


FENCE = (
    *(WaypointItem(FENCE_POLYGON_VERTEX_INCLUSION, FRAME_GLOBAL, (4.0, 0.0, 0.0, 0.0),
                   LAT + dy, LON + dx, 0.0)
      for dx, dy in ((0.0, 0.0), (1e-3, 0.0), (1e-3, 1e-3), (0.0, 1e-3))),
    WaypointItem(FENCE_CIRCLE_EXCLUSION, FRAME_GLOBAL, (3.5, 0.0, 0.0, 0.0), LAT + 5e-4, LON + 5e-4, 0.0),
)
RALLY = (WaypointItem(RALLY_POINT, FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.0, 0.0, 0.0), LAT, LON, 10.0),)


async def _round_trips(link: VehicleLink, mission_items: int) -> None:
    plans = {PlanType.MISSION: _mission(mission_items), PlanType.FENCE: FENCE, PlanType.RALLY: RALLY}
    for kind, items in plans.items():
        await link.upload_plan(kind, items, home=(LAT, LON, 488.0))
    for kind, items in plans.items():  # every type kept apart: uploading one leaves the others
        got = await link.download_plan(kind)
        assert items_match(got, items), (kind, got)
    await link.set_current_item(2)
    assert await link.wait_for(lambda: link.mission_progress().current == 2, 10.0)
    for kind in plans:
        await link.clear_plan(kind)
        assert await link.download_plan(kind) == ()


@pytest.mark.parametrize(("flavour", "loss"), [("px4", 0.0), ("ardupilot", 0.0), ("px4", 0.3),
                                               ("ardupilot", 0.3)])
def test_plans_round_trip_through_the_simulator(flavour: str, loss: float) -> None:
    count = 3

    async def main(base: int) -> None:
        fleet = await Fleet.open(f"udpin://127.0.0.1:{{{base}+i}}", list(range(1, count + 1)))
        async with fleet:
            await fleet.wait_healthy(20.0)
            await asyncio.gather(*(_round_trips(fleet.link(i), 20) for i in range(count)))

    with loopback_sim(count, "--flavour", flavour, "--loss", str(loss), "--seed", "3",
                      "--speedup", "2") as sim:
        asyncio.run(main(sim.base))


def test_upload_and_download_commands_round_trip_a_fleet(tmp_path: Path) -> None:
    mission = MISSIONS / "u_trap.toml"
    with loopback_sim(7, "--speedup", "2") as sim:
        connect = f"udpin://127.0.0.1:{{{sim.base}+i}}"
        assert main(["upload", str(mission), "--connect", connect]) == 0
        stored = str(tmp_path / "stored")
        assert main(["download", "--connect", connect, "--count", "7", "--out", stored]) == 0
    assert main(["export", str(mission), "--out", str(tmp_path / "exported")]) == 0
    for sysid in range(1, 8):
        stored, _ = read_plan(tmp_path / "stored" / f"uav{sysid}.plan")
        exported, _ = read_plan(tmp_path / "exported" / f"uav{sysid}.plan")
        for kind in PlanType:
            assert items_match(stored.items(kind), exported.items(kind)), (sysid, kind)


def test_upload_and_download_take_a_fleet_file_and_give_each_slot_its_plan(tmp_path: Path) -> None:
    mission = MISSIONS / "u_trap.toml"
    with loopback_sim(7, "--speedup", "2") as sim:
        # slot i is flown by sysid 7 - i: the plan of slot i must reach that vehicle
        fleet = tmp_path / "fleet.toml"
        fleet.write_text("".join(f'[[vehicle]]\nsysid = {7 - i}\nslot = {i}\n'
                                 f'endpoint = "udpin://127.0.0.1:{sim.base + 6 - i}"\n\n' for i in range(7)),
                         encoding="utf-8")
        assert main(["upload", str(mission), "--fleet", str(fleet)]) == 0
        assert main(["download", "--fleet", str(fleet), "--out", str(tmp_path / "stored")]) == 0
    assert main(["export", str(mission), "--out", str(tmp_path / "exported")]) == 0
    for slot in range(7):
        stored, _ = read_plan(tmp_path / "stored" / f"uav{7 - slot}.plan")
        exported, _ = read_plan(tmp_path / "exported" / f"uav{slot + 1}.plan")
        for kind in PlanType:
            assert items_match(stored.items(kind), exported.items(kind)), (slot, kind)

