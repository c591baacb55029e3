"""The light live view a served flight sends (`liveview.py`): the scene once, then per wall-clock
period a few chunks whatever the tick rate, the fleet's newest positions on one entity."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from mavformation.state import FlightMode, LandedState, VehicleState
from mavformation.telemetry import layout
from mavformation.telemetry.liveview import LiveViewSink
from mavformation.telemetry.targets import RerunTarget, open_rerun
from tests.telemetry_cases import SYSIDS, read_rows, scene_world, scripted_flight


class Clock:
    """A wall clock the test moves: 0.05 s per tick (real time)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_the_live_view_sends_a_few_chunks_a_second_and_the_newest_fleet(tmp_path: Path) -> None:
    path = tmp_path / "live.rrd"
    rec = open_rerun(RerunTarget("save", str(path)), recording_id="live-view")
    assert rec is not None
    clock = Clock()
    sink = LiveViewSink(rec, map_period_s=1.0, series_period_s=5.0, clock=clock)
    sink.on_world(scene_world(), (8.0, 50.0), (94.0, 50.0), inflation_m=1.55)
    sink.on_formation(SYSIDS, (1, 2, 3), ((1, 2), (2, 3), (3, 1), (1, 4)))
    ticks = 200  # 10 s of ticks at 20 Hz
    for k in range(ticks):
        clock.now = 0.05 * k
        snapshot = {s: VehicleState(s, 0.05 * k, [10.0 * s, 0.5 * k, -10.0], [0.0, 10.0, 0.0], True,
                                    FlightMode.OFFBOARD, LandedState.IN_AIR, True, 0.01) for s in SYSIDS}
        sink.on_tick(0.05 * k, snapshot, {}, {"dpf_actual": 0.01 * k, "min_separation_m": 2.0})
    sink.close()
    temporal = Counter(c.entity_path for c in RrdReader(str(path)).stream().to_chunks() if not c.is_static)
    sends = 10 + 1  # one a second, the first tick included, and one on close
    for entity in (layout.FLEET, layout.TRAILS, f"{layout.FORMATION}/edges"):
        assert temporal[f"/{entity}"] == sends, temporal
    for entity in ("metrics/dpf", "metrics/separation", layout.LINK_WORST):
        assert temporal[f"/{entity}"] == 2 + 1, temporal  # every 5 s (t = 0 and 5) and on close
    assert sum(temporal.values()) <= 4 * sends + 6 * 3  # vs ~20 chunks a second from the full sink
    # the fleet: one row per send, every vehicle in formation order at the newest tick's position
    t, rows = read_rows(path, f"/{layout.FLEET}", "Points2D:positions")
    assert t.size == sends
    k = ticks - 1
    np.testing.assert_allclose(rows[-1], [[0.5 * k, 10.0 * s] for s in SYSIDS], atol=1e-4)
    # the trails hold every tick (their visible range draws the last 10 s)
    t_trails, _ = read_rows(path, f"/{layout.TRAILS}", "Points2D:positions")
    assert t_trails.size == ticks
    # the scene's lines in one entity (bounds, circle and polygon obstacles), not the inflated outlines
    static = {c.entity_path for c in RrdReader(str(path)).stream().to_chunks() if c.is_static}
    assert f"/{layout.SCENE}" in static
    assert not {"/world/bounds", "/world/obstacles/polygons", "/world/obstacles_inflated/polygons"} & static
    assert len(scene_strips(path)) == 3


def scene_strips(path: Path) -> list[list[list[float]]]:
    """The strips of the newest static `layout.SCENE` chunk of a recording."""
    chunks = [c for c in RrdReader(str(path)).stream().to_chunks()
              if c.is_static and c.entity_path == f"/{layout.SCENE}"]
    batch = chunks[-1].to_record_batch()
    return batch.column(batch.schema.names.index("LineStrips2D:strips")).to_pylist()[-1]


def test_a_late_viewer_gets_few_entities_before_the_fleet(tmp_path: Path) -> None:
    """The proxy replays a late viewer the blueprint, then every static message, then the newest
    temporal ones, and a web viewer spends about a frame on each new entity (`liveview.py`): the
    static scene of a whole scripted flight (world, plan, footprint, assembly) is a handful of
    entities, its lines one of them, each line part in it once."""
    path = tmp_path / "scene.rrd"
    rec = open_rerun(RerunTarget("save", str(path)), recording_id="live-scene")
    assert rec is not None
    sink = LiveViewSink(rec)
    sink.on_assembly({s: [[0.0, 10.0 * s], [5.0, 10.0 * s]] for s in SYSIDS})  # before the first send
    scripted_flight(sink)  # its plan replaces the assembly, as `scene.log_plan`'s Clear does
    chunks = list(RrdReader(str(path)).stream().to_chunks())
    static = {c.entity_path for c in chunks if c.is_static}
    assert static == {"/__properties", "/", "/world", "/world/start_goal", f"/{layout.SCENE}",
                      f"/{layout.TRAILS}", f"/{layout.FLEET}", f"/{layout.FORMATION}/edges",
                      f"/{layout.LINK_WORST}", *(f"/{p}" for p in layout.LIVE_SERIES)}, static
    assert len(static) <= 14  # the full recording's scene alone is ~25 entities (`flight.rrd`)
    # bounds, the circle and the polygon; raw, pruned, tape, footprint; no trees, no assembly
    strips = scene_strips(path)
    assert len(strips) == 3 + 4
    assert [[8.0, 50.0], [40.0, 70.0], [94.0, 50.0]] in strips  # the raw path, as planned
    assert sum(1 for c in chunks if c.is_static and c.entity_path == f"/{layout.SCENE}") == 1
    # every temporal entity is one the static scene announced, but the events
    temporal = {c.entity_path for c in chunks if not c.is_static}
    assert temporal - static == {"/events"}, temporal - static
    _, dpf = read_rows(path, "/metrics/dpf", "Scalars:scalars")
    assert dpf[-1] == pytest.approx([0.01 * 59, 0.02 * 59])  # δpf actual and commanded, one entity


def test_the_live_view_takes_a_whole_scripted_flight(tmp_path: Path) -> None:
    """Plan, ticks with setpoints and targets, an event without a clock: the sink's whole seam."""
    path = tmp_path / "scripted.rrd"
    rec = open_rerun(RerunTarget("save", str(path)), recording_id="live-scripted")
    assert rec is not None
    scripted_flight(LiveViewSink(rec))
    t, rows = read_rows(path, f"/{layout.FLEET}", "Points2D:positions")
    assert t.size >= 1 and len(rows[-1]) == len(SYSIDS)
    _, texts = read_rows(path, "/events", "TextLog:text")
    assert ["fleet: replan requested"] in texts
