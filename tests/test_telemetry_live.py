"""A short real flight against the real simulator, recorded three ways: our ground side's live Rerun
sink and tlog (offboard links), and MAVProxy itself logging the vehicles' GCS link.

Checks: the live recording's vehicle positions are exactly the LOCAL_POSITION_NED frames of the
flight's tlog (read with pymavlink's own reader), every one of them (the sink taps the frames, as the
flight runtime installs it), the replay of that tlog matches the live recording on the shared
entities, and the tlog MAVProxy wrote replays into the same tracks.
"""

from __future__ import annotations

import asyncio
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from mavformation.bridge.fleet import Fleet
from mavformation.cli import main
from mavformation.frames import geodetic_to_ned
from mavformation.state import Setpoint
from mavformation.telemetry.rerun_sink import RerunSink
from mavformation.telemetry.targets import RerunTarget, open_rerun
from mavformation.telemetry.tlog import TlogWriter
from tests.flight_cases import read_tlog
from tests.sim_harness import running_sim
from tests.support import free_udp_block
from tests.telemetry_cases import entity_paths, read_rows

pytestmark = pytest.mark.integration

SYSIDS = (1, 2, 3)
STEP_EAST_M = 3.0
LOSS_UP_1 = 0.2  # vehicle 1 loses this fraction of what it sends (impaired in the sim)


def _lpn_by_time(tlog: Path) -> dict[int, dict[int, tuple[float, float, float, float]]]:
    """sysid -> time_boot_ms -> (north, east, vn, ve), read by pymavlink's mavutil (not our reader)."""
    out: dict[int, dict[int, tuple[float, float, float, float]]] = {}
    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    while (msg := log.recv_match(type="LOCAL_POSITION_NED")) is not None:
        out.setdefault(msg.get_srcSystem(), {})[msg.time_boot_ms] = (msg.x, msg.y, msg.vx, msg.vy)
    return out


async def _fly(base: int, tlog: Path, rrd: Path) -> None:
    """Take off, enter offboard and step every vehicle 3 m east, logging each control tick."""
    rec = open_rerun(RerunTarget("save", str(rrd)), recording_id="live-sim")
    assert rec is not None
    sink = RerunSink(rec)
    sink.on_formation(SYSIDS, SYSIDS[:1], ((1, 2), (2, 3)))
    with TlogWriter(tlog) as writer:
        def tap(timestamp_us: int, direction: str, frame: bytes) -> None:  # the flight's two taps
            writer.tap(timestamp_us, direction, frame)
            sink.tap(timestamp_us, direction, frame)

        fleet = await Fleet.open(f"udpin://127.0.0.1:{{{base}+i}}", list(SYSIDS), tap=tap)
        async with fleet:
            await fleet.wait_healthy(10.0)
            await fleet.takeoff(2.0, timeout_s=30.0)
            start = {s.sysid: s.position_ned_m for s in fleet.snapshot().values()}
            await fleet.enter_offboard(lambda: [Setpoint(s, start[s]) for s in SYSIDS])
            t0 = fleet.vehicle_time_s()
            while (now := fleet.vehicle_time_s()) - t0 < 4.0:  # the runtime's loop: snapshot, log, send
                states = {s.sysid: s for s in fleet.snapshot().values()}
                setpoints = {s: Setpoint(s, start[s] + np.array([0.0, STEP_EAST_M, 0.0])) for s in SYSIDS}
                sink.on_tick(now, states, setpoints, {})
                fleet.send_setpoints(setpoints.values())
                await asyncio.sleep(0.05 / max(fleet.vehicle_clock_rate(), 1.0))
            await fleet.hold()
    sink.close()


def _frame_shifts(tlog: Path) -> dict[int, np.ndarray]:
    """sysid -> (east, north) of its LOCAL_NED zero in the lowest sysid's frame, from the tlog's
    HOME_POSITION read by pymavlink (each simulated vehicle reports from its own spawn point)."""
    homes = read_tlog(tlog).homes
    anchor = homes[min(homes)][:3]
    zeros = {s: geodetic_to_ned(*h[:3], anchor) - np.array(h[3:]) for s, h in homes.items()}
    return {s: (z - zeros[min(zeros)])[1::-1] for s, z in zeros.items()}


def _wait_until_logging(proxy: subprocess.Popen[bytes], tlog: Path, timeout_s: float = 120.0) -> None:
    """Until MAVProxy has written its first frames: on a loaded box its start-up alone can outlast the
    whole flight. The timeout only catches a MAVProxy that never starts."""
    deadline = time.monotonic() + timeout_s
    while not (tlog.exists() and tlog.stat().st_size > 0):
        assert proxy.poll() is None, f"MAVProxy exited with {proxy.returncode} before logging"
        assert time.monotonic() < deadline, f"MAVProxy wrote nothing to {tlog} in {timeout_s:g} s"
        time.sleep(0.1)


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("live")
    exe = shutil.which("mavproxy.py")
    assert exe is not None, "the tests need MAVProxy: pip install --no-deps \"MAVProxy>=1.8\" (README)"
    base, gcs = free_udp_block(len(SYSIDS)), free_udp_block(1)
    with running_sim("--count", str(len(SYSIDS)), "--speedup", "4", "--base-port", str(base),
                     "--bind-port", "0", "--gcs-port", str(gcs), "--tcp-port", "-1",
                     "--impair", f"0:up:{LOSS_UP_1}:0", "--seed", "5"):
        proxy = subprocess.Popen([exe, f"--master=udpin:127.0.0.1:{gcs}",
                                  f"--logfile={tmp / 'mavproxy.tlog'}", "--non-interactive", "--daemon",
                                  "--state-basedir", str(tmp)],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            _wait_until_logging(proxy, tmp / "mavproxy.tlog")
            asyncio.run(_fly(base, tmp / "flight.tlog", tmp / "live.rrd"))
        finally:
            proxy.terminate()
            proxy.wait(timeout=15)
    return tmp


def test_live_positions_are_the_tlogs_local_position_ned(flight: Path) -> None:
    lpn = _lpn_by_time(flight / "flight.tlog")
    for s in SYSIDS:
        t, cells = read_rows(flight / "live.rrd", f"/world/uav/{s}/pos", "Points2D:positions")
        # every received position (the frame tap), from before take-off: more than the 4 s of ticks
        assert sorted(round(k * 1000) for k in t) == sorted(lpn[s])
        assert t.size >= 100 and t.min() < min(lpn[s]) / 1000 + 1e-6
        frames = [lpn[s][round(k * 1000)] for k in t]  # KeyError = a position the tlog never had
        np.testing.assert_allclose([c[0] for c in cells], [(e, n) for n, e, _, _ in frames], atol=1e-4)
        _, vel = read_rows(flight / "live.rrd", f"/world/uav/{s}/vel", "Arrows2D:vectors")
        np.testing.assert_allclose([c[0] for c in vel], [(ve, vn) for _, _, vn, ve in frames], atol=1e-4)
        east = np.array([c[0][0] for c in cells])
        assert east.max() - east.min() > 1.0  # the step east is in the recording


def test_replay_of_the_flight_tlog_matches_the_live_recording(flight: Path, tmp_path: Path) -> None:
    """The sink here records each vehicle in its own frame (no `on_frames`); the replay draws the
    fleet in the lowest sysid's frame: positions differ by the frames' offsets, velocities not."""
    out = tmp_path / "replay.rrd"
    assert main(["replay", str(flight / "flight.tlog"), "--rerun", "save", str(out)]) == 0
    shifts = _frame_shifts(flight / "flight.tlog")
    assert float(np.linalg.norm(shifts[SYSIDS[-1]])) > 1.0  # the frames differ: the mapping is tested
    for s in SYSIDS:
        for part, column in (("pos", "Points2D:positions"), ("vel", "Arrows2D:vectors")):
            t_live, live = read_rows(flight / "live.rrd", f"/world/uav/{s}/{part}", column)
            t_rep, rep = read_rows(out, f"/world/uav/{s}/{part}", column)
            at = {round(t * 1000): row[0] for t, row in zip(t_rep, rep, strict=True)}
            # the live sink logs the position of each tick, the replay every message: live ⊂ replay
            shift = shifts[s] if part == "pos" else np.zeros(2)
            np.testing.assert_allclose([at[round(t * 1000)] for t in t_live], [r[0] + shift for r in live],
                                       atol=1e-3)
    _, texts = read_rows(out, "/events", "TextLog:text")
    flat = {x for row in texts for x in row}
    assert {f"uav{s}: mode offboard" for s in SYSIDS} <= flat and "uav1: armed" in flat
    # link loss: the live meter and the replay's sequence-gap estimate see the impaired vehicle alike
    _, live_loss = read_rows(flight / "live.rrd", "/metrics/link/loss", "Scalars:scalars")
    _, replay_loss = read_rows(out, "/metrics/link/loss", "Scalars:scalars")
    live_mean = np.nanmean(np.array(live_loss), axis=0)
    replay_mean = np.nanmean(np.array(replay_loss), axis=0)
    assert 0.5 * LOSS_UP_1 < live_mean[0] < 1.6 * LOSS_UP_1 and live_mean[1:].max() < 0.02, live_mean
    np.testing.assert_allclose(live_mean, replay_mean, atol=0.05)


def test_a_tlog_recorded_by_mavproxy_replays_into_the_same_tracks(flight: Path, tmp_path: Path) -> None:
    tlog = flight / "mavproxy.tlog"
    out = tmp_path / "mavproxy.rrd"
    assert main(["replay", str(tlog), "--rerun", "save", str(out)]) == 0
    assert {f"/world/uav/{s}/pos" for s in SYSIDS} <= entity_paths(out)
    assert "/world/uav/255/pos" not in entity_paths(out)  # MAVProxy's own traffic is not a vehicle
    by_proxy, ours = _lpn_by_time(tlog), _lpn_by_time(flight / "flight.tlog")
    shifts = _frame_shifts(tlog)  # drawn in the lowest sysid's frame, as from our own tlog
    for s in SYSIDS:
        t, cells = read_rows(out, f"/world/uav/{s}/pos", "Points2D:positions")
        assert t.size == len(by_proxy[s]) > 20
        frames = [by_proxy[s][round(k * 1000)] for k in t]
        moved = [np.array((e, n)) + shifts[s] for n, e, _, _ in frames]
        np.testing.assert_allclose([c[0] for c in cells], moved, atol=1e-3)
        # the GCS link reports the same vehicle state as the offboard link at the same vehicle time
        shared = sorted(set(by_proxy[s]) & set(ours[s]))
        assert len(shared) > 10
        np.testing.assert_allclose([by_proxy[s][k] for k in shared], [ours[s][k] for k in shared], atol=1e-5)
