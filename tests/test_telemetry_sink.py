"""The live Rerun sink: what a flight logs is in the .rrd, value for value, and a replay of the same
flight's tlog reproduces the live vehicle tracks."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from tests.telemetry_cases import (
    SYSIDS,
    entity_paths,
    read_rows,
    scripted_flight,
)

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2

from mavformation.state import FlightMode, LandedState, VehicleState
from mavformation.telemetry.replay import load_tlog, replay
from mavformation.telemetry.rerun_sink import RerunSink
from mavformation.telemetry.sink import FanoutSink, TelemetrySink
from mavformation.telemetry.targets import RerunTarget, finish, open_rerun
from mavformation.telemetry.tlog import TlogWriter
from tests.support import free_tcp_port, tcp_listeners

T0_US = 1_765_000_000_000_000


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict[int, VehicleState]]]:
    path = tmp_path_factory.mktemp("live") / "flight.rrd"
    rec = open_rerun(RerunTarget("save", str(path)), recording_id="test-live")
    assert rec is not None
    # the tests read it compacted
    return path, scripted_flight(RerunSink(rec, flush_every_ticks=7, compact_path=path))


def test_live_recording_has_the_scene_and_no_wall_clock(live) -> None:  # type: ignore[no-untyped-def]
    path, _ = live
    paths = entity_paths(path)
    expected = {"/world", "/world/bounds", "/world/obstacles/circles", "/world/obstacles/polygons",
                "/world/obstacles_inflated/circles", "/world/obstacles_inflated/polygons",
                "/world/start_goal", "/world/plan/tree_start", "/world/plan/tree_goal", "/world/plan/raw",
                "/world/plan/pruned", "/world/plan/tape", "/world/plan/footprint",
                "/world/formation/edges", "/world/formation/targets",
                "/metrics/dpf", "/metrics/dpf_cmd", "/metrics/scale", "/metrics/rotation_deg",
                "/metrics/separation", "/metrics/link_worst",
                "/metrics/link/age", "/metrics/link/loss", "/metrics/other/sigma_m", "/events"}
    expected |= {f"/world/uav/{s}/{p}" for s in SYSIDS for p in ("pos", "vel", "setpoint")}
    expected.add("/world/trails")
    assert expected <= paths
    store = RrdReader(str(path)).stream().collect()
    assert {c.name for c in store.schema().index_columns()} == {"time"}  # no log_time, no log_tick
    statics = {c.entity_path: c.to_record_batch() for c in RrdReader(str(path)).stream().to_chunks()
               if c.is_static and c.entity_path.startswith("/world/uav/") and c.entity_path.endswith("/pos")}
    assert len(statics) == len(SYSIDS)  # label-free points: labels of a formation pile up on the map
    for batch in statics.values():
        assert batch.column(batch.schema.names.index("Points2D:show_labels")).to_pylist() == [[False]]
    assert not RrdReader(str(path)).blueprints()  # the finished file holds the recording only
    assert path.with_suffix(".rbl").is_file()  # and its blueprint is beside it


def test_live_positions_setpoints_and_signals_equal_what_was_logged(live) -> None:  # type: ignore[no-untyped-def]
    path, flown = live
    for sid in SYSIDS:
        t, cells = read_rows(path, f"/world/uav/{sid}/pos", "Points2D:positions")
        sent = {round(snap[sid].time_s, 9): snap[sid].position_ned_m for snap in flown}  # stale: same time
        assert len(t) == len(sent)  # a stale vehicle is not logged twice
        np.testing.assert_allclose(t, sorted(sent), atol=1e-9)
        ned = np.array([sent[k] for k in sorted(sent)])
        np.testing.assert_allclose(np.array([c[0] for c in cells]), ned[:, [1, 0]], rtol=1e-6, atol=1e-4)
        _, sp = read_rows(path, f"/world/uav/{sid}/setpoint", "Points2D:positions")
        ned10 = flown[10][sid].position_ned_m
        np.testing.assert_allclose(sp[10][0], [ned10[1], ned10[0] + 1.0], atol=1e-4)
    t, dpf = read_rows(path, "/metrics/dpf", "Scalars:scalars")
    np.testing.assert_allclose(np.array(dpf)[:, 0], 0.01 * np.arange(60), atol=1e-12)
    _, dpf_cmd = read_rows(path, "/metrics/dpf_cmd", "Scalars:scalars")
    np.testing.assert_allclose(np.array(dpf_cmd)[:, 0], 0.02 * np.arange(60), atol=1e-12)
    _, scale = read_rows(path, "/metrics/scale", "Scalars:scalars")
    assert scale[10][0] == pytest.approx(0.95) and np.isnan(scale[10][1])  # s_par not given
    _, rot = read_rows(path, "/metrics/rotation_deg", "Scalars:scalars")
    assert rot[20][0] == pytest.approx(np.degrees(0.2))
    _, loss = read_rows(path, "/metrics/link/loss", "Scalars:scalars")
    assert loss[0][2] == 0.25 and np.isnan(loss[0][0])
    _, edges = read_rows(path, "/world/formation/edges", "LineStrips2D:strips")
    assert len(edges[0]) == 4
    _, text = read_rows(path, "/events", "TextLog:text")
    flat = [x for row in text for x in row]
    assert "uav2: mode hold" in flat and "uav1: armed" in flat and "fleet: replan requested" in flat


def test_replay_of_the_flight_tlog_matches_the_live_tracks(live, tmp_path: Path) -> None:  # type: ignore
    path, flown = live
    tlog = tmp_path / "flight.tlog"
    mavs = {s: mavlink2.MAVLink(None, srcSystem=s, srcComponent=1) for s in SYSIDS}
    with TlogWriter(tlog) as writer:
        for k, snapshot in enumerate(flown):
            for sid, st in snapshot.items():
                if sid == 4 and k % 5 == 4:
                    continue  # the stale tick: nothing new arrived
                mav = mavs[sid]
                n, e, d = st.position_ned_m
                vn, ve, vd = st.velocity_ned_m_s
                frame = mav.local_position_ned_encode(round(st.time_s * 1000), n, e, d, vn, ve, vd).pack(mav)
                mav.seq = (mav.seq + 1) % 256
                writer.write(bytes(frame), timestamp_us=T0_US + 50_000 * k)
    out = tmp_path / "replay.rrd"
    rec = rr.RecordingStream("mavformation", recording_id="test-replay")
    rec.save(str(out))
    replay(load_tlog(tlog), rec)
    rec.disconnect()
    for sid in SYSIDS:
        for part in ("pos", "vel"):
            column = "Points2D:positions" if part == "pos" else "Arrows2D:vectors"
            t_live, live_rows = read_rows(path, f"/world/uav/{sid}/{part}", column)
            t_replay, replay_rows = read_rows(out, f"/world/uav/{sid}/{part}", column)
            np.testing.assert_allclose(t_replay, t_live, atol=1e-6)  # time_boot_ms is whole ms
            np.testing.assert_allclose(np.array(replay_rows), np.array(live_rows), atol=1e-4)


def test_fanout_forwards_to_every_sink_and_closes_all(tmp_path: Path) -> None:
    paths = [tmp_path / "a.rrd", tmp_path / "b.rrd"]
    sinks = []
    for k, p in enumerate(paths):
        rec = open_rerun(RerunTarget("save", str(p)), recording_id=f"fan-{k}")
        assert rec is not None
        sinks.append(RerunSink(rec))
    fan = FanoutSink(sinks)
    assert isinstance(fan, TelemetrySink) and isinstance(sinks[0], TelemetrySink)
    scripted_flight(fan, ticks=5)
    for p in paths:
        t, _ = read_rows(p, "/world/uav/1/pos", "Points2D:positions")
        assert len(t) == 5


@pytest.mark.integration
def test_serve_binds_loopback_only(tmp_path: Path) -> None:
    port = free_tcp_port()
    rec = open_rerun(RerunTarget("serve", str(port)), recording_id="serve")
    assert rec is not None
    try:
        assert tcp_listeners(port) == {"127.0.0.1"}  # not 0.0.0.0
    finally:
        finish(rec)  # also stops the web viewer server
    assert rec.server is not None and rec.server.poll() is not None


def test_overhead_benchmark_runs_the_real_sinks_and_taps(tmp_path: Path) -> None:
    from mavformation.bench.telemetry import received_frames
    from mavformation.telemetry.overhead import measure_sink_overhead
    from mavformation.telemetry.rundir import RunDirectorySink, read_timeseries

    rec = open_rerun(RerunTarget("save", str(tmp_path / "bench.rrd")), recording_id="bench")
    assert rec is not None
    rerun = RerunSink(rec, compact_path=tmp_path / "bench.rrd")
    sink = FanoutSink([RunDirectorySink(tmp_path), rerun])
    frames = received_frames(3, 40, 20.0, 4.0)
    cost = measure_sink_overhead(lambda: sink, vehicles=3, ticks=40, speedup=4.0, tap=rerun.tap,
                                 frames=frames)
    assert cost.call_wall.ticks == 10 and cost.control_ticks == 40  # on_tick every 4th tick at 4x
    assert cost.per_tick_cpu_ms > 0.0 and cost.core_share == pytest.approx(cost.per_tick_cpu_ms * 1e-3 * 80)
    assert read_timeseries(tmp_path / "timeseries.csv").t_s.size == 10
    t, _ = read_rows(tmp_path / "bench.rrd", "/world/uav/3/pos", "Points2D:positions")
    assert t.size == sum(1 for tick in frames for _, f in tick if f[5] == 3 and f[7] == 32)  # every one
    _, dpf = read_rows(tmp_path / "bench.rrd", "/metrics/dpf", "Scalars:scalars")
    assert len(dpf) == 40  # every control tick's δpf (on_signals between the sink calls)


def test_maneuver_profile_and_certified_footprint(tmp_path: Path) -> None:
    from mavformation.formation.trajectory import Maneuver

    k = 101
    sigma = np.linspace(0.0, 10.0, k)
    offsets = np.array([[3.0, 0.0], [1.0, 2.0], [1.0, -2.0], [-1.0, 2.0], [-1.0, -2.0]])
    maneuver = Maneuver(shape_mode="corridor", sigma_m=sigma, center_m=np.c_[sigma, np.full(k, 50.0)],
                        theta_rad=np.zeros(k), s_par=np.ones(k), s_perp=np.linspace(1.0, 0.5, k),
                        offsets_m=offsets, speed_m_s=np.full(k, 1.5), time_s=sigma / 1.5,
                        footprint_clearance_m=np.full(k, 3.0), separation_m=np.full(k, 2.0),
                        safety_radius_m=0.8)
    path = tmp_path / "maneuver.rrd"
    rec = open_rerun(RerunTarget("save", str(path)), recording_id="maneuver")
    assert rec is not None
    sink = RerunSink(rec)
    sink.on_maneuver(maneuver)
    sink.close()
    t, scale = read_rows(path, "/profile/scale", "Scalars:scalars", index="station")
    np.testing.assert_allclose(t * 1e9 / 100.0, sigma, atol=1e-9)  # station = σ in cm
    np.testing.assert_allclose([row[0] for row in scale], np.linspace(1.0, 0.5, k))  # s_perp, s_par
    np.testing.assert_allclose([row[1] for row in scale], np.ones(k))
    static = [c for c in RrdReader(str(path)).stream().to_chunks()
              if c.entity_path == "/world/plan/footprint" and c.is_static]
    batch = static[0].to_record_batch()
    strips = batch.column(batch.schema.names.index("LineStrips2D:strips")).to_pylist()[0]
    assert len(strips) == 6  # every 2 m over 10 m, plus the last station
    last = np.array(strips[-1])
    # the last footprint: the squeezed formation at x = 10 grown by r_safe
    assert last[:, 0].max() == pytest.approx(10.0 + 3.0 + 0.8, abs=0.02)
    assert last[:, 1].max() == pytest.approx(50.0 + 0.5 * 2.0 + 0.8, abs=0.02)


def test_blueprint_names_are_ascii_and_the_trails_have_a_time_range() -> None:
    """The native viewer aborts on a glyph its font lacks (⊥, ∥), so everything it shows is ASCII."""
    from mavformation.telemetry.layout import make_blueprint

    def walk(node):  # type: ignore[no-untyped-def]
        yield node
        for child in getattr(node, "contents", None) or ():
            if not isinstance(child, str):
                yield from walk(child)

    nodes = list(walk(make_blueprint(SYSIDS, bounds=(0.0, 100.0, 0.0, 100.0)).root_container))
    names = [str(n.name) for n in nodes if getattr(n, "name", None)]
    assert len(names) >= 8 and all(name.isascii() for name in names), names
    maps = [n for n in nodes if getattr(n, "visualizer_overrides", None)]
    assert len(maps) == 1
    assert set(maps[0].visualizer_overrides) == {"/world/trails"}  # one, whatever the fleet size


def test_finishing_keeps_every_row_moves_the_blueprint_out_and_shrinks_the_file(tmp_path: Path) -> None:
    import shutil

    from mavformation.telemetry.stream import blueprint_path, finish_file

    path = tmp_path / "many_chunks.rrd"
    rec = open_rerun(RerunTarget("save", str(path)), recording_id="compact")
    assert rec is not None
    sink = RerunSink(rec, flush_every_ticks=1)
    scripted_flight(sink)
    original = tmp_path / "original.rrd"
    shutil.copy(path, original)
    assert RrdReader(str(original)).blueprints()  # what the sink wrote: one blueprint
    before, after = finish_file(path, sink.blueprint)
    assert before == original.stat().st_size and after < 0.8 * before
    for entity, column in (("/world/uav/4/pos", "Points2D:positions"), ("/metrics/dpf", "Scalars:scalars"),
                           ("/events", "TextLog:text"), ("/world/trails", "Points2D:class_ids")):
        t0, rows0 = read_rows(original, entity, column)
        t1, rows1 = read_rows(path, entity, column)
        np.testing.assert_array_equal(t0, t1)
        assert sorted(map(str, rows0)) == sorted(map(str, rows1))
    finished = RrdReader(str(path))
    assert not finished.blueprints() and finished.recordings()[0].recording_id == "compact"
    assert blueprint_path(path).is_file()  # the layout, for `rerun FILE.rrd FILE.rbl`
    assert RrdReader(str(blueprint_path(path))).blueprints()


def test_replay_recomputes_the_live_signals_at_the_control_ticks(tmp_path: Path) -> None:
    """Live: each tick logs δpf and separation of the snapshot it used, then sends setpoints. Replay of
    the tlog (telemetry + the ground station's own setpoints) recomputes the same values per tick."""
    from mavformation.config import FormationConfig, nominal_reference_point
    from mavformation.formation.shape import build_shape
    from mavformation.formation.stress import build_graph
    from mavformation.telemetry.replay import FormationContext
    from mavformation.telemetry.signals import compute_signals
    from tests.telemetry_cases import EDGES, NOMINAL, affine_positions

    sysids = tuple(range(1, 8))
    config = FormationConfig(positions_m=NOMINAL, leaders=(0, 1, 2), edges=EDGES)
    graph = build_graph(build_shape(config))
    rng = np.random.default_rng(7)
    flown: list[np.ndarray] = []
    live_path, tlog = tmp_path / "live.rrd", tmp_path / "flight.tlog"
    rec = open_rerun(RerunTarget("save", str(live_path)), recording_id="live-ticks")
    assert rec is not None
    sink = RerunSink(rec)
    sink.on_formation(sysids, sysids[:3], [(a + 1, b + 1) for a, b in EDGES])
    mavs = {s: mavlink2.MAVLink(None, srcSystem=s, srcComponent=1) for s in (*sysids, 245)}
    with TlogWriter(tlog) as writer:
        def send(sysid: int, msg, stamp_us: int) -> None:  # type: ignore[no-untyped-def]
            mav = mavs[sysid]
            writer.write(bytes(msg.pack(mav)), timestamp_us=stamp_us)
            mav.seq = (mav.seq + 1) % 256

        for k in range(30):
            xy = affine_positions(k) + rng.normal(0.0, 0.05, (7, 2))  # flown: the target plus noise
            flown.append(xy)
            stamp = T0_US + 50_000 * k
            for i, s in enumerate(sysids):
                position = mavs[s].local_position_ned_encode(50 * k, xy[i, 1], xy[i, 0], -10, 0, 0, 0)
                send(s, position, stamp + 10 * i)
            snapshot = {s: VehicleState(s, 0.05 * k, [xy[i, 1], xy[i, 0], -10.0], [0, 0, 0], True,
                                        FlightMode.OFFBOARD, LandedState.IN_AIR, True, 0.0)
                        for i, s in enumerate(sysids)}
            values = compute_signals(xy[None], graph=graph)
            sink.on_tick(0.05 * k, snapshot, {}, {n: float(v[0]) for n, v in values.items()})
            target = affine_positions(k)
            for i, s in enumerate(sysids):  # the ground station's setpoints, a few µs apart
                send(245, mavs[245].set_position_target_local_ned_encode(
                    50 * k, s, 1, 1, 0b110111111000, target[i, 1], target[i, 0], -10, 0, 0, 0, 0, 0, 0, 0, 0),
                    stamp + 1_000 + 5 * i)  # sent 1 ms after the snapshot
    sink.close()
    replayed = tmp_path / "replay.rrd"
    rec = rr.RecordingStream("mavformation", recording_id="replay-ticks")
    rec.save(str(replayed))
    context = FormationContext(sysids=sysids, leader_sysids=sysids[:3], graph=graph,
                               offsets_m=NOMINAL - nominal_reference_point(config))
    counts = replay(load_tlog(tlog), rec, context)
    rec.disconnect()
    assert counts["grid"] == 30  # one sample per control tick
    t_live, dpf_live = read_rows(live_path, "/metrics/dpf", "Scalars:scalars")
    t_rep, dpf_rep = read_rows(replayed, "/metrics/dpf", "Scalars:scalars")
    np.testing.assert_allclose(t_rep, t_live, atol=2e-3)  # replay stamps a tick at its send time
    # equal up to MAVLink's float32 positions
    np.testing.assert_allclose([r[0] for r in dpf_rep], [r[0] for r in dpf_live], atol=1e-4)
    _, sep_live = read_rows(live_path, "/metrics/separation", "Scalars:scalars")
    _, sep_rep = read_rows(replayed, "/metrics/separation", "Scalars:scalars")
    np.testing.assert_allclose(np.array(sep_rep), np.array(sep_live), atol=1e-5)  # float32 on the wire
    # the commanded variant uses the leaders' setpoints of the same tick
    expected_cmd = [compute_signals(xy[None], graph=graph, leader_setpoints_m=affine_positions(k)[None, :3])
                    ["dpf_cmd"][0] for k, xy in enumerate(flown)]
    _, cmd_rep = read_rows(replayed, "/metrics/dpf_cmd", "Scalars:scalars")
    np.testing.assert_allclose([r[0] for r in cmd_rep], expected_cmd, atol=1e-4)  # float32 setpoints


def test_timed_sink_counts_ticks_events_and_close_on_both_clocks(tmp_path: Path) -> None:
    from mavformation.telemetry.overhead import TimedSink
    from mavformation.telemetry.rundir import RunDirectorySink, read_timeseries

    ticks = [0.0]
    cpu = [0.0]

    def wall() -> float:  # every read advances 1 ms: each timed call costs exactly 1 ms
        ticks[0] += 1e-3
        return ticks[0]

    def thread() -> float:
        cpu[0] += 0.25e-3
        return cpu[0]

    sink = TimedSink(RunDirectorySink(tmp_path), wall_clock=wall, cpu_clock=thread)
    assert isinstance(sink, TelemetrySink)
    scripted_flight(sink, ticks=12)  # one event, after the last tick, then close
    wall_cost, cpu_cost = sink.overhead("wall"), sink.overhead("cpu")
    assert wall_cost.ticks == 12 and wall_cost.vehicles == len(SYSIDS)
    assert wall_cost.mean_ms == pytest.approx(1.0) and wall_cost.max_ms == pytest.approx(1.0)
    assert cpu_cost.median_ms == pytest.approx(0.25)
    assert wall_cost.close_ms == pytest.approx(1.0)  # the pending event is not a tick
    assert read_timeseries(tmp_path / "timeseries.csv").t_s.size == 12  # forwarded
    quiet = TimedSink(FanoutSink([]), wall_clock=wall, cpu_clock=thread)
    quiet.on_event(9.0, 1, "late")
    quiet.on_event(9.1, 1, "later")
    quiet.on_tick(9.2, {}, {}, {})
    assert quiet.overhead("wall").max_ms == pytest.approx(3.0)  # two events land in the next tick
    assert quiet.as_dict()["cpu"] == {"ticks": 1, "vehicles": 0, "mean_ms": 0.75, "median_ms": 0.75,
                                      "p99_ms": 0.75, "max_ms": 0.75, "close_ms": 0.0}


@pytest.mark.integration
def test_live_targets_fail_at_once_with_a_clear_error(tmp_path: Path) -> None:
    """connect: nothing listening -> error before the flight; spawn: a viewer that cannot open a window
    (no display here) -> error naming the alternatives, and no stream is left half-open."""
    from mavformation.errors import MavformationError

    port = free_tcp_port()
    with pytest.raises(MavformationError, match="nothing listens at rerun"):
        open_rerun(RerunTarget("connect", f"rerun+http://127.0.0.1:{port}/proxy"), recording_id="c")
    with pytest.raises(MavformationError, match="expected rerun"):
        open_rerun(RerunTarget("connect", f"127.0.0.1:{port}"), recording_id="c")
    env_display = {k: os.environ.pop(k) for k in ("DISPLAY", "WAYLAND_DISPLAY") if k in os.environ}
    try:
        with pytest.raises(MavformationError, match=r"viewer exited at start-up.*save PATH or serve"):
            open_rerun(RerunTarget("spawn", str(port)), recording_id="s")
    finally:
        os.environ.update(env_display)


def test_a_vehicle_booted_long_before_the_others_is_recorded_on_the_fleet_clock(tmp_path: Path) -> None:
    path = tmp_path / "skew.rrd"
    rec = open_rerun(RerunTarget("save", str(path)), recording_id="skew")
    assert rec is not None
    sink = RerunSink(rec)
    booted_s = {1: 0.0, 2: 300.0, 3: 2.0}  # vehicle 2 was powered up 5 minutes earlier, 3 just before
    for k in range(1, 20):
        snapshot = {s: VehicleState(s, 0.05 * k + b, np.array([k, s, -10.0]), np.zeros(3), True,
                                    FlightMode.OFFBOARD, LandedState.IN_AIR, True, 0.0)
                    for s, b in booted_s.items()}
        sink.on_tick(0.05 * k + 0.01, snapshot, {}, {})
    sink.close()
    t1, _ = read_rows(path, "/world/uav/1/pos", "Points2D:positions")
    t2, _ = read_rows(path, "/world/uav/2/pos", "Points2D:positions")
    t3, _ = read_rows(path, "/world/uav/3/pos", "Points2D:positions")
    np.testing.assert_allclose(t1, 0.05 * np.arange(1, 20), atol=1e-9)  # its own stamps
    np.testing.assert_allclose(t2, t1 + 0.01, atol=1e-9)  # on the fleet clock, spacing kept
    np.testing.assert_allclose(t3, t1 + 2.0, atol=1e-9)  # within BOOT_SKEW_S: as reported


def test_an_event_before_any_vehicle_clock_is_recorded_without_a_rerun_warning(tmp_path: Path) -> None:
    """A flight that never connects (`fly --connect` to nothing) reports events at time NaN: they are
    recorded at the newest time seen, and rerun says nothing (it warned with a library source line)."""
    import math
    import warnings

    path = tmp_path / "never.rrd"
    rec = open_rerun(RerunTarget("save", str(path)), recording_id="never")
    assert rec is not None
    sink = RerunSink(rec, compact_path=path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RerunWarning fails the test
        sink.on_event(math.nan, None, "link error: fleet discovery failed", level="WARN")
        sink.close()
    t, text = read_rows(path, "/events", "TextLog:text")
    assert list(t) == [0.0] and text == [["fleet: link error: fleet discovery failed"]]


def test_vehicle_points_are_label_free_and_the_rotation_axis_spans_the_plan() -> None:
    """Readable at any fleet size: no per-vehicle labels on the map, per-vehicle legends only for
    small fleets, and a θ axis with room even for a formation that never turns."""
    import rerun.blueprint as rrb

    from mavformation.telemetry.layout import make_blueprint

    def views(bp: rrb.Blueprint) -> dict[str, object]:
        out: dict[str, object] = {}

        def walk(node):  # type: ignore[no-untyped-def]
            if getattr(node, "name", None):
                out[str(node.name)] = node
            for child in getattr(node, "contents", None) or ():
                if not isinstance(child, str):
                    walk(child)

        walk(bp.root_container)
        return out

    for sysids, theta, span in ((range(1, 8), 0.0, 5.0), (range(1, 8), 30.0, 37.5)):
        view = views(make_blueprint(sysids, theta_deg=theta))["rotation theta [deg]"]
        axis = view.properties["ScalarAxis"]  # type: ignore[attr-defined]
        assert list(np.asarray(axis.range.as_arrow_array().to_pylist()[0])) == [-span, span]
    legend = views(make_blueprint(range(1, 51)))["link age [s] per vehicle"]
    assert not legend.properties["PlotLegend"].visible.as_arrow_array().to_pylist()[0]  # type: ignore[attr-defined]
