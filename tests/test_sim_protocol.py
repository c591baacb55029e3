"""The simulator on the wire: a plain pymavlink client over real loopback UDP (and TCP for ArduPilot).

Covers docs/mavlink.md §2 items that are about the wire rather than the state machine: identity, MAVLink 2,
both PX4 links, connect-time answers, stream rates per link (SET_MESSAGE_INTERVAL), TIMESYNC/PING,
reply-to-sender, the ArduPilot flavour over TCP, impairment (loss, delay), outages, and malformed input.
"""

from __future__ import annotations

import itertools
import math
import socket
import time
from collections.abc import Callable
from typing import Any

import pytest
from mavformation_sim.wire import mavlink

from tests.sim_harness import StartSim, loopback_sim

pytestmark = pytest.mark.integration
M = mavlink
NAN = float("nan")


class Gcs:
    """A pymavlink ground station listening on one UDP port (or connected over TCP)."""

    def __init__(self, port: int | None = None, tcp: tuple[str, int] | None = None) -> None:
        if tcp is not None:
            self.sock = socket.create_connection(tcp, timeout=5)
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(("127.0.0.1", port or 0))
        self.sock.settimeout(0.05)
        self.tcp = tcp is not None
        self.mav = M.MAVLink(None, 245, 190)
        self.mav.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.arrivals: list[tuple[float, Any]] = []
        self.backlog: list[Any] = []  # received but not yet consumed by wait()

    def close(self) -> None:
        self.sock.close()

    def poll(self, duration_s: float) -> list[Any]:
        end = time.monotonic() + duration_s
        got: list[Any] = []
        while time.monotonic() < end:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (TimeoutError, BlockingIOError):
                continue
            if not self.tcp:
                self.peer = addr
            now = time.monotonic()
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() != "BAD_DATA":
                    got.append(msg)
                    self.arrivals.append((now, msg))
        self.backlog += got
        return got

    def until(self, pred: Callable[[Any], bool], timeout_s: float = 5.0, what: str = "message") -> list[Any]:
        """Every message up to and including the first that satisfies `pred` (the sentinel); the wall
        timeout only catches a hang."""
        end = time.monotonic() + timeout_s
        passed: list[Any] = []
        while True:
            for k, msg in enumerate(self.backlog):
                if pred(msg):
                    passed += self.backlog[: k + 1]
                    del self.backlog[: k + 1]
                    return passed
            passed += self.backlog
            self.backlog.clear()
            if time.monotonic() >= end:
                break
            self.poll(0.05)
        raise AssertionError(f"{what} not received within {timeout_s} s")

    def wait(self, pred: Callable[[Any], bool], timeout_s: float = 5.0, what: str = "message") -> Any:
        return self.until(pred, timeout_s, what)[-1]

    def sim_window(self, sim_ms: int, *, skip_ms: int = 0, kinds: tuple[str, ...] = (),
                   clock: str = "LOCAL_POSITION_NED", timeout_s: float = 60.0) -> list[Any]:
        """The messages of the next `sim_ms` of the vehicle's own clock (`clock`.time_boot_ms, after
        skipping `skip_ms` of it) and until each of `kinds` arrived: a window in simulator time, so a
        loaded box changes how long it takes, not what it holds. The wall timeout only catches a hang."""
        first = self.wait(lambda m: m.get_type() == clock, timeout_s, what=clock).time_boot_ms
        got: list[Any] = []
        now = first
        end = time.monotonic() + timeout_s
        while now - first < skip_ms + sim_ms or not {m.get_type() for m in got} >= set(kinds):
            if time.monotonic() > end:  # a hang, not a slow box: the window itself is in sim time
                raise TimeoutError(f"hang: {sim_ms} sim ms of {clock} and {kinds} not seen in {timeout_s} s")
            for msg in self.poll(0.05):
                now = msg.time_boot_ms if msg.get_type() == clock else now
                if now - first >= skip_ms:
                    got.append(msg)
        self.backlog.clear()
        return got

    def send_raw(self, data: bytes, addr: tuple[str, int] | None = None) -> None:
        if self.tcp:
            self.sock.sendall(data)
            return
        if addr is None and self.peer is None:
            self.wait(lambda m: True, what="a first datagram (to learn the vehicle's address)")
        target = addr or self.peer
        self.sock.sendto(data, target)

    def send(self, msg: Any, addr: tuple[str, int] | None = None) -> None:
        self.send_raw(msg.pack(self.mav), addr)
        self.mav.seq = (self.mav.seq + 1) & 0xFF

    def command(self, cmd: int, *params: float, target: int = 1, timeout_s: float = 3.0) -> Any:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.send(M.MAVLink_command_long_message(target, 1, cmd, 0, *p))
        return self.wait(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, timeout_s, f"ACK {cmd}"
        )


def _of(msgs: list[Any], kind: str, sysid: int | None = None) -> list[Any]:
    return [m for m in msgs if m.get_type() == kind and (sysid is None or m.get_srcSystem() == sysid)]


def _rate_hz(msgs: list[Any]) -> float:
    boots = sorted(m.time_boot_ms for m in msgs)
    return (len(boots) - 1) / ((boots[-1] - boots[0]) / 1000.0)


@pytest.fixture(scope="module")
def px4(module_sim: StartSim) -> Any:
    """One PX4 sim (2 vehicles, GCS link on) for the read-only protocol tests of this module."""
    sim = module_sim(2, gcs=True)
    links = [Gcs(sim.base), Gcs(sim.base + 1), Gcs(sim.gcs_port)]
    yield sim, links
    for link in links:
        link.close()


def test_identity_heartbeat_and_both_links(px4: Any) -> None:
    sim, (v0, v1, gcs) = px4
    for link, sysid in ((v0, 1), (v1, 2)):
        hb = link.wait(lambda m: m.get_type() == "HEARTBEAT", what="heartbeat")
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (sysid, 1)
        assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)
        assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & 128
        assert hb.custom_mode == (4 << 16) | (3 << 24)  # AUTO_LOITER
        assert (hb.system_status, hb.mavlink_version) == (M.MAV_STATE_STANDBY, 3)
        assert hb.get_header().mlen >= 0 and hb.get_msgbuf()[0] == 0xFD  # MAVLink 2
    heard: set[int] = set()

    def both_heard(msg: Any) -> bool:
        if msg.get_type() == "HEARTBEAT":
            heard.add(msg.get_srcSystem())
        return heard >= {1, 2}

    gcs.until(both_heard, what="HEARTBEATs of both vehicles on the shared GCS port")
    assert heard == {1, 2}  # the shared GCS port hears everyone, and only them
    vehicles = sim.ready["vehicles"]
    assert [v["sysid"] for v in vehicles] == [1, 2] and vehicles[0]["gcs"]["remote"].endswith(
        str(gcs.sock.getsockname()[1])
    )


def test_streams_and_connect_time_answers(px4: Any) -> None:
    _, (v0, _, _) = px4
    kinds = ("ATTITUDE", "SYS_STATUS", "EXTENDED_SYS_STATE", "BATTERY_STATUS", "GPS_RAW_INT", "SYSTEM_TIME",
             "HOME_POSITION", "MISSION_CURRENT")
    msgs = v0.sim_window(2000, kinds=kinds)
    assert 45.0 < _rate_hz(_of(msgs, "LOCAL_POSITION_NED")) < 55.0
    assert 45.0 < _rate_hz(_of(msgs, "GLOBAL_POSITION_INT")) < 55.0
    sys_status = _of(msgs, "SYS_STATUS")[-1]
    assert sys_status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    assert _of(msgs, "EXTENDED_SYS_STATE")[-1].landed_state == M.MAV_LANDED_STATE_ON_GROUND
    assert _of(msgs, "GPS_RAW_INT")[-1].fix_type == 3
    battery = _of(msgs, "BATTERY_STATUS")[-1]
    assert battery.voltages[4] == 65535 and battery.battery_remaining == 100
    gpi = _of(msgs, "GLOBAL_POSITION_INT")[-1]
    assert (gpi.alt, gpi.relative_alt) == (488000, 0)
    ack = v0.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED and (ack.target_system, ack.target_component) == (245, 190)
    version = v0.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION", what="AUTOPILOT_VERSION")
    assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert v0.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1).result == M.MAV_RESULT_ACCEPTED
    v0.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    home = v0.wait(lambda m: m.get_type() == "HOME_POSITION", what="HOME_POSITION")
    assert home.altitude == 488000
    assert v0.command(M.MAV_CMD_REQUEST_MESSAGE, 9999).result == M.MAV_RESULT_DENIED
    assert v0.command(31337).result == M.MAV_RESULT_UNSUPPORTED


def test_message_interval_is_per_link(px4: Any) -> None:
    _, (v0, _, gcs) = px4
    lpn = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    assert v0.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, 200_000).result == M.MAV_RESULT_ACCEPTED
    v0.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, lpn)
    interval = v0.wait(lambda m: m.get_type() == "MESSAGE_INTERVAL", what="MESSAGE_INTERVAL")
    assert (interval.message_id, interval.interval_us) == (lpn, 200_000)
    # rates in the vehicle's clock, each window starting 300 sim ms after the change (a sample scheduled
    # at the old rate may still be due)
    slow = _of(v0.sim_window(1200, skip_ms=300), "LOCAL_POSITION_NED")
    assert 4.0 < _rate_hz(slow) < 6.0
    gcs.sim_window(200)  # skip what queued up on this socket while nobody read it
    fast = _of(gcs.sim_window(600), "LOCAL_POSITION_NED", sysid=1)
    assert _rate_hz(fast) > 45.0  # the GCS link of the same vehicle is untouched
    assert v0.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, -1).result == M.MAV_RESULT_ACCEPTED
    assert not _of(v0.sim_window(600, skip_ms=300, clock="ATTITUDE"), "LOCAL_POSITION_NED")
    assert v0.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, 0).result == M.MAV_RESULT_ACCEPTED  # default again
    assert _rate_hz(_of(v0.sim_window(500, skip_ms=300), "LOCAL_POSITION_NED")) > 45.0


def test_timesync_ping_and_reply_to_sender(px4: Any) -> None:
    sim, (v0, _, _) = px4
    v0.send(M.MAVLink_timesync_message(0, 123456789))
    reply = v0.wait(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == 123456789, what="our TIMESYNC answered")
    assert reply.tc1 > 0
    v0.send(M.MAVLink_ping_message(42, 7, 0, 0))
    pong = v0.wait(lambda m: m.get_type() == "PING", what="PING")
    assert (pong.time_usec, pong.seq, pong.target_system) == (42, 7, 245)
    # a udpout-style client: talks to the vehicle's bound port first and is answered there
    bind = sim.ready["vehicles"][1]["offboard"]["bind"]
    host, port = bind.split(":")
    client = Gcs()
    try:
        client.send(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), addr=(host, int(port)))
        hb = client.wait(lambda m: m.get_type() == "HEARTBEAT", what="reply-to-sender heartbeat")
        assert hb.get_srcSystem() == 2
    finally:
        client.close()


def test_malformed_input_is_ignored_counted_and_survived() -> None:
    with loopback_sim(1) as sim:
        gcs = Gcs(sim.base)
        try:
            gcs.wait(lambda m: m.get_type() == "HEARTBEAT")
            good = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
            frame = bytearray(good.pack(gcs.mav))
            gcs.send_raw(b"\x00garbage\xffbytes" * 5)
            bad_crc = bytearray(frame)
            bad_crc[-1] ^= 0xFF
            gcs.send_raw(bytes(bad_crc))
            gcs.send_raw(bytes(frame[:9]))  # truncated
            gcs.send(
                M.MAVLink_command_long_message(9, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            )
            gcs.send(
                M.MAVLink_command_long_message(1, 77, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            )
            gcs.send(
                M.MAVLink_set_position_target_local_ned_message(
                    0, 1, 1, 1, 0x09F8, NAN, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0
                )
            )
            gcs.send(
                M.MAVLink_set_position_target_local_ned_message(
                    0, 1, 1, 1, 0x09F8, math.inf, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0
                )
            )
            gcs.send(M.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", NAN, M.MAV_PARAM_TYPE_REAL32))
            gcs.send(
                M.MAVLink_command_long_message(
                    1, 1, M.MAV_CMD_DO_SET_MODE, 0, NAN, NAN, NAN, NAN, NAN, NAN, NAN
                )
            )
            # a sentinel after them: loopback keeps the answers in order, so an ACK to any of the above
            # would come before the sentinel's
            gcs.send(good)
            request = M.MAV_CMD_REQUEST_MESSAGE
            got = gcs.until(lambda m: m.get_type() == "COMMAND_ACK" and m.command == request,
                            what="the sentinel's ACK")
            assert got[-1].result == M.MAV_RESULT_ACCEPTED  # still alive
            arm_acks = [m for m in _of(got, "COMMAND_ACK") if m.command == M.MAV_CMD_COMPONENT_ARM_DISARM]
            assert arm_acks == []  # wrong targets are not ours: no ACK, no arming
            hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT")
            assert not hb.base_mode & 128
        finally:
            gcs.close()
    counters = sim.stats["counters"]
    assert counters["bad_data"] >= 1 and counters["bad_crc"] == 1 and counters["truncated"] == 1
    assert (
        counters["wrong_target"] == 2 and counters["nan_setpoint"] == 2 and counters["bad_param_value"] == 1
    )
    assert counters.get("handler_errors", 0) == 0


def test_loss_and_delay_impairment() -> None:
    with loopback_sim(1, "--loss", "0.5", "--seed", "3") as sim:
        gcs = Gcs(sim.base)
        try:
            lpn = _of(gcs.sim_window(2000), "LOCAL_POSITION_NED")
        finally:
            gcs.close()
    boots = sorted(m.time_boot_ms for m in lpn)
    expected = (boots[-1] - boots[0]) / 20 + 1
    assert 0.35 < len(boots) / expected < 0.65
    assert sim.stats["counters"]["dropped_up"] > 0
    with loopback_sim(1, "--delay-ms", "300", "--jitter-ms", "50") as sim:
        gcs = Gcs(sim.base)
        try:
            gcs.wait(lambda m: m.get_type() == "HEARTBEAT")
            sent = time.monotonic()
            gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 148)
            round_trip = time.monotonic() - sent
        finally:
            gcs.close()
    assert round_trip >= 0.5  # 2 x (300 ms - 50 ms jitter) at speed-up 1: a lower bound, never flaky


def test_scheduled_outage_silences_one_vehicle_on_sim_time() -> None:
    with loopback_sim(2, "--speedup", "4", "--outage", "0:1:2.5") as sim:
        links = [Gcs(sim.base), Gcs(sim.base + 1)]
        try:
            deadline = time.monotonic() + 60.0  # a hang guard: the loop ends on the vehicles' clock
            while time.monotonic() < deadline:
                for link in links:
                    link.poll(0.05)
                last = [
                    max(
                        (m.time_boot_ms for _, m in link.arrivals if m.get_type() == "LOCAL_POSITION_NED"),
                        default=0,
                    )
                    for link in links
                ]
                clocks = [sum(m.get_type() == "SYSTEM_TIME" for _, m in link.arrivals) for link in links]
                if min(last) > 3500 and min(clocks) >= 2:  # link 0 loses the SYSTEM_TIMEs of 1-2.5 s
                    break
            else:
                raise AssertionError(f"the vehicles' clocks reached only {last} ms in 60 s")
        finally:
            for link in links:
                link.close()
    for k, link in enumerate(links):
        boots = sorted(m.time_boot_ms for _, m in link.arrivals if m.get_type() == "LOCAL_POSITION_NED")
        gaps = [(a, b) for a, b in itertools.pairwise(boots) if b - a > 200]
        if k == 0:
            assert len(gaps) == 1 and gaps[0][0] < 1000 and gaps[0][1] >= 2500
        else:
            assert gaps == []
        # SYSTEM_TIME runs on the sim clock: unix time minus boot time stays put while both advance 4x
        times = [m for _, m in link.arrivals if m.get_type() == "SYSTEM_TIME"]
        assert len(times) >= 2 and times[-1].time_boot_ms - times[0].time_boot_ms >= 1000
        offsets = [m.time_unix_usec - 1000 * m.time_boot_ms for m in times]
        assert max(offsets) - min(offsets) <= 2000


def test_ardupilot_flavour_over_tcp_and_udp() -> None:
    with loopback_sim(1, "--flavour", "ardupilot", "--speedup", "4", "--tcp-port", "0") as sim:
        host, port = sim.ready["vehicles"][0]["tcp"].split(":")
        tcp = Gcs(tcp=(host, int(port)))
        udp = Gcs(sim.base)
        try:
            hb = udp.wait(lambda m: m.get_type() == "HEARTBEAT")
            assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 0  # STABILIZE
            tcp.wait(lambda m: m.get_type() == "HEARTBEAT", what="heartbeat over TCP")
            # a byte stream survives garbage and a corrupted frame: the parser resynchronises
            tcp.send_raw(b"\x00garbage\xff" * 4)
            corrupted = bytearray(M.MAVLink_param_request_read_message(1, 1, b"RTL_ALT", -1).pack(tcp.mav))
            corrupted[-2] ^= 0xFF
            tcp.send_raw(bytes(corrupted))
            tcp.send(M.MAVLink_param_request_read_message(1, 1, b"WPNAV_SPEED", -1))
            speed = tcp.wait(lambda m: m.get_type() == "PARAM_VALUE", what="PARAM_VALUE")
            assert speed.param_value == 500.0
            tcp.send(M.MAVLink_param_request_read_message(1, 1, b"RTL_ALT", -1))
            rtl = tcp.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "RTL_ALT")
            assert (rtl.param_value, rtl.param_type) == (
                1500.0,
                M.MAV_PARAM_TYPE_INT32,
            )  # C-cast, not bytewise
            assert tcp.command(M.MAV_CMD_DO_SET_MODE, 1, 4).result == M.MAV_RESULT_ACCEPTED
            assert tcp.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
            assert tcp.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0).result == M.MAV_RESULT_ACCEPTED
            up = udp.wait(
                lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.relative_alt > 2800, 10, "3 m"
            )
            assert up.relative_alt < 3300
            hb = udp.wait(lambda m: m.get_type() == "HEARTBEAT")
            assert hb.custom_mode == 4 and hb.base_mode & 128  # GUIDED, armed
        finally:
            tcp.close()
            udp.close()
    counters = sim.stats["counters"]
    assert counters["bad_crc"] == 1 and counters["bad_data"] >= 1
    assert counters.get("handler_errors", 0) == 0


def test_impairment_is_per_vehicle_and_per_direction() -> None:
    with loopback_sim(2, "--impair", "0:down:1.0:0", "--impair", "1:up:1.0:0") as sim:
        v0, v1 = Gcs(sim.base), Gcs(sim.base + 1)
        try:
            v0.wait(lambda m: m.get_type() == "HEARTBEAT")  # vehicle 0 still talks ...
            v0.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0))
            assert not _of(v0.sim_window(1000), "COMMAND_ACK")  # ... but hears nothing in a sim second
            # vehicle 1 (same simulator clock) is mute: nothing queued on its socket during that second
            assert v1.poll(0.2) == []
        finally:
            v0.close()
            v1.close()
    assert sim.stats["counters"]["dropped_down"] >= 1 and sim.stats["counters"]["dropped_up"] > 20


def test_each_vehicle_reports_from_its_own_origin_and_takes_setpoints_in_it() -> None:
    with loopback_sim(3, "--origin-scatter-m", "50", "--seed", "3", "--param", "2:MPC_XY_VEL_MAX=1.5") as sim:
        links = [Gcs(sim.base + i) for i in range(3)]
        try:
            origin0 = sim.ready["origin"]
            r_lat = math.radians(origin0["lat_deg"])
            for i, link in enumerate(links):
                vehicle = sim.ready["vehicles"][i]
                spawn, local_origin = vehicle["spawn_ned_m"], vehicle["local_origin_ned_m"]
                assert math.dist(spawn[:2], local_origin[:2]) <= 25.0 + 1e-9  # scattered over 50 m
                lpn = link.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED", what="LOCAL_POSITION_NED")
                # the vehicle's own frame: its spawn point seen from its origin
                assert lpn.x == pytest.approx(spawn[0] - local_origin[0], abs=1e-3)
                assert lpn.y == pytest.approx(spawn[1] - local_origin[1], abs=1e-3)
                link.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, target=1 + i)
                gpo = link.wait(lambda m: m.get_type() == "GPS_GLOBAL_ORIGIN", what="GPS_GLOBAL_ORIGIN")
                north = math.radians(gpo.latitude / 1e7 - origin0["lat_deg"]) * 6_371_000.0
                east = math.radians(gpo.longitude / 1e7 - origin0["lon_deg"]) * 6_371_000.0 * math.cos(r_lat)
                assert (north, east) == pytest.approx(local_origin[:2], abs=0.02)
                home = link.wait(lambda m: m.get_type() == "HOME_POSITION", what="HOME_POSITION")
                assert (home.x, home.y) == pytest.approx((lpn.x, lpn.y), abs=1e-3)  # home where it stands
            links[2].send(M.MAVLink_param_request_read_message(3, 1, b"MPC_XY_VEL_MAX", -1))
            value = links[2].wait(lambda m: m.get_type() == "PARAM_VALUE", what="PARAM_VALUE")
            assert value.param_value == pytest.approx(1.5)
        finally:
            for link in links:
                link.close()
