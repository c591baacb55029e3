"""The recording a web viewer watches live (`--rerun serve`): the scene, and the fleet in a few messages.

Why a second, lighter stream: the Rerun viewer takes at most ~10 ms of messages per frame and at
least one (`App::receive_messages` in re_viewer), and the web viewer on a software rasterizer draws a
few frames a second on a busy machine, so what it can take is counted in messages, not bytes: about
6 per second at a load of 12 on this 2-core box. The flight's full recording (`RerunSink`) sends
~40 small chunks a second for 7 vehicles (one per entity and flush), which a browser never caught
up with (its own latency read 63 s and growing), and the proxy replays a late viewer everything
before it, oldest first. This sink sends the map's moving parts as three chunks about every
`map_period_s` of wall time (all vehicles' positions on one entity, `layout.FLEET`, the trails and
the formation edges) and the time series every `series_period_s`; the proxy of a flight keeps only
the newest few seconds of them (`targets.LIVE_SERVER_MEMORY_LIMIT`), while static data, the scene,
survives its garbage collection (the proxy drops temporal messages first, static ones only if they
alone exceed the limit: so the live scene leaves out the bulky parts, RRT trees and inflated outlines)
and is replayed first.

What a late viewer pays for before it sees the fleet is new entities, not messages: the proxy
replays the blueprint, then every static message, then the newest temporal ones, and a web viewer
spends ~0.18 s on each entity it has not seen (served to headless chromium at a load of 3-4: 60
static messages on 60 entities put its first data 11 s after the app started, the same 60 on one
entity 0.5-0.8 s; `mavformation bench viewer` shows that in a flight the web viewer's own start,
its shader build, weighs more). So the scene's lines (bounds, obstacles, the plan's paths,
footprint and assembly) are one static entity, `layout.SCENE`, re-logged whole when a part
changes, and the time series go on one entity per panel where they can share one
(`layout.LIVE_SERIES`): 14 static entities (the SDK's recording properties included) where this
view had 26.
The complete flight is in `flight.rrd`, written by the `RerunSink` beside this one.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import rerun as rr
from numpy.typing import ArrayLike

from mavformation.state import Setpoint, VehicleState
from mavformation.tape import PathTape
from mavformation.telemetry import layout, scene
from mavformation.telemetry.rerun_sink import ColumnBuffer, series_rows
from mavformation.telemetry.stream import DeferredStream
from mavformation.telemetry.targets import finish

LEADER_RADIUS_M = 0.55  # as the full recording draws `world/uav/{sysid}/pos`
FOLLOWER_RADIUS_M = 0.4


class LiveViewSink:
    """A `TelemetrySink` writing the light live view to `rec` (a `DeferredStream` it owns)."""

    def __init__(self, rec: DeferredStream, *, map_period_s: float = 1.0, series_period_s: float = 5.0,
                 trail_s: float = 10.0, keep_open: bool = False,
                 clock: Callable[[], float] = time.monotonic) -> None:
        """`keep_open`: `close` only sends what is buffered and leaves the stream connected (a `serve`
        target's server lives as long as it; the caller serves and then calls `targets.finish`)."""
        self.rec = rec
        self.map_period_s = map_period_s
        self.series_period_s = series_period_s
        self.trail_s = trail_s
        self.keep_open = keep_open
        self._clock = clock
        self._sysids: list[int] = []
        self._edges: list[tuple[int, int]] = []
        self._bounds: tuple[float, float, float, float] | None = None
        self._theta_deg_max = 0.0
        self._last_t = 0.0  # newest vehicle time seen, for an event logged without a clock
        self._last_xy: dict[int, list[float]] = {}
        self._map: dict[str, ColumnBuffer] = {}
        self._series: dict[str, ColumnBuffer] = {}
        self._map_sent = self._series_sent = -np.inf
        self._closed = False
        self._lines: dict[str, scene.Strips] = {}  # the parts of `layout.SCENE`, by their own paths
        self._lines_changed = False
        scene.log_series_styles(rec, layout.LIVE_SERIES)

    def on_world(self, world: Any, start_xy_m: ArrayLike, goal_xy_m: ArrayLike, *,
                 inflation_m: float = 0.0) -> None:
        # no inflated outlines: the static scene stays small, well inside the proxy's memory limit
        self.rec.log(layout.WORLD, rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        scene.log_start_goal(self.rec, start_xy_m, goal_xy_m)
        self._set_lines(scene.world_strips(world, circles=True))
        self._bounds = scene.bounds_tuple(world)

    def on_formation(self, sysids: Sequence[int], leader_sysids: Sequence[int],
                     edges: Sequence[tuple[int, int]]) -> None:
        self._sysids = [int(s) for s in sysids]
        self._edges = [(int(a), int(b)) for a, b in edges]
        scene.log_fleet_styles(self.rec, self._sysids, leader_sysids, per_vehicle=False)
        # one instance per vehicle in formation order: the per-instance styles are static
        self.rec.log(layout.FLEET, rr.Points2D.from_fields(
            class_ids=self._sysids, radii=[LEADER_RADIUS_M if s in leader_sysids else FOLLOWER_RADIUS_M
                                           for s in self._sysids],
            show_labels=False, draw_order=30.0), static=True)
        self.rec.log(layout.TRAILS, rr.Points2D.from_fields(class_ids=self._sysids), static=True)

    def on_plan(self, plan: Any, tape: PathTape | None, *, pruned_xy_m: ArrayLike | None = None,
                footprint_xy_m: Sequence[ArrayLike] | None = None) -> None:
        # no RRT trees: thousands of edges a viewer would wait for before anything else; a new plan
        # replaces the old one's lines, its footprint and assembly too (as `scene.log_plan`'s Clear)
        self._lines = {path: part for path, part in self._lines.items() if not path.startswith(layout.PLAN)}
        self._set_lines(scene.plan_strips(plan, tape, pruned_xy_m=pruned_xy_m, footprint_xy_m=footprint_xy_m))

    def on_assembly(self, tracks_xy_m: Mapping[int, ArrayLike]) -> None:
        self._set_lines([scene.assembly_strips(tracks_xy_m)])

    def on_maneuver(self, maneuver: Any) -> None:
        footprint = scene.maneuver_footprint(maneuver)  # the profile is in flight.rrd
        self._set_lines([footprint] if footprint is not None else [])
        theta = getattr(maneuver, "theta_rad", None)
        if theta is not None and np.size(theta):
            self._theta_deg_max = max(self._theta_deg_max, float(np.max(np.abs(np.degrees(theta)))))

    def _set_lines(self, parts: Sequence[scene.Strips]) -> None:
        """Replace these parts of the one static line entity; it is sent with the next data."""
        self._lines.update((part.path, part) for part in parts)
        self._lines_changed = True

    def on_tick(self, vehicle_time_s: float, snapshot: Mapping[int, VehicleState],
                setpoints: Mapping[int, Setpoint], signals: Mapping[str, float], *,
                targets_xy_m: Mapping[int, ArrayLike] | None = None) -> None:
        if not self._sysids and snapshot:
            self.on_formation(sorted(snapshot), (), ())
        t = self._last_t = float(vehicle_time_s)
        for sysid, state in snapshot.items():
            north, east, _ = state.position_ned_m
            self._last_xy[sysid] = [float(east), float(north)]
        if self._last_xy:
            flat = [v for s in self._sysids for v in self._last_xy.get(s, [np.nan, np.nan])]
            self._add(self._map, layout.TRAILS, "points", t, len(self._sysids), positions=flat)
        ages = [snapshot[s].age_s if s in snapshot else np.nan for s in self._sysids]
        losses = [v for k, v in signals.items() if k.startswith("link_loss/")]
        self._add(self._series, layout.LINK_WORST, "scalars", t, 2,
                  scalars=[max(ages, default=np.nan), max(losses, default=np.nan)])
        rows = dict(series_rows(signals, self._sysids))
        for path, parts in layout.LIVE_SERIES.items():  # only what the panels show, one entity each
            if any(part in rows for part in parts):
                row = [v for part in parts for v in rows.get(part, [np.nan] * len(layout.SERIES[part]))]
                self._add(self._series, path, "scalars", t, len(row), scalars=row)
        self._send_due()

    def on_signals(self, vehicle_time_s: float, signals: Mapping[str, float]) -> None:
        """Nothing: a live view needs the ticks `on_tick` gets (the file holds every tick)."""

    def on_event(self, time_s: float, sysid: int | None, text: str, *, level: str = "INFO") -> None:
        who = "fleet" if sysid is None else f"uav{sysid}"
        t = float(time_s) if np.isfinite(time_s) else self._last_t
        self._add(self._series, layout.EVENTS, "text", t, 1, text=[f"{who}: {text}"], level=[level])

    def on_frames(self, origins_ned_m: Mapping[int, ArrayLike]) -> None:
        """Nothing: the snapshots `on_tick` gets are in the mission frame already."""

    @staticmethod
    def _add(buffers: dict[str, ColumnBuffer], path: str, kind: str, t: float, count: int,
             **values: Sequence[Any]) -> None:
        buf = buffers.get(path)
        if buf is None:
            buf = buffers[path] = ColumnBuffer(kind)
        buf.add(t, count, **values)

    def _attach(self) -> None:
        if self.rec.attached:
            return
        self.rec.attach(layout.make_blueprint(self._sysids, trail_s=self.trail_s, bounds=self._bounds,
                                              theta_deg=self._theta_deg_max, live=True))

    def _send_due(self) -> None:
        now = self._clock()
        if now - self._map_sent >= self.map_period_s:
            self._map_sent = now
            self._send_map()
        if now - self._series_sent >= self.series_period_s:
            self._series_sent = now
            self._send(self._series)

    def _send_map(self) -> None:
        """The trails since the last send, and the fleet and its formation edges as they are now: one
        row each (only the newest row of an entity without a visible time range is drawn)."""
        if self._last_xy:
            flat = [v for s in self._sysids for v in self._last_xy.get(s, [np.nan, np.nan])]
            self._add(self._map, layout.FLEET, "points", self._last_t, len(self._sysids), positions=flat)
            strips = [v for a, b in self._edges if a in self._last_xy and b in self._last_xy
                      for v in self._last_xy[a] + self._last_xy[b]]
            if strips:
                self._add(self._map, f"{layout.FORMATION}/edges", "strips", self._last_t, len(strips) // 4,
                          strips=strips)
        self._send(self._map)

    def _send(self, buffers: Mapping[str, ColumnBuffer]) -> None:
        self._attach()  # the blueprint goes out once, with the first data
        if self._lines_changed:
            self._lines_changed = False
            self.rec.log(layout.SCENE, scene.merged(self._lines.values()), static=True)
        for path, buf in buffers.items():
            buf.send(self.rec, path)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._send_map()
        self._send(self._series)
        if not self.keep_open:
            finish(self.rec)
