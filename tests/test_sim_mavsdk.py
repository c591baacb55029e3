"""A real MAVSDK 4.x client flies three simulated PX4 vehicles at once (the sim is a real subprocess).

Per vehicle, concurrently, one Mavsdk instance each (`udpin://127.0.0.1:{port}`): connect, health and
home, position telemetry, param get/set, arm, takeoff, offboard position and velocity moves, mission
upload/download/clear, a mission flown to completion with its progress, the offboard-loss failsafe
(the ground station goes away mid-offboard; a new one sees the COM_OBL_RC_ACT mode), land and auto-disarm.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator, Callable
from typing import Any, TypeVar

import mavsdk
import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.mission import MissionItem, MissionPlan
from mavsdk.plugins.offboard import PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.telemetry import FlightMode, LandedState

from tests.sim_harness import loopback_sim

pytestmark = pytest.mark.integration
COUNT = 3
SPEEDUP = 3.0
T = TypeVar("T")


async def first(gen: AsyncIterator[T], pred: Callable[[T], bool], timeout_s: float, what: str) -> T:
    async def scan() -> T:
        async for value in gen:
            if pred(value):
                return value
        raise AssertionError(f"{what}: stream ended")

    try:
        return await asyncio.wait_for(scan(), timeout_s)
    except TimeoutError:
        raise AssertionError(f"{what}: not seen within {timeout_s} s") from None


async def connect(port: int) -> tuple[Mavsdk, Any]:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    m = Mavsdk(cfg)
    await m.__aenter__()
    await m.add_any_connection(f"udpin://127.0.0.1:{port}")
    system = await m.first_autopilot(timeout_s=10)
    assert system is not None, f"no autopilot on port {port}"
    return m, system


def distance(pos: Any, target: tuple[float, float, float]) -> float:
    p = pos.position
    return math.dist((p.north_m, p.east_m, p.down_m), target)


async def steer_by_velocity(tel: Any, off: Any, target: tuple[float, float, float], timeout_s: float) -> None:
    """Fly to ``target`` with velocity setpoints only (P steering, at most 2 m/s), then command zero."""

    async def scan() -> None:
        k = 0
        async for p in tel.subscribe_position_velocity_ned():
            here = (p.position.north_m, p.position.east_m, p.position.down_m)
            error = [t - h for t, h in zip(target, here, strict=True)]
            gap = math.hypot(*error)
            if gap < 0.25:
                return
            k += 1
            if k % 5 == 1:  # ~10 Hz of setpoint updates from the 50 Hz telemetry
                gain = min(1.0, 2.0 / gap)
                await off.set_velocity_ned(VelocityNedYaw(*(gain * e for e in error), 0.0))

    try:
        await asyncio.wait_for(scan(), timeout_s)
    except TimeoutError:
        raise AssertionError(f"velocity steering did not reach {target} within {timeout_s} s") from None
    await off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))


async def fly(i: int, port: int, vehicle: dict[str, Any]) -> dict[str, Any]:
    report: dict[str, Any] = {}
    m, system = await connect(port)
    tel, act, off, par, mis = (
        TelemetryAsync(system),
        ActionAsync(system),
        OffboardAsync(system),
        ParamAsync(system),
        MissionAsync(system),
    )
    # health and home
    await first(
        tel.subscribe_health(),
        lambda h: (
            h.is_home_position_ok and h.is_armable and h.is_local_position_ok and h.is_global_position_ok
        ),
        10,
        "health ok",
    )
    home = await first(tel.subscribe_home(), lambda h: True, 10, "home")
    assert home.latitude_deg == pytest.approx(vehicle["home"]["lat_deg"], abs=1e-6)
    assert home.longitude_deg == pytest.approx(vehicle["home"]["lon_deg"], abs=1e-6)
    assert home.absolute_altitude_m == pytest.approx(vehicle["home"]["alt_m"], abs=0.01)
    pos = await first(tel.subscribe_position_velocity_ned(), lambda p: True, 5, "local position")
    # MAVSDK works in the vehicle's own LOCAL_NED frame: its spawn point seen from its own EKF origin
    spawn = [s - o for s, o in zip(vehicle["spawn_ned_m"], vehicle["local_origin_ned_m"], strict=True)]
    assert distance(pos, (spawn[0], spawn[1], 0.0)) < 0.05
    # params
    assert await par.get_param_int("MAV_SYS_ID") == vehicle["sysid"]
    await par.set_param_float("MIS_TAKEOFF_ALT", 5.0)
    assert await par.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(5.0)
    assert await act.get_takeoff_altitude() == pytest.approx(5.0)
    await par.set_param_float("MPC_XY_CRUISE", 8.0)
    assert await par.get_param_float("MPC_XY_CRUISE") == pytest.approx(8.0)
    # arm and take off
    await act.arm()
    await first(tel.subscribe_armed(), bool, 5, "armed")
    await act.takeoff()
    await first(tel.subscribe_in_air(), bool, 10, "in air")
    await first(
        tel.subscribe_position_velocity_ned(), lambda p: p.position.down_m - spawn[2] < -4.7, 20, "5 m"
    )
    await first(tel.subscribe_flight_mode(), lambda f: f == FlightMode.HOLD, 10, "hold after takeoff")
    # offboard: position, then velocity, then position again
    target = (spawn[0] + 6.0, spawn[1] + 2.0, -7.0)
    await off.set_position_ned(PositionNedYaw(*target, 0.0))
    await off.start()
    await first(tel.subscribe_flight_mode(), lambda f: f == FlightMode.OFFBOARD, 5, "offboard")
    await first(
        tel.subscribe_position_velocity_ned(), lambda p: distance(p, target) < 0.5, 20, "offboard target"
    )
    await off.set_velocity_ned(VelocityNedYaw(0.0, 2.0, 0.0, 0.0))
    moving = await first(
        tel.subscribe_position_velocity_ned(),
        lambda p: abs(p.velocity.east_m_s - 2.0) < 0.1 and abs(p.velocity.north_m_s) < 0.1,
        10,
        "velocity setpoint",
    )
    report["velocity"] = moving.velocity.east_m_s
    by_velocity = (spawn[0] + 2.0, spawn[1] + 9.0, -6.5)
    await steer_by_velocity(tel, off, by_velocity, 20)
    await asyncio.sleep(1.0 / SPEEDUP)  # 1 s sim at zero velocity: it stays at the target
    held = await first(tel.subscribe_position_velocity_ned(), lambda p: True, 5, "held position")
    assert distance(held, by_velocity) < 0.5
    back = (spawn[0], spawn[1], -6.0)
    await off.set_position_ned(PositionNedYaw(*back, 0.0))
    await first(tel.subscribe_position_velocity_ned(), lambda p: distance(p, back) < 0.5, 20, "offboard back")
    await off.stop()
    await first(tel.subscribe_flight_mode(), lambda f: f == FlightMode.HOLD, 5, "hold after offboard")
    # mission: upload, download, clear, upload again, fly to completion
    lat0, lon0 = vehicle["home"]["lat_deg"], vehicle["home"]["lon_deg"]
    dlat = 1.0 / 111_195.0  # ~1 m of latitude
    items = [
        MissionItem(
            lat0 + k * 8 * dlat,
            lon0,
            6.0 + k,
            6.0,
            True,
            float("nan"),
            float("nan"),
            MissionItem.CameraAction.NONE,
            float("nan"),
            1.0,
            1.0,
            float("nan"),
            float("nan"),
            MissionItem.VehicleAction.NONE,
        )
        for k in (1, 2, 3)
    ]
    await mis.upload_mission(MissionPlan(items))
    downloaded = await mis.download_mission()
    assert len(downloaded.mission_items) == 3
    assert downloaded.mission_items[2].latitude_deg == pytest.approx(items[2].latitude_deg, abs=1e-6)
    assert downloaded.mission_items[1].relative_altitude_m == pytest.approx(8.0, abs=0.01)
    await mis.clear_mission()
    assert len((await mis.download_mission()).mission_items) == 0
    await mis.upload_mission(MissionPlan(items))
    await mis.start_mission()
    progress: list[tuple[int, int]] = []

    def note(p: Any) -> bool:
        progress.append((p.current, p.total))
        return p.current == p.total

    await first(mis.subscribe_mission_progress(), note, 40, "mission finished")
    assert await mis.is_mission_finished()
    report["progress"] = progress
    last = await first(tel.subscribe_position(), lambda p: True, 5, "position after mission")
    assert last.latitude_deg == pytest.approx(items[2].latitude_deg, abs=3 * dlat)
    assert last.relative_altitude_m == pytest.approx(9.0, abs=1.0)
    # offboard-loss failsafe: the ground station disappears while in offboard
    here = await first(tel.subscribe_position_velocity_ned(), lambda p: True, 5, "position")
    await off.set_position_ned(PositionNedYaw(here.position.north_m, here.position.east_m, -8.0, 0.0))
    await off.start()
    await first(tel.subscribe_flight_mode(), lambda f: f == FlightMode.OFFBOARD, 5, "offboard again")
    await m.__aexit__(None, None, None)
    await asyncio.sleep(2.0 / SPEEDUP + 1.0)  # > COM_OF_LOSS_T (1 s sim)
    m, system = await connect(port)
    tel, act = TelemetryAsync(system), ActionAsync(system)
    await first(tel.subscribe_flight_mode(), lambda f: f == FlightMode.POSCTL, 5, "failsafe to Position")
    # land and auto-disarm
    await act.land()
    await first(tel.subscribe_landed_state(), lambda s: s == LandedState.LANDING, 10, "landing")
    await first(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 40, "on ground")
    await first(tel.subscribe_armed(), lambda a: not a, 10, "auto-disarmed")
    await m.__aexit__(None, None, None)
    return report


def test_mavsdk_flies_three_vehicles() -> None:
    mavsdk.log_subscribe(lambda level, msg, file, line: True)
    with loopback_sim(COUNT, "--speedup", str(SPEEDUP), "--origin-scatter-m", "20") as sim:
        vehicles = sim.ready["vehicles"]
        assert [v["sysid"] for v in vehicles] == [1, 2, 3]

        async def all_vehicles() -> list[dict[str, Any]]:
            return await asyncio.gather(*(fly(i, sim.base + i, vehicles[i]) for i in range(COUNT)))

        reports = asyncio.run(all_vehicles())
    for report in reports:
        currents = [c for c, _ in report["progress"]]
        assert currents == sorted(currents) and currents[-1] == 3
        assert len(set(currents)) >= 3  # progress is reported along the way, not only at the end
        assert report["progress"][-1][1] == 3
    assert sim.stats["counters"]["offboard_loss_failsafe"] == COUNT
    assert sim.stats["counters"].get("handler_errors", 0) == 0


async def fly_ardupilot(tcp: str) -> None:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"tcpout://{tcp}")
        system = await m.first_autopilot(timeout_s=10)
        assert system is not None
        tel, act, off, par = (
            TelemetryAsync(system),
            ActionAsync(system),
            OffboardAsync(system),
            ParamAsync(system),
        )
        await first(tel.subscribe_health(), lambda h: h.is_home_position_ok and h.is_armable, 10, "health ok")
        assert await tel.flight_mode() == FlightMode.STABILIZED  # ArduCopter STABILIZE (0)
        assert await par.get_param_int("RTL_ALT") == 1500  # C-cast integer
        await act.set_takeoff_altitude(4.0)
        await act.arm()
        await act.takeoff()  # MAVSDK: GUIDED, then NAV_TAKEOFF with a relative altitude
        await first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 3.7, 15, "4 m")
        target = (5.0, 3.0, -5.0)
        await off.set_position_ned(PositionNedYaw(*target, 0.0))
        await off.start()  # GUIDED
        await first(tel.subscribe_position_velocity_ned(), lambda p: distance(p, target) < 0.5, 15, "target")
        assert await tel.flight_mode() == FlightMode.OFFBOARD
        await act.land()
        await first(tel.subscribe_armed(), lambda a: not a, 30, "disarmed after landing")


def test_mavsdk_flies_the_ardupilot_flavour_over_tcp() -> None:
    with loopback_sim(1, "--flavour", "ardupilot", "--speedup", str(SPEEDUP), "--tcp-port", "0") as sim:
        asyncio.run(fly_ardupilot(sim.ready["vehicles"][0]["tcp"]))
    assert sim.stats["counters"].get("handler_errors", 0) == 0
