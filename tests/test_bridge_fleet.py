"""Fleet tests on loopback sockets with scripted peers, and the vehicle-clock estimator (pure)."""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavformation.bridge.clock import VehicleClock
from mavformation.bridge.errors import CommandFailedError
from mavformation.bridge.fleet import Fleet, FleetCommandError
from mavformation.errors import LinkError
from mavformation.state import FlightMode, Setpoint
from tests.bridge_peer import FAST, Peer, run
from tests.support import free_udp_block


def _honest(p: Peer, msg: Any) -> None:
    if msg.command == 176:
        p.custom_mode = (int(msg.param2) << 16) | (int(msg.param3) << 24)
    p.ack(msg.command, 0)


async def _peers(sysids: list[int]) -> tuple[list[Peer], list[asyncio.Task[None]]]:
    peers = [await Peer.start(sysid=s) for s in sysids]
    for p in peers:
        p.handlers["COMMAND_LONG"] = _honest
    return peers, [asyncio.create_task(p.beat_forever()) for p in peers]


async def _stop(fleet: Fleet | None, peers: list[Peer], beats: list[asyncio.Task[None]]) -> None:
    for b in beats:
        b.cancel()
    if fleet is not None:
        await fleet.close()
    for p in peers:
        assert p.transport is not None
        p.transport.close()


@pytest.mark.integration
def test_discovery_maps_sysids_to_formation_indices_regardless_of_endpoint_order() -> None:
    async def main() -> None:
        peers, beats = await _peers([3, 1, 2])
        for k, p in enumerate(peers):
            p.position_ned_m = (float(k), 0.0, -1.0)
        urls = [f"udpout://127.0.0.1:{p.port}" for p in peers]
        fleet = await Fleet.open(urls, [1, 2, 3], options=FAST, discovery_timeout_s=5.0,
                                 message_rates_hz={32: 50.0})
        await fleet.wait_healthy(5.0)
        assert fleet.sysids == (1, 2, 3) and fleet.index_of(3) == 2
        snap = fleet.snapshot()
        assert [snap[i].sysid for i in range(3)] == [1, 2, 3]
        assert snap[2].position_ned_m[0] == 0.0  # sysid 3 is the first peer
        assert snap[0].position_ned_m[0] == 1.0
        for p in peers:  # the rate request reached every vehicle
            (req,) = [m for m in p.of_type("COMMAND_LONG") if m.command == 511]
            assert (req.param1, req.param2) == (32, 20000)
        sent = fleet.send_setpoints([Setpoint(s, [s, 0, -5]) for s in (1, 2, 3)])
        assert sent == 3
        await asyncio.sleep(0.2)
        for p in peers:
            (sp,) = p.of_type("SET_POSITION_TARGET_LOCAL_NED")
            assert sp.target_system == p.codec.src_system and sp.x == p.codec.src_system
        with pytest.raises(ValueError, match="sysid 9 is not in this fleet"):
            fleet.send_setpoints([Setpoint(9, [0, 0, 0])])
        # the array fast path: row i to formation index i, position+velocity+acceleration (0x0C00)
        pos = np.array([[10.0, 0.0, -5.0], [20.0, 0.0, -5.0], [30.0, 0.0, -5.0]])
        assert fleet.send_targets(pos, np.ones((3, 3)), np.zeros((3, 3))) == 3
        await asyncio.sleep(0.2)
        for p in peers:
            sp = p.of_type("SET_POSITION_TARGET_LOCAL_NED")[-1]
            assert (sp.x, sp.vx, sp.type_mask) == (10.0 * p.codec.src_system, 1.0, 0x0C00)
        with pytest.raises(ValueError, match="non-finite setpoint"):
            fleet.send_targets(np.full((3, 3), np.nan), np.zeros((3, 3)), np.zeros((3, 3)))
        with pytest.raises(ValueError, match=r"expected 3 arrays of shape \(3, 3\)"):
            fleet.send_targets(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)))
        await _stop(fleet, peers, beats)

    run(main())


@pytest.mark.integration
def test_missing_and_unexpected_vehicles_are_named() -> None:
    async def main() -> None:
        peers, beats = await _peers([1, 5])
        urls = [f"udpout://127.0.0.1:{p.port}" for p in peers] + ["udpin://127.0.0.1:0"]
        with pytest.raises(LinkError) as info:
            await Fleet.open(urls, [1, 2, 3], options=FAST, discovery_timeout_s=0.5)
        text = str(info.value)
        assert "unexpected sysid 5" in text and "udpin://127.0.0.1:0: no HEARTBEAT" in text
        await _stop(None, peers, beats)

    run(main())


@pytest.mark.integration
def test_the_same_discovery_failure_on_many_endpoints_is_said_once() -> None:
    async def main() -> None:
        base = free_udp_block(3)
        urls = [f"udpin://127.0.0.1:{base + i}" for i in range(3)]  # three silent endpoints
        with pytest.raises(LinkError) as info:
            await Fleet.open(urls, [1, 2, 3], options=FAST, discovery_timeout_s=0.3)
        text = str(info.value)
        assert text.count("no HEARTBEAT") == 1, text
        assert text.startswith(f"fleet discovery failed: 3 endpoints ({', '.join(urls)}): no HEARTBEAT"), text

    run(main())


@pytest.mark.integration
def test_batched_mode_change_reports_every_failing_vehicle() -> None:
    async def main() -> None:
        peers, beats = await _peers([1, 2, 3])
        peers[1].handlers["COMMAND_LONG"] = lambda p, m: p.ack(m.command, 1)
        fleet = await Fleet.open([f"udpout://127.0.0.1:{p.port}" for p in peers], [1, 2, 3], options=FAST)
        with pytest.raises(FleetCommandError) as info:
            await fleet.set_mode(FlightMode.LAND)
        err = info.value
        assert set(err.failures) == {1} and err.succeeded == (0, 2)
        assert isinstance(err.failures[1], CommandFailedError)
        assert "set_mode(LAND) failed on 1 of 3 vehicles: #1 sysid 2: MAV_CMD_DO_SET_MODE on sysid 2: " \
               "TEMPORARILY_REJECTED" in str(err)
        snap = fleet.snapshot()
        assert await fleet.link(0).wait_for(lambda: fleet.link(2).mode is FlightMode.LAND, 1.0)
        assert snap[1].mode is FlightMode.HOLD
        await fleet.set_mode(FlightMode.LAND, indices=[0, 2])  # already there: no error
        await _stop(fleet, peers, beats)

    run(main())


@pytest.mark.integration
def test_fleet_clock_follows_a_sped_up_vehicle_and_survives_a_stale_reference() -> None:
    async def main() -> None:
        peers, beats = await _peers([1, 2])
        for p in peers:
            p.clock_rate = 10.0
        fleet = await Fleet.open([f"udpout://127.0.0.1:{p.port}" for p in peers], [1, 2], options=FAST)
        await fleet.wait_healthy(5.0)
        await asyncio.sleep(0.6)
        assert fleet.vehicle_clock_rate() == pytest.approx(10.0, rel=0.25)
        before = fleet.vehicle_time_s()
        await fleet.sleep_vehicle_s(2.0)  # 2 vehicle seconds ≈ 0.2 wall seconds
        after = fleet.vehicle_time_s()
        assert after - before >= 2.0
        peers[0].beating = False  # the reference vehicle goes silent
        await asyncio.sleep(0.8)
        values = [fleet.vehicle_time_s() for _ in range(3)]
        assert values == sorted(values) and values[0] >= after
        peers[1].beating = False  # now every vehicle is silent: the clock stops, sleeping must not hang
        with pytest.raises(LinkError, match="clock stopped"):
            await fleet.sleep_vehicle_s(100.0, stall_timeout_wall_s=0.5)
        await _stop(fleet, peers, beats)

    run(main())


def test_vehicle_clock_fit_is_robust_to_arrival_jitter() -> None:
    rng = np.random.default_rng(7)
    clock = VehicleClock(window_s=2.0)
    with pytest.raises(ValueError, match="no time_boot_ms"):
        clock.estimate(0.0)
    ground = 100.0
    for k in range(200):
        vehicle = 20.0 * k * 0.01  # a sim at speed-up 20, sampled every 10 ms of ground time
        clock.observe(vehicle, ground + k * 0.01 + rng.uniform(0.0, 0.004))
    assert clock.rate() == pytest.approx(20.0, rel=0.02)
    assert clock.estimate(ground + 2.0) == pytest.approx(40.0, abs=0.15)
    newest = 20.0 * 199 * 0.01
    assert clock.estimate(ground + 60.0) == pytest.approx(newest + 3 * 0.2)  # a stalled vehicle: bounded lead
    clock.observe(0.5, ground + 2.0)  # the vehicle rebooted: start over
    assert clock.rate() == 1.0 and clock.estimate(ground + 2.0) == 0.5


@settings(max_examples=40, deadline=None)
@given(rate=st.floats(0.5, 40.0), start_s=st.floats(0.0, 1e5), steps=st.integers(30, 3000),
       seed=st.integers(0, 2**31))
def test_vehicle_clock_running_sums_equal_a_direct_fit_of_the_window(rate: float, start_s: float,
                                                                     steps: int, seed: int) -> None:
    """The O(1) running-sum fit (re-based every few windows) equals a least-squares fit of the window."""
    rng = np.random.default_rng(seed)
    clock = VehicleClock(window_s=2.0)
    ground = start_s + np.cumsum(rng.uniform(0.001, 0.03, steps))
    vehicle = 50.0 + rate * (ground - ground[0]) + rng.uniform(0.0, 0.003, steps)
    for g, v in zip(ground, vehicle, strict=True):
        clock.observe(float(v), float(g))
    kept = ground >= ground[-1] - 2.0
    g_w, v_w = ground[kept], vehicle[kept]
    if g_w[-1] - g_w[0] >= 0.2:
        expected = max(float(np.polyfit(g_w - g_w[0], v_w, 1)[0]), 0.0)
        assert clock.rate() == pytest.approx(expected, rel=1e-6, abs=1e-9)
    else:
        assert clock.rate() == 1.0
    at = float(ground[-1])
    mean_g, mean_v = float(g_w.mean()), float(v_w.mean())
    line = mean_v + clock.rate() * (at - mean_g)
    assert clock.estimate(at) == pytest.approx(max(line, float(v_w[-1])), abs=1e-6)


@pytest.mark.integration
def test_one_udpin_port_shared_by_several_vehicles_is_demultiplexed_by_sysid() -> None:
    async def main() -> None:
        port = free_udp_block(1)
        peers, beats = await _peers([2, 1, 9])  # sysid 9 is not in the fleet and must be ignored
        for p in peers:
            p.remote = ("127.0.0.1", port)
        fleet = await Fleet.open(f"udpin://127.0.0.1:{port}", [1, 2], options=FAST)
        await fleet.wait_healthy(5.0)
        assert fleet.sysids == (1, 2)
        assert fleet.link(0).local_address == fleet.link(1).local_address == ("127.0.0.1", port)
        await fleet.set_mode(FlightMode.LAND, indices=[1])  # only sysid 2 (the first peer) lands
        assert fleet.link(1).mode is FlightMode.LAND and fleet.link(0).mode is FlightMode.HOLD
        fleet.send_setpoints([Setpoint(1, np.array([1.0, 0, 0])), Setpoint(2, np.array([2.0, 0, 0]))])
        await asyncio.sleep(0.2)
        got = {p.codec.src_system: [m.x for m in p.of_type("SET_POSITION_TARGET_LOCAL_NED")] for p in peers}
        assert got == {1: [1.0], 2: [2.0], 9: []}  # each reply went to its own vehicle's address
        assert all(m.command != 176 for m in peers[2].of_type("COMMAND_LONG"))
        await _stop(fleet, peers, beats)

    run(main())


@pytest.mark.integration
def test_ardupilot_links_request_their_streams_at_connect_and_user_rates_win() -> None:
    async def main() -> None:
        peers = [await Peer.start(sysid=1, autopilot=3), await Peer.start(sysid=2, autopilot=12)]
        for p in peers:
            p.handlers["COMMAND_LONG"] = _honest
        beats = [asyncio.create_task(p.beat_forever()) for p in peers]
        urls = [f"udpout://127.0.0.1:{p.port}" for p in peers]
        fleet = await Fleet.open(urls, [1, 2], options=FAST, message_rates_hz={32: 40.0})
        requested = [{int(m.param1): 1e6 / m.param2 for m in p.of_type("COMMAND_LONG") if m.command == 511}
                     for p in peers]
        assert requested[0] == {32: 40.0, 33: 5.0, 245: 2.0}  # ArduPilot: its defaults, LPN from the user
        assert requested[1] == {32: 40.0}  # PX4 streams unasked
        await _stop(fleet, peers, beats)

    run(main())
