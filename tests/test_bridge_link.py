"""Loopback tests of one vehicle link against a scripted pymavlink peer.

The peer is a real MAVLink endpoint on real loopback sockets, driven by the test so that it can
misbehave on demand (drop commands, answer late, refuse, go silent) - behaviour no healthy autopilot
produces when asked. Flights against the real simulator are in test_bridge_sim.py.
"""

from __future__ import annotations

import asyncio
import math
import struct
from typing import Any

import pytest

from mavformation.bridge.codec import Codec, decode_frames
from mavformation.bridge.endpoints import Endpoint, expand_endpoints
from mavformation.bridge.errors import CommandFailedError
from mavformation.bridge.link import VehicleLink
from mavformation.bridge.link_types import LinkOptions
from mavformation.errors import LinkError
from mavformation.state import FlightMode, LandedState, Setpoint
from tests.bridge_peer import FAST, Peer, run


async def _pair(
    peer_kwargs: dict[str, Any] | None = None, options: LinkOptions = FAST, flavour: str = "auto"
) -> tuple[Peer, VehicleLink, asyncio.Task[None]]:
    """A link that udpout-connects to a peer, which then streams heartbeats back."""
    peer = await Peer.start(**(peer_kwargs or {}))
    link = VehicleLink(f"udpout://127.0.0.1:{peer.port}", options=options, flavour=flavour)
    await link.open()
    beat = asyncio.create_task(peer.beat_forever())
    await link.wait_discovered(5.0)
    return peer, link, beat


async def _teardown(peer: Peer, link: VehicleLink, beat: asyncio.Task[None]) -> None:
    beat.cancel()
    await link.close()
    assert peer.transport is not None
    peer.transport.close()


@pytest.mark.integration
def test_udpin_discovers_the_sender_and_answers_it() -> None:
    async def main() -> None:
        link = VehicleLink("udpin://127.0.0.1:0", options=FAST)
        await link.open()
        assert link.local_address is not None
        peer = await Peer.start(sysid=7)
        peer.remote = link.local_address
        peer.heartbeat()
        assert await link.wait_discovered(5.0) == 7
        assert link.flavour is not None and link.flavour.name == "px4"
        assert await link.wait_for(lambda: link.telemetry.local_count > 0, 0.01) is False
        peer.send(peer.codec.mav.local_position_ned_encode(5000, 1.0, 2.0, -3.0, 0.5, 0.0, 0.0))
        peer.send(peer.codec.mav.extended_sys_state_encode(0, 2))
        assert await link.wait_for(lambda: link.state() is not None and link.state().landed_state  # type: ignore[union-attr]
                                   is LandedState.IN_AIR, 5.0)
        state = link.state()
        assert state is not None
        assert state.sysid == 7 and state.time_s == 5.0 and state.mode is FlightMode.HOLD
        assert state.position_ned_m.tolist() == [1.0, 2.0, -3.0] and not state.armed
        # the GCS heartbeat goes back to whoever sent (udpin reply-to-sender)
        await asyncio.sleep(0.3)
        beats = peer.of_type("HEARTBEAT")
        assert beats and beats[0].type == 6 and beats[0].get_srcSystem() == 245
        assert beats[0].get_srcComponent() == 190
        await link.close()
        assert peer.transport is not None
        peer.transport.close()

    run(main())


@pytest.mark.integration
def test_other_components_and_gcs_heartbeats_are_not_vehicles() -> None:
    async def main() -> None:
        link = VehicleLink("udpin://127.0.0.1:0", options=FAST)
        await link.open()
        assert link.local_address is not None
        camera = Codec(3, 100)
        other_gcs = Codec(255, 190)
        peer = await Peer.start(sysid=4)
        peer.remote = link.local_address
        assert peer.transport is not None
        peer.transport.sendto(camera.encode(camera.mav.heartbeat_encode(30, 8, 0, 0, 4)), link.local_address)
        peer.transport.sendto(other_gcs.heartbeat_gcs(), link.local_address)
        peer.transport.sendto(Codec(4, 1).heartbeat_gcs(), link.local_address)  # compid 1 but type GCS
        await asyncio.sleep(0.2)
        assert not link.discovered
        peer.heartbeat()
        assert await link.wait_discovered(5.0) == 4
        await link.close()
        peer.transport.close()

    run(main())


@pytest.mark.integration
def test_command_is_retried_until_acked_with_counting_confirmation() -> None:
    async def main() -> None:
        peer, link, beat = await _pair()
        seen: list[int] = []

        def on_command(p: Peer, msg: Any) -> None:
            seen.append(msg.confirmation)
            if len(seen) == 3:  # drop the first two sends
                p.ack(msg.command, 0)

        peer.handlers["COMMAND_LONG"] = on_command
        ack = await link.command_long(511, [32, 20000, 0, 0, 0, 0, 0])
        assert ack.result == 0 and seen == [0, 1, 2]
        (first, *_rest) = peer.of_type("COMMAND_LONG")
        assert (first.target_system, first.target_component, first.param1, first.param2) == (1, 1, 32, 20000)
        await _teardown(peer, link, beat)

    run(main())


@pytest.mark.integration
def test_unanswered_command_raises_naming_command_vehicle_and_tries() -> None:
    async def main() -> None:
        peer, link, beat = await _pair()
        with pytest.raises(CommandFailedError) as info:
            await link.command_long(400, [1, 0, 0, 0, 0, 0, 0])
        assert info.value.result is None and info.value.sysid == 1 and info.value.command == 400
        sends = len(peer.of_type("COMMAND_LONG"))
        # resent with backoff (0.15 s, then 1.5x longer each time) until the 1 s deadline of FAST
        assert sends == 4
        assert f"MAV_CMD_COMPONENT_ARM_DISARM on sysid 1: no answer (after {sends} sends in 1.0 s)" \
            in str(info.value)
        await _teardown(peer, link, beat)

    run(main())


@pytest.mark.integration
def test_refusal_is_a_command_error_with_the_result() -> None:
    async def main() -> None:
        peer, link, beat = await _pair()
        peer.handlers["COMMAND_LONG"] = lambda p, m: p.ack(m.command, 1)
        expected = "MAV_CMD_DO_SET_MODE on sysid 1: TEMPORARILY_REJECTED"
        with pytest.raises(CommandFailedError, match=expected) as info:
            await link.set_mode(FlightMode.OFFBOARD)
        assert info.value.temporarily_rejected
        assert isinstance(info.value, LinkError)
        await _teardown(peer, link, beat)

    run(main())


@pytest.mark.integration
def test_in_progress_stops_resending_and_waits_for_the_final_ack() -> None:
    async def main() -> None:
        peer, link, beat = await _pair()

        async def slow(p: Peer, msg: Any) -> None:
            p.ack(msg.command, 5)  # IN_PROGRESS
            await asyncio.sleep(0.5)  # longer than the resend period
            p.ack(msg.command, 0)

        peer.handlers["COMMAND_LONG"] = slow
        await link.command_long(22, [math.nan] * 7)
        assert len(peer.of_type("COMMAND_LONG")) == 1
        await _teardown(peer, link, beat)

    run(main())


@pytest.mark.integration
def test_mode_change_needs_heartbeat_confirmation() -> None:
    async def main() -> None:
        peer, link, beat = await _pair()

        def honest(p: Peer, msg: Any) -> None:
            p.ack(msg.command, 0)
            p.custom_mode = (int(msg.param2) << 16) | (int(msg.param3) << 24)

        peer.handlers["COMMAND_LONG"] = honest
        await link.set_mode(FlightMode.LAND)
        assert link.mode is FlightMode.LAND
        sent = peer.of_type("COMMAND_LONG")[-1]
        assert (sent.command, sent.param1, sent.param2, sent.param3) == (176, 1, 4, 6)  # main/sub separate
        peer.handlers["COMMAND_LONG"] = lambda p, m: p.ack(m.command, 0)  # PX4's "ACCEPTED, did nothing"
        with pytest.raises(CommandFailedError, match="HEARTBEAT shows LAND disarmed instead of OFFBOARD"):
            await link.set_mode(FlightMode.OFFBOARD)
        await _teardown(peer, link, beat)

    run(main())


@pytest.mark.integration
def test_arm_is_confirmed_and_takeoff_px4_uses_the_param_then_nan_takeoff() -> None:
    async def main() -> None:
        peer, link, beat = await _pair()

        def on_param_set(p: Peer, msg: Any) -> None:
            p.params[msg.param_id] = (msg.param_value, msg.param_type)
            name = msg.param_id.encode()
            echo = p.codec.mav.param_value_encode(name, msg.param_value, msg.param_type, 1, 0)
            p.send(echo)

        def on_command(p: Peer, msg: Any) -> None:
            if msg.command == 400:
                p.base_mode = 1 | (128 if msg.param1 == 1 else 0)
            if msg.command == 22:
                p.position_ned_m = (1.0, 2.0, -3.5)  # climbing: what confirms a take-off here
            p.ack(msg.command, 0)

        peer.handlers["PARAM_SET"] = on_param_set
        peer.handlers["COMMAND_LONG"] = on_command
        await link.takeoff(6.0)
        assert link.armed
        assert peer.params["MIS_TAKEOFF_ALT"] == (6.0, 9)
        takeoff = [m for m in peer.of_type("COMMAND_LONG") if m.command == 22]
        assert takeoff and all(math.isnan(getattr(takeoff[0], f"param{k}")) for k in range(1, 8))
        await _teardown(peer, link, beat)

    run(main())


@pytest.mark.integration
def test_params_get_and_set_bytewise_and_c_cast() -> None:
    async def main() -> None:
        for autopilot, wire_of_7 in ((12, struct.unpack("<f", struct.pack("<i", 7))[0]), (3, 7.0)):
            peer, link, beat = await _pair({"autopilot": autopilot})
            store = {"COM_OF_LOSS_T": (1.0, 9), "NAV_DLL_ACT": (struct.unpack("<f", struct.pack("<i", 0))[0]
                                                                if autopilot == 12 else 0.0, 6)}

            def answer(p: Peer, msg: Any, store: dict[str, tuple[float, int]] = store) -> None:
                if msg.get_type() == "PARAM_SET":
                    store[msg.param_id] = (msg.param_value, msg.param_type)
                value, kind = store[msg.param_id]
                p.send(p.codec.mav.param_value_encode(msg.param_id.encode(), value, kind, len(store), 0))

            peer.handlers["PARAM_REQUEST_READ"] = answer
            peer.handlers["PARAM_SET"] = answer
            got = await link.get_param("COM_OF_LOSS_T")
            assert (got.value, got.param_type) == (1.0, 9)
            result = await link.set_param("NAV_DLL_ACT", 7)  # type read first
            assert result.value == 7.0 and result.param_type == 6
            assert store["NAV_DLL_ACT"] == (pytest.approx(wire_of_7, abs=0, rel=1e-12), 6)
            if autopilot == 3:  # the failure paths are flavour-independent: check them once
                await _teardown(peer, link, beat)
                continue
            with pytest.raises(CommandFailedError, match="parameter on sysid 1: no answer"):
                await link.get_param("NO_SUCH")
            peer.handlers["PARAM_SET"] = lambda p, m: answer(p, m.__class__(  # the vehicle clamps to 1.0
                m.target_system, m.target_component, m.param_id.encode(), 1.0, 9))
            with pytest.raises(CommandFailedError, match="COM_OF_LOSS_T: the vehicle reports 1 after"):
                await link.set_param("COM_OF_LOSS_T", 5.0)
            await _teardown(peer, link, beat)

    run(main())


@pytest.mark.integration
def test_setpoints_carry_type_mask_and_targets_and_the_tap_sees_both_ways() -> None:
    async def main() -> None:
        peer, link, beat = await _pair()
        frames: list[tuple[int, str, bytes]] = []
        link.add_tap(lambda t, d, f: frames.append((t, d, f)))
        assert link.send_setpoint(Setpoint(1, [1, 2, -5], [0.5, 0, 0], [0, 0, 0]))
        assert link.send_setpoint(Setpoint(1, [1, 2, -5], yaw_rad=0.5))
        with pytest.raises(ValueError, match="sysid 9"):
            link.send_setpoint(Setpoint(9, [0, 0, 0]))
        await asyncio.sleep(0.3)
        first, second = peer.of_type("SET_POSITION_TARGET_LOCAL_NED")[:2]
        assert (first.target_system, first.target_component, first.coordinate_frame) == (1, 1, 1)
        assert first.type_mask == 0x0C00 and second.type_mask == 0x09F8
        assert (first.x, first.y, first.z, first.vx) == (1, 2, -5, 0.5)
        directions = {d for _, d, _ in frames}
        assert directions == {"in", "out"}
        out_types = {decode_frames(f)[0].get_type() for _, d, f in frames if d == "out"}
        assert "SET_POSITION_TARGET_LOCAL_NED" in out_types
        assert all(t > 1_600_000_000_000_000 for t, _, _ in frames)  # wall-clock µs for tlogs
        await _teardown(peer, link, beat)

    run(main())


@pytest.mark.integration
def test_silent_vehicle_goes_stale_and_comes_back() -> None:
    async def main() -> None:
        peer, link, beat = await _pair()
        assert await link.wait_for(lambda: link.healthy, 2.0)
        peer.beating = False
        # seen through silence: wait_for polls, it does not only wake on messages
        assert await link.wait_for(lambda: not link.link_ok, 3.0)
        state = link.state()
        assert state is not None and not state.link_ok and not link.healthy and state.age_s > 0.5
        peer.beating = True
        assert await link.wait_for(lambda: link.link_ok, 2.0)
        await _teardown(peer, link, beat)

    run(main())


@pytest.mark.integration
def test_tcp_link_parses_a_stream() -> None:
    async def main() -> None:
        vehicle = Codec(2, 1)
        got: list[Any] = []

        async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            gcs = Codec()
            beat = vehicle.encode(vehicle.mav.heartbeat_encode(2, 3, 1, 4, 3))  # ArduPilot GUIDED
            writer.write(beat[:5])  # a frame split across TCP segments
            await writer.drain()
            await asyncio.sleep(0.05)
            writer.write(beat[5:])
            await writer.drain()
            while True:
                data = await reader.read(1024)
                if not data:
                    return
                got.extend(gcs.parse(data))

        server = await asyncio.start_server(serve, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        link = VehicleLink(f"tcpout://127.0.0.1:{port}", options=FAST)
        await link.open()
        assert await link.wait_discovered(5.0) == 2
        assert link.flavour is not None and link.flavour.name == "ardupilot"
        assert link.mode is FlightMode.OFFBOARD
        await asyncio.sleep(0.3)
        assert any(m.get_type() == "HEARTBEAT" and m.type == 6 for m in got)
        await link.close()
        server.close()

    run(main())


def test_endpoint_parsing_and_templates() -> None:
    assert [e.port for e in expand_endpoints("udpin://0.0.0.0:{14540+i}", 3)] == [14540, 14541, 14542]
    assert [e.port for e in expand_endpoints("tcpout://127.0.0.1:{5760 + 10*i}", 2)] == [5760, 5770]
    assert expand_endpoints(["udpout://localhost:14580"], 1)[0].host == "localhost"
    assert len(expand_endpoints("udpin://0.0.0.0:14540, udpin://0.0.0.0:14541", 2)) == 2
    with pytest.raises(ValueError, match="2 given for 3"):
        expand_endpoints("udpin://0.0.0.0:1, udpin://0.0.0.0:2", 3)
    with pytest.raises(ValueError, match="may only use i"):
        expand_endpoints("udpin://0.0.0.0:{__import__('os')}", 1)
    with pytest.raises(ValueError, match="appears twice"):
        expand_endpoints("udpin://0.0.0.0:{14540}", 2)
    with pytest.raises(ValueError, match=r"cannot send to 0\.0\.0\.0"):
        Endpoint.parse("udpout://0.0.0.0:14580")
    with pytest.raises(ValueError, match="unknown scheme"):
        Endpoint.parse("tcpin://127.0.0.1:5")


@pytest.mark.integration
def test_no_heartbeat_is_a_link_error_naming_the_endpoint() -> None:
    async def main() -> None:
        link = VehicleLink("udpin://127.0.0.1:0", options=FAST)
        await link.open()
        with pytest.raises(LinkError, match=r"udpin://127.0.0.1:0: no HEARTBEAT"):
            await link.wait_discovered(0.2)
        await link.close()

    run(main())


@pytest.mark.integration
def test_staleness_and_gcs_heartbeat_follow_the_vehicle_clock() -> None:
    async def main() -> None:
        # default options: stale after 3 vehicle seconds; the peer's clock runs 20x real time
        peer = await Peer.start()
        peer.clock_rate = 20.0
        link = VehicleLink(f"udpout://127.0.0.1:{peer.port}")
        await link.open()
        beat = asyncio.create_task(peer.beat_forever(period_s=0.02))
        await link.wait_discovered(5.0)
        assert await link.wait_for(lambda: link.vehicle_clock.rate() > 15.0, 3.0)
        before = len(peer.of_type("HEARTBEAT"))
        await asyncio.sleep(1.0)
        assert len(peer.of_type("HEARTBEAT")) - before >= 4  # ~1 Hz of vehicle time, not of wall time
        peer.beating = False
        # 3 vehicle seconds = 0.15 wall s at 20x (floored at 0.3 s); a wall-clock 3 s timeout would fail
        assert await link.wait_for(lambda: False, 1.0) is False
        assert not link.link_ok
        await _teardown(peer, link, beat)

    run(main())


@pytest.mark.integration
def test_tcp_link_reconnects_after_the_peer_drops_the_connection() -> None:
    async def main() -> None:
        vehicle = Codec(1, 1)
        connections: list[asyncio.StreamWriter] = []

        async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            connections.append(writer)
            first = len(connections) == 1
            writer.write(vehicle.encode(vehicle.mav.heartbeat_encode(2, 3, 1, 5, 3)))
            if first:  # a torn frame, then the connection drops (a SITL restart)
                writer.write(vehicle.encode(vehicle.mav.heartbeat_encode(2, 3, 1, 5, 3))[:7])
                await writer.drain()
                writer.close()
                return
            while not reader.at_eof():
                writer.write(vehicle.encode(vehicle.mav.heartbeat_encode(2, 3, 1, 4, 3)))  # now GUIDED
                await writer.drain()
                await asyncio.sleep(0.05)

        server = await asyncio.start_server(serve, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        link = VehicleLink(f"tcpout://127.0.0.1:{port}", options=FAST)
        await link.open()
        assert await link.wait_discovered(5.0) == 1
        assert await link.wait_for(lambda: link.mode is FlightMode.OFFBOARD, 5.0)
        assert len(connections) == 2 and link.link_ok and link.codec.stats.bad_crc == 0
        await link.close()
        server.close()

    run(main())


@pytest.mark.integration
def test_timesync_round_trip_is_measured_on_the_vehicles_clock_when_there_is_one() -> None:
    async def main() -> None:
        peer, link, beat = await _pair()
        vehicle_s = [10.0]

        async def answer(p: Peer, msg: Any) -> None:
            vehicle_s[0] += 0.25  # the vehicles' clock moves a quarter second while the answer is out
            await asyncio.sleep(0.01)
            p.send(p.codec.mav.timesync_encode(123, msg.ts1))

        peer.handlers["TIMESYNC"] = answer
        wall = await link.timesync_rtt(tries=2, timeout_s=2.0)
        assert wall is not None and 0.005 < wall < 1.0  # no clock source: ground seconds
        link.use_clock(lambda: vehicle_s[0])
        assert await link.timesync_rtt(tries=2, timeout_s=2.0) == pytest.approx(0.25)
        peer.handlers.pop("TIMESYNC")
        assert await link.timesync_rtt(tries=2, timeout_s=0.2) is None  # nobody answers
        await _teardown(peer, link, beat)

    run(main())
