"""The flight's safety machinery without a simulator: `fly` option errors, the lockstep channel's ground
end, the abort switch and real signals, failsafe timing and commands at 30 % loss + 50 ms against
scripted peers, the make-safe fallbacks (HOLD refused -> LAND, LAND refused -> HOLD, unreachable), and
the session's closing that never loses the summary."""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import signal
import struct
from pathlib import Path
from typing import Any

import pytest

from mavformation.bridge import Codec, Fleet, LinkOptions
from mavformation.bridge.px4 import custom_mode_of
from mavformation.cli import main
from mavformation.commands.fly import parse_outage
from mavformation.errors import CommandError
from mavformation.mission import load_mission
from mavformation.runtime.abort import AbortSwitch, signal_handlers
from mavformation.runtime.failsafe import FAILSAFE_MARGIN_S, configure_failsafes
from mavformation.runtime.lockstep import Lockstep, LockstepClosedError
from mavformation.runtime.pacing import FreePacing
from mavformation.runtime.safe import MakeSafe, SafeSettings
from mavformation.runtime.session import Overrides, _close_all
from mavformation.runtime.simproc import Outage
from mavformation.state import FlightMode
from mavformation.telemetry.overhead import TimedSink
from mavformation.telemetry.sink import TelemetrySink
from mavformation.telemetry.tlog import TlogWriter
from tests.bridge_peer import FAST, Peer, run
from tests.support import MISSIONS

on_loopback = pytest.mark.integration  # the tests with scripted peers on loopback sockets
ARMED = 1 | 128
PX4_INT = 6  # MAV_PARAM_TYPE_INT32, bytewise on PX4


# ---------------------------------------------------------------------------------------- options
@pytest.mark.parametrize(("args", "message"), [
    (["--rate-hz", "2"], "control.rate_hz: must be > 2 Hz, the offboard setpoint minimum (got 2.0)"),
    (["--rate-hz", "0.5"], "control.rate_hz: must be > 2 Hz"),
    (["--speedup", "0"], "speedup must be > 0 (got 0.0)"),
    (["--loss", "1.5"], "loss must lie in [0, 1) (got 1.5)"),
    (["--offboard-loss-timeout", "0"], "FlightOptions.offboard_loss_timeout_s: must be > 0"),
    (["--silence-timeout", "-1"], "FlightOptions.silence_abort_wall_s: must be > 0 (got -1.0)"),
])
def test_fly_option_errors_are_one_line_exit_2_and_leave_no_run_directory(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str) -> None:
    out = tmp_path / "run"
    code = main(["fly", str(MISSIONS / "u_trap.toml"), "--out", str(out), "--rerun", "off", *args])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("mavformation fly: error: ") and message in err, err
    assert "\n" not in err and "Traceback" not in err
    assert not out.exists()


def test_parse_outage_reads_index_and_window_and_names_bad_values() -> None:
    outage = parse_outage("3:20:26.5")
    assert outage == Outage(3, 20.0, 26.5) and outage.arg() == "3:20:26.5"
    for bad, why in (("3:20", "expected I:T1:T2"), ("a:1:2", "expected I:T1:T2"),
                     ("-1:1:2", "needs I >= 0"), ("1:5:4", "0 <= T1 < T2"), ("1:-1:4", "0 <= T1 < T2")):
        with pytest.raises(argparse.ArgumentTypeError, match=why):
            parse_outage(bad)


def test_a_bad_outage_on_the_command_line_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["fly", str(MISSIONS / "u_trap.toml"), "--outage", "3:20"])
    assert info.value.code == 2 and "expected I:T1:T2, got '3:20'" in capsys.readouterr().err


def test_overrides_replace_only_what_they_name() -> None:
    mission = load_mission(MISSIONS / "u_trap.toml")
    same = Overrides().apply(mission)
    assert same.planner == mission.planner and same.control == mission.control
    assert same.formation is mission.formation and same.world is mission.world
    changed = Overrides(planner="bi-rrt", seed=7, shape_mode="paper", follower_law="consensus",
                        rate_hz=25.0).apply(mission)
    assert (changed.planner.algorithm, changed.planner.seed) == ("bi-rrt", 7)
    assert changed.formation.shape_mode == "paper" and changed.control.follower_law == "consensus"
    assert changed.control.rate_hz == 25.0 and changed.world is mission.world
    with pytest.raises(ValueError, match=r"control\.rate_hz"):
        Overrides(rate_hz=2.0).apply(mission)


# ---------------------------------------------------------------------------------------- lockstep
def test_lockstep_paces_by_grants_automatically_or_from_ticks() -> None:
    async def main_() -> None:
        sent: list[float] = []
        lockstep = Lockstep(sent.append, 0.05)
        assert lockstep.time_s() is None
        lockstep.on_stop(0.0)  # the sim waits at 0: auto pacing grants one period at once
        assert sent == [0.05] and lockstep.time_s() == 0.0
        lockstep.on_stop(0.05)
        assert sent == [0.05, 0.1]
        with lockstep.manual():
            lockstep.on_stop(0.1)  # a tick loop owns the grants now: nothing automatic
            assert sent == [0.05, 0.1]
            lockstep.grant(0.15)
            lockstep.grant(0.12)  # grants never move back
            waiter = asyncio.ensure_future(lockstep.wait_reached(0.15, 5.0))
            await asyncio.sleep(0)
            assert not waiter.done()
            lockstep.on_stop(0.15)
            assert await waiter
            assert not await lockstep.wait_reached(0.2, 0.05)  # nobody granted it: a bounded wait
        assert sent == [0.05, 0.1, 0.15, 0.2]  # leaving manual: the waiting sim gets its next period
        waiter = asyncio.ensure_future(lockstep.wait_reached(1.0, 5.0))
        await asyncio.sleep(0)
        lockstep.close()  # the simulator exited
        with pytest.raises(LockstepClosedError):
            await waiter
        lockstep.grant(9.0)
        assert sent[-1] == 0.2 and lockstep.stats().grants == 4

    run(main_())


def test_a_grant_that_cannot_be_written_closes_the_lockstep() -> None:
    def broken(_t: float) -> None:
        raise BrokenPipeError("the simulator's stdin is closed")

    lockstep = Lockstep(broken, 0.05)
    lockstep.on_stop(0.0)
    assert lockstep.closed


# ---------------------------------------------------------------------------------------- signals
def test_the_first_trigger_cancels_the_flight_and_later_ones_are_only_noted() -> None:
    async def main_() -> None:
        switch = AbortSwitch()

        async def flight() -> str:
            switch.bind()
            try:
                await asyncio.sleep(30.0)
            except asyncio.CancelledError:
                return switch.reason_for_cancel()
            return "not cancelled"

        task = asyncio.ensure_future(flight())
        await asyncio.sleep(0)
        with signal_handlers(switch):
            os.kill(os.getpid(), signal.SIGTERM)  # a real signal, routed into the switch
            assert await task == "interrupted (SIGTERM)"
            os.kill(os.getpid(), signal.SIGHUP)
            for _ in range(100):  # loop turns, not seconds: the handler runs within the next few
                if switch.noted:
                    break
                await asyncio.sleep(0)
        assert switch.noted == ["interrupted (SIGHUP)"]
        switch.disarm()
        assert not switch.trigger("late") and switch.reason == "interrupted (SIGTERM)"
        assert AbortSwitch().reason_for_cancel() == "interrupted (Ctrl-C)"

    run(main_())


# ---------------------------------------------------------------------------------------- peers
def _int_wire(value: int) -> float:
    return float(struct.unpack("<f", struct.pack("<i", value))[0])


def _autopilot(p: Peer, msg: Any) -> None:
    """A compliant vehicle: mode changes, arming, take-off (climbs), land; ACK for each."""
    if msg.command == 176:
        p.custom_mode = (int(msg.param2) << 16) | (int(msg.param3) << 24) if p.autopilot == 12 \
            else int(msg.param2)
    elif msg.command == 400:
        p.base_mode = ARMED if msg.param1 == 1 else 1
    elif msg.command == 22:
        x, y, _ = p.position_ned_m
        p.position_ned_m = (x, y, -5.0)
    elif msg.command == 21:
        p.custom_mode = custom_mode_of(FlightMode.LAND)
    p.ack(msg.command, 0)


def _params(store: dict[str, tuple[float, int]]) -> Any:
    def answer(p: Peer, msg: Any) -> None:
        if msg.get_type() == "PARAM_SET":
            store[msg.param_id] = (msg.param_value, msg.param_type)
        if msg.param_id in store:
            value, kind = store[msg.param_id]
            p.send(p.codec.mav.param_value_encode(msg.param_id.encode(), value, kind, len(store), 0))
    return answer


async def _fleet(peers: list[Peer], options: LinkOptions = FAST) -> tuple[Fleet, list[asyncio.Task[None]]]:
    beats = [asyncio.create_task(p.beat_forever()) for p in peers]
    fleet = await Fleet.open([f"udpout://127.0.0.1:{p.port}" for p in peers],
                             [p.codec.src_system for p in peers], options=options, discovery_timeout_s=5.0)
    await fleet.wait_healthy(5.0)
    return fleet, beats


async def _close(fleet: Fleet, peers: list[Peer], beats: list[asyncio.Task[None]]) -> None:
    for b in beats:
        b.cancel()
    await fleet.close()
    for p in peers:
        assert p.transport is not None
        p.transport.close()


@on_loopback
@pytest.mark.parametrize(("px4", "expect"), [
    ({"COM_OF_LOSS_T": (1.0, 9), "NAV_DLL_ACT": (_int_wire(0), PX4_INT)}, (0.25, 0.5, "COM_OF_LOSS_T 1 s")),
    ({"COM_OF_LOSS_T": (9.0, 9), "NAV_DLL_ACT": (_int_wire(2), PX4_INT), "COM_DL_LOSS_T": (3.0, 9)},
     (1.0, 2.5, "COM_DL_LOSS_T 3 s")),
    ({"COM_OF_LOSS_T": (30.0, 9), "NAV_DLL_ACT": (_int_wire(0), PX4_INT)}, (1.0, 5.0, "COM_OF_LOSS_T 30 s")),
])
def test_the_stale_window_closes_before_the_vehicles_own_failsafe(
        px4: dict[str, tuple[float, int]], expect: tuple[float, float, str]) -> None:
    async def main_() -> None:
        peers = [await Peer.start(sysid=s) for s in (1, 2)]
        for p in peers:
            p.handlers["PARAM_REQUEST_READ"] = p.handlers["PARAM_SET"] = _params(dict(px4))
        fleet, beats = await _fleet(peers)
        timing = await configure_failsafes(fleet, stale_after_s=1.0, stale_abort_s=5.0,
                                           offboard_loss_timeout_s=None)
        hold, abort, limit = expect
        assert (timing.hold_after_s, timing.abort_after_s) == (hold, abort)
        assert timing.limited_by.startswith(limit) and timing.abort_after_s <= timing.vehicle_timeout_s - \
            FAILSAFE_MARGIN_S
        await _close(fleet, peers, beats)

    run(main_())


@on_loopback
def test_fly_sets_com_of_loss_t_above_the_window_and_ardupilot_gcs_failsafe_limits_it() -> None:
    async def main_() -> None:
        px4 = await Peer.start(sysid=1)
        store = {"COM_OF_LOSS_T": (1.0, 9), "NAV_DLL_ACT": (_int_wire(0), PX4_INT)}
        px4.handlers["PARAM_REQUEST_READ"] = px4.handlers["PARAM_SET"] = _params(store)
        apm = await Peer.start(sysid=2, autopilot=3)
        apm.handlers["PARAM_REQUEST_READ"] = _params({"FS_GCS_ENABLE": (1.0, 2), "FS_GCS_TIMEOUT": (4.0, 9)})
        fleet, beats = await _fleet([px4, apm])
        timing = await configure_failsafes(fleet, stale_after_s=1.0, stale_abort_s=5.0,
                                           offboard_loss_timeout_s=5.5)
        assert store["COM_OF_LOSS_T"] == (5.5, 9)  # set on the PX4 vehicle ...
        assert timing.abort_after_s == 3.5 and timing.limited_by == "FS_GCS_TIMEOUT 4 s on sysid 2"
        await _close(fleet, [px4, apm], beats)

    run(main_())


@on_loopback
def test_a_failsafe_that_cannot_be_set_or_leaves_no_window_stops_the_flight() -> None:
    async def main_() -> None:
        stubborn = await Peer.start(sysid=1)  # keeps its COM_OF_LOSS_T whatever PARAM_SET says
        keep = _params({"COM_OF_LOSS_T": (1.0, 9), "NAV_DLL_ACT": (_int_wire(0), PX4_INT)})
        stubborn.handlers["PARAM_REQUEST_READ"] = keep
        stubborn.handlers["PARAM_SET"] = lambda p, m: keep(p, m.__class__(
            m.target_system, m.target_component, m.param_id.encode(), 1.0, 9))
        short = await Peer.start(sysid=2)
        short.handlers["PARAM_REQUEST_READ"] = _params({"COM_OF_LOSS_T": (0.6, 9),
                                                        "NAV_DLL_ACT": (_int_wire(0), PX4_INT)})
        fleet, beats = await _fleet([stubborn, short])
        refused = r"sysid 1: failsafe parameters: .*PARAM_SET COM_OF_LOSS_T: the vehicle reports 1 after"
        with pytest.raises(CommandError, match=refused):
            await configure_failsafes(fleet, stale_after_s=1.0, stale_abort_s=5.0,
                                      offboard_loss_timeout_s=5.5)
        stubborn.handlers["PARAM_REQUEST_READ"] = short.handlers["PARAM_REQUEST_READ"]
        with pytest.raises(CommandError, match=r"COM_OF_LOSS_T 0\.6 s on sysid [12] leaves no stale window"):
            await configure_failsafes(fleet, stale_after_s=1.0, stale_abort_s=5.0,
                                      offboard_loss_timeout_s=None)
        await _close(fleet, [stubborn, short], beats)

    run(main_())


@on_loopback
def test_every_command_survives_30_percent_loss_and_50_ms_each_way() -> None:
    async def main_() -> None:
        peer = await Peer.start(sysid=1, loss=0.3, delay_s=0.05, seed=3)
        peer.handlers["COMMAND_LONG"] = _autopilot
        store: dict[str, tuple[float, int]] = {"MIS_TAKEOFF_ALT": (2.5, 9)}
        peer.handlers["PARAM_SET"] = peer.handlers["PARAM_REQUEST_READ"] = _params(store)
        lossy = LinkOptions(command_timeout_s=0.15, command_deadline_s=6.0, refusal_grace_s=0.3,
                            stale_timeout_s=1.0, heartbeat_period_s=0.1)
        fleet, beats = await _fleet([peer], lossy)
        link = fleet.link(0)
        await link.takeoff(6.0)  # PARAM_SET MIS_TAKEOFF_ALT, arm, NAV_TAKEOFF, each confirmed by state
        assert store["MIS_TAKEOFF_ALT"] == (6.0, 9) and link.armed
        await link.set_mode(FlightMode.OFFBOARD)
        await link.hold()
        await link.land()
        assert link.mode is FlightMode.LAND
        assert (await link.set_param("MIS_TAKEOFF_ALT", 7.0)).value == 7.0
        assert peer.dropped > 10  # the link really lost datagrams on the way
        await _close(fleet, [peer], beats)

    run(main_(), timeout_s=60.0)


@on_loopback
def test_a_lost_ack_or_a_refused_retry_after_the_change_is_still_success() -> None:
    async def main_() -> None:
        peer = await Peer.start(sysid=1)
        fleet, beats = await _fleet([peer])
        link = fleet.link(0)

        def silent_change(p: Peer, msg: Any) -> None:  # the mode changes, the ACK is lost
            p.custom_mode = custom_mode_of(FlightMode.LAND)

        peer.handlers["COMMAND_LONG"] = silent_change
        await link.set_mode(FlightMode.LAND)
        sends: list[int] = []

        def change_then_refuse(p: Peer, msg: Any) -> None:
            # the first send works but neither its ACK nor a HEARTBEAT gets back; the retry finds the
            # work done and is refused ("nothing to do"); then the HEARTBEATs come through again
            sends.append(msg.confirmation)
            if len(sends) == 1:
                p.beating = False
                p.custom_mode = custom_mode_of(FlightMode.HOLD)
            else:
                p.ack(msg.command, 1)
                p.beating = True

        peer.handlers["COMMAND_LONG"] = change_then_refuse
        await link.set_mode(FlightMode.HOLD)
        assert sends == [0, 1] and link.mode is FlightMode.HOLD
        await _close(fleet, [peer], beats)

    run(main_())


# ---------------------------------------------------------------------------------------- make safe
SAFE = SafeSettings(altitude_m=10.0, deadline_wall_s=1.0, unreachable_after_wall_s=0.5, wait_landed=False,
                    land_timeout_s=10.0, land_timeout_wall_s=5.0)


async def _airborne(n: int) -> tuple[list[Peer], Fleet, list[asyncio.Task[None]]]:
    peers = [await Peer.start(sysid=s) for s in range(1, n + 1)]
    for p in peers:
        p.handlers["COMMAND_LONG"] = _autopilot
        p.base_mode, p.custom_mode = ARMED, custom_mode_of(FlightMode.OFFBOARD)
    fleet, beats = await _fleet(peers)
    return peers, fleet, beats


def _refuse(command: int) -> Any:
    def handler(p: Peer, msg: Any) -> None:
        if msg.command == command:
            p.ack(command, 1)
        else:
            _autopilot(p, msg)
    return handler


@on_loopback
def test_hold_refused_is_told_to_land_and_the_hold_setpoints_keep_streaming() -> None:
    async def main_() -> None:
        peers, fleet, beats = await _airborne(3)
        peers[1].handlers["COMMAND_LONG"] = _refuse(176)
        state = await MakeSafe(fleet, FreePacing(fleet, 0.05), SAFE).hold()
        assert state == "sysids 1,3 HOLD; sysid 2 LAND"
        assert [fleet.link(i).mode for i in range(3)] == [FlightMode.HOLD, FlightMode.LAND, FlightMode.HOLD]
        for p in peers:  # streamed while the commands were out: the vehicles never lost offboard signal
            setpoints = p.of_type("SET_POSITION_TARGET_LOCAL_NED")
            assert setpoints and all(math.isclose(sp.z, -10.0) for sp in setpoints)
        await _close(fleet, peers, beats)

    run(main_())


@on_loopback
def test_land_refused_is_held_instead() -> None:
    async def main_() -> None:
        peers, fleet, beats = await _airborne(3)
        peers[2].handlers["COMMAND_LONG"] = _refuse(21)
        assert await MakeSafe(fleet, None, SAFE).land() == "sysids 1,2 LAND; sysid 3 HOLD"
        await _close(fleet, peers, beats)

    run(main_())


@on_loopback
def test_a_vehicle_that_cannot_be_heard_is_given_up_as_unreachable() -> None:
    async def main_() -> None:
        peers, fleet, beats = await _airborne(3)
        peers[2].beating = False
        peers[2].handlers["COMMAND_LONG"] = lambda p, m: None
        await asyncio.sleep(0.6)
        state = await MakeSafe(fleet, FreePacing(fleet, 0.05), SAFE).hold()
        assert state == ("sysids 1,2 HOLD; sysid 3 unreachable (left to its own failsafe: OFFBOARD when "
                         "last heard)")
        await _close(fleet, peers, beats)

    run(main_())


# ---------------------------------------------------------------------------------------- closing
class _BrokenRecording(TelemetrySink):
    """A sink whose close fails, as a Rerun compaction error would."""

    def close(self) -> None:
        raise OSError("compaction failed: disk full")


def test_a_failing_recording_close_is_reported_and_the_rest_is_still_closed(tmp_path: Path) -> None:
    tlog = TlogWriter(tmp_path / "flight.tlog")
    tlog.tap(1, "in", Codec(255, 190).heartbeat_gcs())
    problems = asyncio.run(_close_all(None, tlog, TimedSink(_BrokenRecording())))
    assert problems == ["closing the recording: OSError: compaction failed: disk full"]
    assert (tmp_path / "flight.tlog").stat().st_size > 0  # flushed and closed before the sink failed
