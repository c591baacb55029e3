"""The bridge against the real simulator process (`python -m mavformation_sim`) on loopback ports.

Each test starts the simulator as a subprocess on OS-chosen / free ports, flies it through the Fleet
API and stops it. The simulator runs at a speed-up so the vehicle clock is exercised too.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest

from mavformation.bridge import CommandFailedError, Direction, Fleet, FleetCommandError, LinkOptions
from mavformation.frames import enu_to_ned, ned_to_enu
from mavformation.state import FlightMode, LandedState, Setpoint
from mavformation.telemetry.tlog import TlogWriter
from tests.bridge_peer import run
from tests.sim_harness import running_sim
from tests.support import free_udp_block

pytestmark = pytest.mark.integration
NO_EXTRA_LINKS = ["--bind-port", "0", "--gcs-port", "0", "--tcp-port", "-1"]


async def _track(fleet: Fleet, targets_ned: np.ndarray, duration_s: float, rate_hz: float = 20.0) -> None:
    """Stream position setpoints at `rate_hz` of vehicle time for `duration_s` vehicle seconds."""
    start = fleet.vehicle_time_s()
    while fleet.vehicle_time_s() - start < duration_s:
        fleet.send_setpoints([Setpoint(s, targets_ned[i]) for i, s in enumerate(fleet.sysids)])
        await asyncio.sleep(1.0 / rate_hz / max(fleet.vehicle_clock_rate(), 1.0))


def test_px4_fleet_discovers_takes_off_enters_offboard_tracks_and_lands(tmp_path: Path) -> None:
    async def main() -> None:
        base = free_udp_block(3)
        frames: list[tuple[int, str, bytes]] = []
        writer = TlogWriter(tmp_path / "flight.tlog")

        def tap(t: int, d: Direction, f: bytes) -> None:
            frames.append((t, d, f))
            writer.tap(t, d, f)

        args = ["--count", "3", "--speedup", "4", "--base-port", str(base), *NO_EXTRA_LINKS]
        with running_sim(*args) as sim:
            assert [v["sysid"] for v in sim.ready["vehicles"]] == [1, 2, 3]
            fleet = await Fleet.open(
                f"udpin://127.0.0.1:{{{base}+i}}", [3, 1, 2],  # formation order differs from port order
                message_rates_hz={32: 50.0}, tap=tap,
            )
            async with fleet:
                await fleet.wait_healthy(10.0)
                assert fleet.sysids == (3, 1, 2)
                assert fleet.link(0).endpoint.port == base + 2  # sysid 3 is vehicle 2 of the sim
                assert all(fleet.link(i).flavour.name == "px4" for i in range(3))  # type: ignore[union-attr]
                for i, sysid in enumerate(fleet.sysids):  # INT32 params travel bytewise
                    assert (await fleet.link(i).get_param("MAV_SYS_ID")).value == sysid
                assert (await fleet.link(0).get_param("COM_OF_LOSS_T")).value == pytest.approx(1.0)

                # the stream-first rule, enforced by the sim: OFFBOARD without setpoints is refused
                with pytest.raises(CommandFailedError, match="MAV_CMD_DO_SET_MODE on sysid 3: "
                                                             "TEMPORARILY_REJECTED") as refused:
                    await fleet.link(0).set_mode(FlightMode.OFFBOARD)
                assert refused.value.temporarily_rejected

                await fleet.takeoff(4.0, timeout_s=30.0)
                snap = fleet.snapshot()
                assert all(s.armed and -s.position_ned_m[2] >= 3.7 for s in snap.values())
                assert all(await asyncio.gather(*(
                    fleet.link(i).wait_for(lambda i=i: fleet.link(i).mode is FlightMode.HOLD, 10.0)
                    for i in range(3))))
                assert all(s.landed_state is LandedState.IN_AIR for s in fleet.snapshot().values())

                start_ned = np.stack([s.position_ned_m for s in fleet.snapshot().values()])
                hold = [Setpoint(s, start_ned[i]) for i, s in enumerate(fleet.sysids)]
                await fleet.enter_offboard(lambda: hold)
                assert all(fleet.link(i).mode is FlightMode.OFFBOARD for i in range(3))

                # 4 m east in the core frame, same altitude
                xy, alt = ned_to_enu(start_ned)
                target_ned = enu_to_ned(xy + np.array([4.0, 0.0]), alt)
                await _track(fleet, target_ned, duration_s=8.0)
                final = np.stack([s.position_ned_m for s in fleet.snapshot().values()])
                assert np.abs(final - target_ned).max() < 0.5, final - target_ned
                assert all(fleet.link(i).mode is FlightMode.OFFBOARD for i in range(3))

                # the fleet clock follows the sped-up sim and agrees with the telemetry stamps
                assert fleet.vehicle_clock_rate() > 1.5
                newest = max(s.time_s for s in fleet.snapshot().values())
                assert abs(fleet.vehicle_time_s() - newest) < 0.5

                await fleet.hold()
                assert all(fleet.link(i).mode is FlightMode.HOLD for i in range(3))
                await fleet.land(wait=True, timeout_s=60.0)
                assert all(s.landed_state is LandedState.ON_GROUND or not s.armed
                           for s in fleet.snapshot().values())
                assert all(fleet.link(i).codec.stats.bad_crc == 0 for i in range(3))

        # every frame went through the tap: the tlog written from it reads back with pymavlink
        writer.close()
        assert writer.records == len(frames)
        from pymavlink import mavutil

        log = mavutil.mavlink_connection(str(writer.path), dialect="ardupilotmega")
        kinds: dict[str, int] = {}
        while (msg := log.recv_match()) is not None:
            kinds[msg.get_type()] = kinds.get(msg.get_type(), 0) + 1
        assert kinds["SET_POSITION_TARGET_LOCAL_NED"] > 100
        assert kinds["LOCAL_POSITION_NED"] > 100 and kinds["COMMAND_ACK"] >= 12
        assert {d for _, d, _ in frames} == {"in", "out"}

    run(main(), timeout_s=90.0)


def test_outage_makes_one_link_stale_and_commands_to_it_fail() -> None:
    async def main() -> None:
        # vehicle 0 (the fleet clock's reference) falls silent from sim time 8 s on
        args = ["--count", "2", "--speedup", "4", "--outage", "0:8:900", *NO_EXTRA_LINKS]
        with running_sim(*args) as sim:
            urls = [f"udpout://{v['offboard']['bind']}" for v in sim.ready["vehicles"]]
            options = LinkOptions(stale_timeout_s=2.5, command_timeout_s=0.3)  # vehicle s; HEARTBEAT is 1 Hz
            async with await Fleet.open(urls, [1, 2], options=options) as fleet:
                await fleet.wait_healthy(10.0)
                assert fleet.unhealthy() == []
                assert await fleet.link(1).wait_for(lambda: not fleet.link(0).link_ok, 15.0)
                snap = fleet.snapshot()
                assert not snap[0].link_ok and snap[1].link_ok
                assert fleet.unhealthy() == [0]

                # the clock carries on with vehicle 1, without going back
                before = fleet.vehicle_time_s()
                await asyncio.sleep(0.5)
                after = fleet.vehicle_time_s()
                assert after > before
                assert abs(after - fleet.snapshot()[1].time_s) < 0.5

                with pytest.raises(FleetCommandError) as info:
                    await fleet.set_mode(FlightMode.LAND)
                assert set(info.value.failures) == {0} and info.value.succeeded == (1,)
                assert "#0 sysid 1: MAV_CMD_DO_SET_MODE on sysid 1: no answer" in str(info.value)
                assert fleet.link(1).mode is FlightMode.LAND

    run(main(), timeout_s=60.0)


def test_ardupilot_flavour_over_tcp_is_detected_and_flies_guided() -> None:
    async def main() -> None:
        args = ["--count", "1", "--flavour", "ardupilot", "--speedup", "4", "--bind-port", "0",
                "--gcs-port", "0", "--tcp-port", "0"]
        with running_sim(*args) as sim:
            tcp = sim.ready["vehicles"][0]["tcp"]
            async with await Fleet.open([f"tcpout://{tcp}"], [1]) as fleet:
                await fleet.wait_healthy(10.0)
                link = fleet.link(0)
                assert link.flavour is not None and link.flavour.name == "ardupilot"
                assert (await link.get_param("SYSID_THISMAV")).value == 1.0  # INT16, C-cast
                assert link.mode is FlightMode.MANUAL  # STABILIZE at boot

                await fleet.takeoff(3.0, timeout_s=30.0)  # GUIDED + arm + NAV_TAKEOFF p7 relative
                assert link.mode is FlightMode.OFFBOARD and link.custom_mode == 4
                start = fleet.snapshot()[0].position_ned_m
                target = (start + np.array([3.0, 0.0, 0.0])).reshape(1, 3)
                await _track(fleet, target, duration_s=6.0)
                assert np.abs(fleet.snapshot()[0].position_ned_m - target[0]).max() < 0.5
                await fleet.land(wait=True, timeout_s=60.0)
                assert link.custom_mode == 9  # LAND

    run(main(), timeout_s=60.0)


def test_lossy_delayed_links_still_fly_thanks_to_retries_and_confirmation() -> None:
    async def main() -> None:
        args = ["--count", "2", "--speedup", "4", "--loss", "0.1", "--delay-ms", "30", "--jitter-ms", "10",
                "--seed", "3", *NO_EXTRA_LINKS]
        with running_sim(*args) as sim:
            urls = [f"udpout://{v['offboard']['bind']}" for v in sim.ready["vehicles"]]
            async with await Fleet.open(urls, [1, 2], message_rates_hz={32: 50.0}) as fleet:
                await fleet.wait_healthy(10.0)
                await fleet.takeoff(3.0, timeout_s=30.0)
                start_ned = np.stack([s.position_ned_m for s in fleet.snapshot().values()])
                hold = [Setpoint(s, start_ned[i]) for i, s in enumerate(fleet.sysids)]
                await fleet.enter_offboard(lambda: hold)
                target_ned = start_ned + np.array([0.0, 3.0, 0.0])
                await _track(fleet, target_ned, duration_s=6.0)
                final = np.stack([s.position_ned_m for s in fleet.snapshot().values()])
                assert np.abs(final - target_ned).max() < 0.5
                await fleet.land(wait=True, timeout_s=60.0)
                assert all(fleet.link(i).codec.stats.bad_crc == 0 for i in range(2))
        counters = sim.stats["counters"]  # the impairment really dropped datagrams both ways
        assert counters["dropped_up"] > 0 and counters["dropped_down"] > 0

    run(main(), timeout_s=60.0)


def test_every_vehicle_on_one_gcs_port_like_px4_sitl_14550() -> None:
    async def main() -> None:
        gcs = free_udp_block(1)
        args = ["--count", "3", "--speedup", "2", "--bind-port", "0", "--gcs-port", str(gcs),
                "--gcs-bind-port", "0", "--tcp-port", "-1", "--base-port", str(free_udp_block(3))]
        with running_sim(*args):
            async with await Fleet.open(f"udpin://127.0.0.1:{gcs}", [2, 3, 1]) as fleet:
                await fleet.wait_healthy(10.0)
                assert fleet.sysids == (2, 3, 1)
                for i, sysid in enumerate(fleet.sysids):
                    assert (await fleet.link(i).get_param("MAV_SYS_ID")).value == sysid
                await fleet.set_mode(FlightMode.POSITION, indices=[1])  # sysid 3 only
                await fleet.link(0).wait_for(lambda: False, 1.0)  # a few more HEARTBEATs of everyone
                assert [fleet.link(i).mode for i in range(3)] == [FlightMode.HOLD, FlightMode.POSITION,
                                                                   FlightMode.HOLD]

    run(main(), timeout_s=40.0)
