"""Uploaded geofences are enforced by the simulator: a vehicle flying its mission into an exclusion zone
gets the flavour's fence action (PX4 GF_ACTION, ArduPilot FENCE_ACTION with FENCE_ENABLE) and stops
short of the waypoint behind it; unit checks of the zone geometry."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from mavformation_sim.fence import Zones

from mavformation.bridge import Fleet
from mavformation.state import FlightMode
from mavformation.waypoints.fence import to_geodetic
from mavformation.waypoints.items import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_POLYGON_VERTEX_INCLUSION,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    NAV_WAYPOINT,
    PlanType,
    WaypointItem,
)
from tests.sim_harness import loopback_sim

HOME = (47.397742, 8.545594, 488.0)


def _item(command: int, xy: tuple[float, float], params: tuple[float, float, float, float], alt: float,
          frame: int = FRAME_GLOBAL) -> WaypointItem:
    (lat, lon), = to_geodetic(np.array([xy]), HOME)
    return WaypointItem(command, frame, params, float(lat), float(lon), alt, autocontinue=False)


def test_zones_flag_exclusions_and_leaving_the_inclusion_polygon() -> None:
    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    zones = Zones((square,), (square[::-1] * 0.2 + 4.0,), (), ((8.0, 8.0, 1.0),))
    assert zones.breach(1.0, 1.0) is None
    assert zones.breach(5.0, 5.0) == "inside exclusion polygon 0"
    assert zones.breach(8.2, 8.3) == "inside exclusion circle 0"
    assert zones.breach(11.0, 5.0) == "outside the inclusion zone"


@pytest.mark.integration
@pytest.mark.parametrize(("flavour", "params", "expected"), [
    ("px4", {}, FlightMode.HOLD),  # GF_ACTION 2 (PX4's default): hold
    ("px4", {"GF_ACTION": 5}, FlightMode.LAND),
    ("ardupilot", {"FENCE_ENABLE": 1}, FlightMode.RTL),  # FENCE_ACTION 1 (the default): RTL
])
def test_a_mission_into_an_exclusion_circle_triggers_the_fence_action(
        flavour: str, params: dict[str, float], expected: FlightMode) -> None:
    # the vehicle spawns at home: fly 40 m east through a 5 m exclusion circle centred 20 m east
    fence = (*(_item(FENCE_POLYGON_VERTEX_INCLUSION, xy, (4.0, 0.0, 0.0, 0.0), 0.0)
               for xy in ((-50.0, -50.0), (50.0, -50.0), (50.0, 50.0), (-50.0, 50.0))),
             _item(FENCE_CIRCLE_EXCLUSION, (20.0, 0.0), (5.0, 0.0, 0.0, 0.0), 0.0))
    mission = tuple(_item(NAV_WAYPOINT, xy, (0.0, 1.0, 0.0, float("nan")), 5.0, FRAME_GLOBAL_RELATIVE_ALT)
                    for xy in ((0.0, 0.0), (40.0, 0.0)))

    async def main(base: int) -> None:
        fleet = await Fleet.open(f"udpin://127.0.0.1:{{{base}+i}}", [1])
        async with fleet:
            await fleet.wait_healthy(20.0)
            link = fleet.link(0)
            for name, value in params.items():
                await link.set_param(name, value)
            await link.upload_plan(PlanType.FENCE, fence)
            await link.upload_plan(PlanType.MISSION, mission, home=HOME)
            await fleet.takeoff(5.0, timeout_s=60.0)
            await link.set_mode(FlightMode.MISSION)
            assert await link.wait_for(lambda: link.mode is expected, 60.0), link.mode
            assert any("Geofence breached: inside exclusion circle 0" in text for _, text in link.statustexts)
            east = float(link.telemetry.position_ned_m[1])
            assert 14.0 < east < 20.0, east  # stopped at the circle's edge, not past its centre
            if expected is not FlightMode.LAND:
                await fleet.land(wait=True, timeout_s=60.0)

    with loopback_sim(1, "--flavour", flavour, "--speedup", "4") as sim:
        asyncio.run(main(sim.base))
    assert sim.returncode == 0
