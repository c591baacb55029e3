"""Shared inputs of the telemetry tests: a third-party (pymavlink-logged) tlog, a scripted flight fed
to a sink, and readers of what a Rerun recording holds."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from mavformation.geometry import Circle, Polygon
from mavformation.planning.problem import PlanResult, PlanStatus, TreeTrace
from mavformation.state import FlightMode, LandedState, Setpoint, VehicleState
from mavformation.tape import PathTape
from mavformation.telemetry.sink import TelemetrySink
from mavformation.world import Bounds, World
from tests.support import free_tcp_port

PX4_OFFBOARD = 6 << 16  # PX4 custom_mode: main mode in bits 16..23
PX4_POSCTL = 3 << 16
NOMINAL = np.array([[4, 0], [2, 2], [2, -2], [0, 2], [0, -2], [-2, 2], [-2, -2]], dtype=float)
EDGES = ((0, 1), (0, 2), (0, 3), (0, 4), (1, 3), (2, 4), (2, 5), (3, 4), (3, 5), (1, 6), (4, 6), (5, 6))


def affine_positions(k: int) -> np.ndarray:
    """(7, 2) core-frame positions at step k: the nominal shape squeezed laterally and rotated."""
    theta, s_perp = 0.02 * k, 1.0 - 0.01 * k
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    body = (NOMINAL - np.array([1.0, 0.0])) * np.array([1.0, s_perp])
    return np.array([10.0 + 0.5 * k, 50.0]) + body @ rot.T


def write_third_party_tlog(path: Path, steps: int = 40, sysids: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7)
                           ) -> dict[int, list[tuple[int, float, float, float]]]:
    """Vehicles talk over TCP to a pymavlink GCS that logs with `setup_logfile` (MAVProxy's format).

    Returns what was sent: sysid -> [(time_boot_ms, north, east, down)].
    """
    port = free_tcp_port()
    gcs = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}", dialect="common")
    gcs.setup_logfile(str(path))
    peer = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=1, source_component=1,
                                      dialect="common")
    sent: dict[int, list[tuple[int, float, float, float]]] = {s: [] for s in sysids}
    expected = got = 0
    for k in range(steps):
        xy = affine_positions(k)
        for i, s in enumerate(sysids):
            peer.mav.srcSystem = s
            if k % 10 == 0:
                mode = PX4_POSCTL if k == 0 else PX4_OFFBOARD
                peer.mav.heartbeat_send(2, 12, 1 | (128 if k else 0), mode, 4)  # quadrotor, PX4
                expected += 1
            north, east, down = float(xy[i, 1]), float(xy[i, 0]), -10.0
            peer.mav.local_position_ned_send(50 * k, north, east, down, 0.5, 0.0, 0.0)
            sent[s].append((50 * k, north, east, down))
            expected += 1
        peer.mav.srcSystem = 245  # a GCS commanding vehicle 1
        peer.mav.set_position_target_local_ned_send(50 * k, 1, 1, 1, 0b110111111000,
                                                    float(xy[0, 1]), float(xy[0, 0]), -10.0,
                                                    0, 0, 0, 0, 0, 0, 0, 0)
        expected += 1
        if k == 20:
            peer.mav.srcSystem = 3
            peer.mav.statustext_send(4, b"low battery")
            peer.mav.command_ack_send(400, 0)
            peer.mav.srcSystem = 245
            peer.mav.command_long_send(3, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            expected += 3
        # receive this step before sending the next, so receive times are spread like a live link's
        deadline = time.monotonic() + 10.0
        while got < expected and time.monotonic() < deadline:
            if gcs.recv_match(blocking=True, timeout=0.5) is not None:
                got += 1
        time.sleep(0.003)
    gcs.logfile.close()
    peer.close()
    gcs.close()
    assert got == expected, f"loopback delivered {got} of {expected} messages"
    return sent


def read_rows(path: Path, entity: str, column: str, index: str = "time") -> tuple[np.ndarray, list]:  # type: ignore[type-arg]
    """Every temporal row of `entity` (chunk by chunk, so rows sharing a time are all kept; the
    dataframe reader keeps only the last one per index value), sorted stably by `index`."""
    times: list[float] = []
    values: list = []  # type: ignore[type-arg]
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if column not in batch.schema.names:
            continue
        times += list(batch.column(batch.schema.names.index(index)).cast(pa.int64()).to_numpy() / 1e9)
        values += batch.column(batch.schema.names.index(column)).to_pylist()
    order = np.argsort(np.array(times), kind="stable")
    return np.array(times)[order], [values[k] for k in order]


def entity_paths(path: Path) -> set[str]:
    return set(RrdReader(str(path)).stream().collect().schema().entity_paths())


SYSIDS = (1, 2, 3, 4)


def scene_world() -> World:
    return World(Bounds(0.0, 100.0, 0.0, 100.0),
                 (Circle(np.array([50.0, 50.0]), 5.0),
                  Polygon(np.array([[20.0, 20.0], [30.0, 20.0], [30.0, 30.0], [20.0, 30.0]]))))


def scripted_state(sysid: int, k: int, *, stale: bool = False,
           mode: FlightMode = FlightMode.OFFBOARD) -> VehicleState:
    j = k - 1 if stale else k
    return VehicleState(sysid=sysid, time_s=0.05 * j,
                        position_ned_m=[50.0 + 0.1 * j, 10.0 * sysid + 0.2 * j, -10],
                        velocity_ned_m_s=[2.0, 4.0, 0.0], armed=k >= 2, mode=mode,
                        landed_state=LandedState.IN_AIR, link_ok=True, age_s=0.01 * sysid)


def scripted_flight(sink: TelemetrySink, ticks: int = 60) -> list[dict[int, VehicleState]]:
    """A scripted flight: vehicle 4 misses an update on every 5th tick; vehicle 2 switches mode at 30."""
    plan = PlanResult(status=PlanStatus.EXACT,
                      path_xy_m=np.array([[8.0, 50.0], [40.0, 70.0], [94.0, 50.0]]),
                      iterations=3, nodes=4, collision_checks=9, connect_steps=1, elapsed_s=0.01,
                      planner="bi-apf-rrt",
                      trees=(TreeTrace(np.array([[8.0, 50.0], [10.0, 52.0]]), np.array([-1, 0])),
                             TreeTrace(np.array([[94.0, 50.0], [90.0, 50.0]]), np.array([-1, 0]))))
    s = np.linspace(0.0, 10.0, 11)
    tape = PathTape(s_m=s, xy_m=np.c_[s, np.full(11, 50.0)], heading_rad=np.zeros(11),
                    curvature_1_m=np.zeros(11), clearance_m=np.full(11, 5.0), certificate="hull")
    sink.on_world(scene_world(), (8.0, 50.0), (94.0, 50.0), inflation_m=1.55)
    sink.on_formation(SYSIDS, (1, 2, 3), ((1, 2), (2, 3), (3, 1), (1, 4)))
    sink.on_plan(plan, tape, pruned_xy_m=[[8.0, 50.0], [94.0, 50.0]],
                 footprint_xy_m=[[[0, 45], [10, 45], [10, 55], [0, 55]]])
    flown = []
    for k in range(ticks):
        snapshot = {sid: scripted_state(sid, k, stale=(sid == 4 and k % 5 == 4),
                                mode=FlightMode.HOLD if sid == 2 and k >= 30 else FlightMode.OFFBOARD)
                    for sid in SYSIDS}
        setpoints = {sid: Setpoint(sid, st.position_ned_m + np.array([1.0, 0.0, 0.0]))
                     for sid, st in snapshot.items()}
        signals = {"dpf_actual": 0.01 * k, "dpf_cmd": 0.02 * k, "s_perp": 1.0 - 0.005 * k,
                   "theta_rad": 0.01 * k, "min_separation_m": 1.5, "link_loss/3": 0.25, "sigma_m": 0.1 * k}
        sink.on_tick(0.05 * k, snapshot, setpoints, signals,
                     targets_xy_m={sid: (k, sid) for sid in SYSIDS})
        flown.append(snapshot)
    sink.on_event(1.0, None, "replan requested", level="WARN")
    sink.close()
    return flown
