"""The live Rerun sink: one explicit `rr.RecordingStream`, batched so a 20 Hz control loop barely notices.

`on_tick` only appends numbers to small per-entity buffers; each buffer goes out as one `send_columns`
call about every `flush_every_ticks` ticks. A `send_columns` costs about three single `log` calls
whatever its row count, so this is several times cheaper than per-frame logging; the flushes are
staggered (a few entities per tick, round robin) so no tick pays for all of them. Memory stays bounded
on long flights and the viewer lags by at most `flush_every_ticks` ticks.

Positions: with `tap` installed as a bridge frame tap, every LOCAL_POSITION_NED the ground receives is
recorded, from the first telemetry through take-off to the last landed sample, whatever the sink
cadence; without it, the positions of the snapshots `on_tick` is given. Either way they are stamped
with each vehicle's own message time, so a tlog replay of the same flight reproduces
`/world/uav/{sysid}/pos` value for value (a vehicle whose boot clock is far off the fleet's is shifted
onto it by a constant, as replay does). `on_signals` takes the per-tick signals of the ticks the
runtime does not give in full, so the time series hold every control tick. The blueprint is sent once,
with the first data after the scene (`stream.py` says why once). No wall-clock `log_time` is recorded.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import ArrayLike, NDArray

from mavformation.state import Setpoint, VehicleState
from mavformation.tape import PathTape
from mavformation.telemetry import layout, scene
from mavformation.telemetry.linkloss import LinkLossMeter
from mavformation.telemetry.rawframes import local_position
from mavformation.telemetry.stream import DeferredStream, finish_file
from mavformation.telemetry.targets import finish
from mavformation.telemetry.tracks import TrackBuffer

log = logging.getLogger(__name__)


@dataclass(slots=True)
class ColumnBuffer:
    """Rows of one entity waiting for `send_columns`: times, and per field a flat value list plus the
    number of instances in each row."""

    kind: str  # "points", "arrows", "strips", "scalars", "text"
    times_s: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    fields: dict[str, list[Any]] = field(default_factory=dict)

    def add(self, time_s: float, count: int, **values: Sequence[Any]) -> None:
        self.times_s.append(time_s)
        self.lengths.append(count)
        for name, items in values.items():
            self.fields.setdefault(name, []).extend(items)

    def send(self, rec: rr.RecordingStream, path: str) -> None:
        if not self.times_s:
            return
        index = [rr.TimeColumn(layout.TIME, duration=np.asarray(self.times_s, dtype=np.float64))]
        lengths = np.asarray(self.lengths, dtype=np.int32)
        columns = []
        for name, values in self.fields.items():
            descriptor, batch = _COMPONENTS[self.kind][name]
            columns.append(rr.ComponentColumn(descriptor, batch(values)).partition(lengths))
        rec.send_columns(path, indexes=index, columns=columns)
        self.times_s.clear()
        self.lengths.clear()
        self.fields.clear()


def _pairs(values: list[Any]) -> NDArray[np.float64]:
    return np.asarray(values, dtype=np.float64).reshape(-1, 2)


# Component columns built directly (descriptor + batch): half the cost of `Archetype.columns()`,
# which matters because a flush happens on every tick (measured on the archetype path).
_COMPONENTS: dict[str, dict[str, tuple[Any, Callable[[list[Any]], Any]]]] = {
    "points": {
        "positions": (rr.Points2D.descriptor_positions(), lambda v: rr.components.Position2DBatch(_pairs(v))),
        "class_ids": (rr.Points2D.descriptor_class_ids(), rr.components.ClassIdBatch)},
    "arrows": {
        "origins": (rr.Arrows2D.descriptor_origins(), lambda v: rr.components.Position2DBatch(_pairs(v))),
        "vectors": (rr.Arrows2D.descriptor_vectors(), lambda v: rr.components.Vector2DBatch(_pairs(v)))},
    "strips": {
        "strips": (rr.LineStrips2D.descriptor_strips(),
                   lambda v: rr.components.LineStrip2DBatch(
                       np.asarray(v, dtype=np.float32).reshape(-1, 2, 2)))},
    "scalars": {
        "scalars": (rr.Scalars.descriptor_scalars(),
                    lambda v: rr.components.ScalarBatch(np.asarray(v, dtype=np.float64)))},
    "text": {
        "text": (rr.TextLog.descriptor_text(), rr.components.TextBatch),
        "level": (rr.TextLog.descriptor_level(), rr.components.TextLogLevelBatch)},
}


def _ned_to_xy(ned: Sequence[float] | NDArray[np.float64]) -> list[float]:
    return [float(ned[1]), float(ned[0])]


def series_rows(signals: Mapping[str, float], sysids: Sequence[int]) -> list[tuple[str, list[float]]]:
    """The time-series entities one tick's `signals` go to, with their rows: the `layout.SERIES`
    vectors (NaN for a missing name), θ in degrees, the per-vehicle link loss in `sysids` order and
    any other signal under `metrics/other/`."""
    values = dict(signals)
    if "theta_rad" in values:
        values["theta_deg"] = float(np.degrees(values.pop("theta_rad")))
    rows: list[tuple[str, list[float]]] = []
    for path, names in layout.SERIES.items():
        if any(n in values for n in names):
            rows.append((path, [float(values.pop(n, np.nan)) for n in names]))
    losses = {int(n.split("/", 1)[1]): float(values.pop(n))
              for n in list(values) if n.startswith("link_loss/")}
    if losses and sysids:
        rows.append((layout.LINK_LOSS, [losses.get(s, np.nan) for s in sysids]))
    rows.extend((f"metrics/other/{name}", [float(value)]) for name, value in values.items())
    return rows


TAP_SEND_EVERY_US = 50_000  # receive time between two looks for a due track (one vehicle sent per look)


class RerunSink:
    """A `TelemetrySink` writing to `rec` (which it owns and disconnects on `close`)."""

    def __init__(self, rec: rr.RecordingStream, *, flush_every_ticks: int = 20, trail_s: float = 10.0,
                 compact_path: str | Path | None = None, link_loss: LinkLossMeter | None = None,
                 keep_open: bool = False) -> None:
        """`compact_path`: the .rrd this stream saves to; on `close` it is compacted, its blueprint moved
        to the `.rbl` beside it (`stream.finish_file`).
        `link_loss`: the meter `tap` feeds (a new one by default); its per-vehicle loss is logged every
        tick (a `link_loss/<sysid>` signal given to `on_tick` takes precedence).
        `keep_open`: `close` only flushes and leaves the stream connected, for a `serve` target whose
        server lives as long as the stream; the caller serves it and then calls `targets.finish`."""
        if flush_every_ticks < 1:
            raise ValueError(f"flush_every_ticks: must be >= 1 (got {flush_every_ticks})")
        self.rec = rec
        self.flush_every_ticks = flush_every_ticks
        self.trail_s = trail_s
        self.compact_path = None if compact_path is None else Path(compact_path)
        self.keep_open = keep_open
        self._buffers: dict[str, ColumnBuffer] = {}
        self._flush_order: list[str] = []
        self._flush_cursor = 0
        self._sysids: list[int] = []
        self._leaders: list[int] = []
        self._edges: list[tuple[int, int]] = []
        self._bounds: tuple[float, float, float, float] | None = None
        self._last_pos_time: dict[int, float] = {}
        self._shifts: dict[int, float] = {}
        self._last_mode: dict[int, tuple[str, bool, bool]] = {}
        self._tapped: set[int] = set()  # vehicles whose positions come from the frame tap
        self._tap_tracks = TrackBuffer(period_s=1.0)  # receive-time seconds
        self._frame_ne: dict[int, tuple[float, float]] = {}  # sysid -> its LOCAL_NED zero (north, east)
        self._tick_tracks = TrackBuffer(period_s=flush_every_ticks / 20.0)  # vehicle seconds
        self._tap_sent_us = 0
        self._reference: tuple[int, float] | None = None  # (sysid, last sample) of the clock reference
        self._last_t = 0.0  # newest vehicle time seen, for an event logged without a clock
        self._theta_deg_max = 0.0
        self._attached = False
        self.blueprint: rrb.Blueprint | None = None  # the one sent, once the scene is known
        self._closed = False
        self.link_loss = link_loss if link_loss is not None else LinkLossMeter()
        rec.set_log_time_enabled(False)
        scene.log_series_styles(rec)

    # ------------------------------------------------------------------ static parts
    def on_world(self, world: Any, start_xy_m: ArrayLike, goal_xy_m: ArrayLike, *,
                 inflation_m: float = 0.0) -> None:
        scene.log_world(self.rec, world, start_xy_m, goal_xy_m, inflation_m)
        self._bounds = scene.bounds_tuple(world)

    def on_formation(self, sysids: Sequence[int], leader_sysids: Sequence[int],
                     edges: Sequence[tuple[int, int]]) -> None:
        self._sysids = list(sysids)
        self._leaders = list(leader_sysids)
        self._edges = [(int(a), int(b)) for a, b in edges]
        scene.log_vehicle_styles(self.rec, self._sysids, self._leaders)

    def on_plan(self, plan: Any, tape: PathTape | None, *, pruned_xy_m: ArrayLike | None = None,
                footprint_xy_m: Sequence[ArrayLike] | None = None) -> None:
        scene.log_plan(self.rec, plan, tape, pruned_xy_m=pruned_xy_m, footprint_xy_m=footprint_xy_m)

    def on_assembly(self, tracks_xy_m: Mapping[int, ArrayLike]) -> None:
        scene.log_assembly(self.rec, tracks_xy_m)

    def on_maneuver(self, maneuver: Any) -> None:
        scene.log_maneuver(self.rec, maneuver)
        theta = getattr(maneuver, "theta_rad", None)
        if theta is not None and np.size(theta):
            self._theta_deg_max = max(self._theta_deg_max, float(np.max(np.abs(np.degrees(theta)))))

    def _attach(self) -> None:
        """Send the one blueprint (the scene is known by now) and start writing."""
        if self._attached:
            return
        self._attached = True
        live = isinstance(self.rec, DeferredStream) and self.rec.live
        blueprint = self.blueprint = layout.make_blueprint(
            self._sysids, trail_s=self.trail_s, bounds=self._bounds, theta_deg=self._theta_deg_max, live=live)
        if isinstance(self.rec, DeferredStream):
            self.rec.attach(blueprint)
        else:  # a stream the caller connected itself
            self.rec.send_blueprint(blueprint, make_active=False, make_default=True)

    # ------------------------------------------------------------------ frame tap
    def tap(self, timestamp_us: int, direction: str, frame: bytes) -> None:
        """A bridge frame tap: link loss from every incoming frame, and every LOCAL_POSITION_NED."""
        self.link_loss.tap(timestamp_us, direction, frame)
        if direction != "in":
            return
        sample = local_position(frame)
        if sample is None:
            return
        sysid = sample.sysid
        self._tapped.add(sysid)
        if self._reference is None or self._reference[0] == sysid:
            self._reference = (sysid, sample.time_boot_s)
        stamp = self._stamp(sysid, sample.time_boot_s, self._reference[1])
        (n, e, _), (vn, ve, _) = sample.ned_m, sample.velocity_ned_m_s
        n0, e0 = self._frame_ne.get(sysid, (0.0, 0.0))  # the vehicle's own frame into the mission's
        self._tap_tracks.add(sysid, (stamp, e + e0, n + n0, ve, vn))
        if timestamp_us - self._tap_sent_us >= TAP_SEND_EVERY_US:  # also while no tick runs (take-off)
            self._tap_sent_us = timestamp_us
            self._attach()
            self._tap_tracks.send_due(self.rec, timestamp_us * 1e-6)  # one vehicle at most

    def _stamp(self, sysid: int, sample_s: float, fleet_s: float) -> float:
        stamp = sample_s + self._clock_shift(sysid, fleet_s, sample_s)
        self._last_t = max(self._last_t, stamp)
        return stamp

    # ------------------------------------------------------------------ per tick
    def _buffer(self, path: str, kind: str) -> ColumnBuffer:
        buf = self._buffers.get(path)
        if buf is None:
            buf = self._buffers[path] = ColumnBuffer(kind)
            self._flush_order.append(path)
        return buf

    def on_tick(self, vehicle_time_s: float, snapshot: Mapping[int, VehicleState],
                setpoints: Mapping[int, Setpoint], signals: Mapping[str, float], *,
                targets_xy_m: Mapping[int, ArrayLike] | None = None) -> None:
        if not self._sysids and snapshot:
            self.on_formation(sorted(snapshot), (), ())
        t = float(vehicle_time_s)
        self._last_t = max(self._last_t, t)
        positions: dict[int, list[float]] = {}
        for sysid, state in snapshot.items():
            positions[sysid] = _ned_to_xy(state.position_ned_m)
            self._vehicle_changes(t, sysid, state)
            if sysid not in self._tapped and self._last_pos_time.get(sysid) != state.time_s:
                self._last_pos_time[sysid] = state.time_s  # a stale vehicle is not re-logged
                n, e, _ = state.position_ned_m
                vn, ve, _ = state.velocity_ned_m_s
                self._tick_tracks.add(sysid, (self._stamp(sysid, state.time_s, t), float(e), float(n),
                                              float(ve), float(vn)))
        for sysid, sp in setpoints.items():
            if sp.position_ned_m is not None:
                self._buffer(layout.vehicle_path(sysid, "setpoint"), "points").add(
                    t, 1, positions=_ned_to_xy(sp.position_ned_m))
        merged = {**self.link_loss.signals(), **signals}
        if self._sysids:
            ages = [snapshot[s].age_s if s in snapshot else np.nan for s in self._sysids]
            self._buffer(layout.LINK_AGE, "scalars").add(t, len(ages), scalars=ages)
            losses = [v for k, v in merged.items() if k.startswith("link_loss/")]
            worst = [max(ages, default=np.nan), max(losses, default=np.nan)]
            self._buffer(layout.LINK_WORST, "scalars").add(t, 2, scalars=worst)
        edges = [positions[a] + positions[b] for a, b in self._edges if a in positions and b in positions]
        if edges:
            self._buffer(f"{layout.FORMATION}/edges", "strips").add(
                t, len(edges), strips=[v for e in edges for v in e])
        if targets_xy_m:
            ids = sorted(targets_xy_m)
            flat = [float(v) for s in ids for v in np.asarray(targets_xy_m[s], dtype=np.float64).reshape(2)]
            self._buffer(f"{layout.FORMATION}/targets", "points").add(
                t, len(ids), positions=flat, class_ids=ids)
        self._add_signals(t, merged)
        self._flush_some()
        self._tick_tracks.send_due(self.rec, t)

    def on_signals(self, vehicle_time_s: float, signals: Mapping[str, float]) -> None:
        t = float(vehicle_time_s)
        self._last_t = max(self._last_t, t)
        self._add_signals(t, signals)

    def _clock_shift(self, sysid: int, fleet_s: float, sample_s: float) -> float:
        """0, or for a vehicle whose boot clock is more than BOOT_SKEW_S off the fleet's (the tick's, or
        the first tapped vehicle's) at its first sample, the constant that puts it on the fleet clock
        (fixed then, so its spacing is kept)."""
        shift = self._shifts.get(sysid)
        if shift is None:
            skew = fleet_s - sample_s
            if not np.isfinite(skew):  # no stamped sample yet: decide on the first real one
                return 0.0
            shift = self._shifts[sysid] = skew if abs(skew) > layout.BOOT_SKEW_S else 0.0
            if shift:
                log.info("sysid %d: boot clock %+.3f s off the fleet's; recording it on the fleet clock",
                         sysid, shift)
        return shift

    def _flush_some(self) -> None:
        self._attach()
        count = len(self._flush_order)
        for _ in range(-(-count // self.flush_every_ticks)):
            path = self._flush_order[self._flush_cursor % count]
            self._buffers[path].send(self.rec, path)
            self._flush_cursor += 1

    def _add_signals(self, t: float, signals: Mapping[str, float]) -> None:
        for path, row in series_rows(signals, self._sysids):
            self._buffer(path, "scalars").add(t, len(row), scalars=row)

    def _vehicle_changes(self, t: float, sysid: int, state: VehicleState) -> None:
        now = (state.mode.value, state.armed, state.link_ok)
        before = self._last_mode.get(sysid)
        if before == now:
            return
        self._last_mode[sysid] = now
        if before is None or before[0] != now[0]:
            self.on_event(t, sysid, f"mode {state.mode.value}")
        if before is None or before[1] != now[1]:
            self.on_event(t, sysid, "armed" if state.armed else "disarmed")
        if before is not None and before[2] != now[2]:
            self.on_event(t, sysid, "link restored" if state.link_ok else "link lost",
                          level="INFO" if state.link_ok else "WARN")

    def on_frames(self, origins_ned_m: Mapping[int, ArrayLike]) -> None:
        for sysid, origin in origins_ned_m.items():
            north, east, _ = np.asarray(origin, dtype=np.float64)
            self._frame_ne[sysid] = (float(north), float(east))

    def on_event(self, time_s: float, sysid: int | None, text: str, *, level: str = "INFO") -> None:
        who = "fleet" if sysid is None else f"uav{sysid}"
        t = float(time_s) if np.isfinite(time_s) else self._last_t  # before any vehicle clock: the last
        self._buffer(layout.EVENTS, "text").add(t, 1, text=[f"{who}: {text}"], level=[level])

    # ------------------------------------------------------------------ lifecycle
    def flush(self) -> None:
        """Send every buffered row now (on_tick sends each buffer about every `flush_every_ticks`)."""
        self._attach()
        self._tap_tracks.send_all(self.rec)
        self._tick_tracks.send_all(self.rec)
        for path, buf in self._buffers.items():
            buf.send(self.rec, path)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.flush()
        if self.keep_open:
            return
        finish(self.rec)
        if self.compact_path is not None and self.compact_path.is_file():
            before, after = finish_file(self.compact_path, self.blueprint)
            log.info("%s: compacted %d -> %d bytes (blueprint: .rbl beside it)", self.compact_path,
                     before, after)
