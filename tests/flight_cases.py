"""Helpers of the end-to-end flight tests: fly a mission against the real simulator subprocess, re-read
the tlog with pymavlink, listen to the vehicles' GCS links, write small mission files."""

from __future__ import annotations

import asyncio
import contextlib
import os
import threading
import time
from collections.abc import Callable, Coroutine, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mavformation.frames import geodetic_to_ned
from mavformation.runtime.flight import Progress
from mavformation.runtime.session import FlyRequest, FlyResult, fly_mission
from mavformation.runtime.simproc import SimOptions

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from tests.support import MISSIONS

# Flights the ground starts itself run in lockstep: the vehicles wait for a late ground, so the speed-up
# changes only the wall time (a flight is CPU-bound near 8x on one core; 16x leaves it always so).
SPEEDUP = 16.0
# The modes a vehicle may be left in after a flight that did not land: holding or landing.
SAFE_PX4_MODES = frozenset({"LOITER", "POSCTL", "LAND", "RTL"})


# A flight that neither ticked nor started a step for this long is hung. Load only slows the ticks, so
# this replaces a bound on the whole flight; it exceeds the ground's own per-phase wall bound (180 s),
# which fires first and writes a summary.
STALL_S = 300.0


class _Liveness:
    """When the flight last showed life (a control tick or a step line), and what that was."""

    def __init__(self, stage: Callable[[str], None] | None) -> None:
        self.last_s = time.monotonic()
        self.what = "starting"
        self._stage = stage

    def tick(self, progress: Progress) -> None:
        self.last_s = time.monotonic()
        self.what = f"{progress.phase} at vehicle t = {progress.vehicle_time_s:.1f} s"

    def line(self, text: str) -> None:
        self.last_s = time.monotonic()
        self.what = text
        if self._stage is not None:
            self._stage(text)


async def _unless_stalled(flight: Coroutine[Any, Any, FlyResult], live: _Liveness) -> FlyResult:
    task = asyncio.ensure_future(flight)
    while not (await asyncio.wait({task}, timeout=1.0))[0]:
        if time.monotonic() - live.last_s > STALL_S:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            raise TimeoutError(f"the flight showed no progress for {STALL_S:.0f} s (last: {live.what})")
    return task.result()


def fly(tmp_path: Path, mission: Path, *, speedup: float = SPEEDUP, **request: Any) -> FlyResult:
    """One flight through the public composition root, with real UDP and the real sim process; it runs
    as long as it makes progress (a hang is a TimeoutError after STALL_S without a tick)."""
    sim = request.pop("sim", SimOptions(speedup=speedup))
    flight = {"wait_landed": False, **request.pop("flight", {})}
    live = _Liveness(request.pop("stage", None))  # stage: told each step (phases, fleet events)
    req = FlyRequest(mission_path=mission, sim=sim, out=tmp_path / "run", runs_root=tmp_path,
                     rerun=request.pop("rerun", ("off",)), flight=flight, **request)
    return asyncio.run(_unless_stalled(fly_mission(req, live.tick, stage=live.line), live))


@dataclass(frozen=True, slots=True)
class TlogContents:
    """What pymavlink reads back from a flight's tlog."""

    counts: dict[tuple[int, str], int]  # (source sysid, message type) -> count
    positions: dict[int, np.ndarray]  # sysid -> (K, 3) LOCAL_NED from LOCAL_POSITION_NED (its own frame)
    last_mode: dict[int, str]  # sysid -> mode string of its last HEARTBEAT
    homes: dict[int, tuple[float, ...]]  # sysid -> last HOME_POSITION (lat deg, lon deg, alt m, x, y, z)


def read_tlog(path: Path) -> TlogContents:
    log = mavutil.mavlink_connection(str(path), dialect="common")
    counts: dict[tuple[int, str], int] = {}
    positions: dict[int, list[tuple[float, float, float]]] = {}
    last_mode: dict[int, str] = {}
    homes: dict[int, tuple[float, ...]] = {}
    while (msg := log.recv_match()) is not None:
        kind, sysid = msg.get_type(), msg.get_srcSystem()
        counts[(sysid, kind)] = counts.get((sysid, kind), 0) + 1
        if kind == "LOCAL_POSITION_NED":
            positions.setdefault(sysid, []).append((msg.x, msg.y, msg.z))
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            last_mode[sysid] = mavutil.mode_string_v10(msg)
        elif kind == "HOME_POSITION":
            homes[sysid] = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0,
                            msg.x, msg.y, msg.z)
    return TlogContents(counts, {s: np.array(p) for s, p in positions.items()}, last_mode, homes)


def listen_modes(port: int, sysids: set[int], timeout_s: float = 60.0) -> dict[int, tuple[str, bool]]:
    """A fresh pymavlink GCS listener on `port`: sysid -> (mode string, armed) of each vehicle's first
    HEARTBEAT, read until every one of `sysids` has been heard; `timeout_s` only catches a hang (whoever
    stays silent is missing from the answer)."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
    seen: dict[int, tuple[str, bool]] = {}
    try:
        end = time.monotonic() + timeout_s
        while not set(seen) >= sysids and time.monotonic() < end:
            msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if msg is None or msg.get_srcComponent() != 1:
                continue
            armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            seen[msg.get_srcSystem()] = (mavutil.mode_string_v10(msg), armed)
    finally:
        conn.close()
    return seen


def short_mission(tmp_path: Path) -> Path:
    """A 30 m flight past one pillar with the shipped 7-vehicle formation (the U-trap's settings)."""
    text = (MISSIONS / "u_trap.toml").read_text(encoding="utf-8")
    settings = text[text.index("# §2 and §8.1"):]  # the settings tables (docs/algorithms.md §8.1)
    head = "\n".join([
        "schema_version = 1", 'name = "short_open"', 'description = "a short flight past one pillar"',
        "start = [8.0, 20.0]", "goal = [38.0, 20.0]", "", "[world]", "bounds = [0.0, 50.0, 0.0, 40.0]", "",
        "[[world.obstacles]]", 'kind = "circle"', "center = [24.0, 27.0]", "radius_m = 2.0", "", ""])
    path = tmp_path / "short_open.toml"
    path.write_text(head + settings, encoding="utf-8")
    return path


def flight_positions(contents: TlogContents, anchor: tuple[float, float, float],
                     min_altitude_m: float = 1.0) -> Iterator[np.ndarray]:
    """Per vehicle, the (K, 2) core-frame positions it reported while airborne: each vehicle's own
    LOCAL_NED moved into the mission frame (geodetic `anchor`) by its HOME_POSITION in the tlog."""
    for sysid, ned in contents.positions.items():
        lat, lon, alt, *home_local = contents.homes[sysid]
        origin = geodetic_to_ned(lat, lon, alt, anchor) - np.array(home_local)
        airborne = ned[-ned[:, 2] > min_altitude_m] + origin
        yield np.stack([airborne[:, 1], airborne[:, 0]], axis=1)


class GcsListener:
    """A pymavlink ground station on `port` (the sim's GCS link), in a thread: every autopilot HEARTBEAT
    as (monotonic s, sysid, mode string, armed), until `close`."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.heartbeats: list[tuple[float, int, str, bool]] = []
        self._conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._take(self._conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2))
        # then what the socket already holds: on a loaded box the last HEARTBEATs may not be read yet
        while (msg := self._conn.recv_match(type="HEARTBEAT", blocking=False)) is not None:
            self._take(msg)

    def _take(self, msg: Any) -> None:
        if msg is None or msg.get_srcComponent() != 1:
            return
        armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.heartbeats.append((time.monotonic(), msg.get_srcSystem(), mavutil.mode_string_v10(msg), armed))

    def last(self) -> dict[int, tuple[str, bool]]:
        """sysid -> (mode, armed) of its latest HEARTBEAT."""
        return {sysid: (mode, armed) for _, sysid, mode, armed in self.heartbeats}

    def wait(self, condition: Any, timeout_s: float) -> bool:
        """Until `condition(self)` holds (polled every 0.1 s); False after `timeout_s` (a hang guard)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if condition(self):
                return True
            time.sleep(0.1)
        return bool(condition(self))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self._conn.close()
