"""Rebuild a Rerun recording from a `.tlog` alone (plus, optionally, the mission's world and formation).

Works for tlogs from any tool (mavformation, MAVProxy, QGroundControl, pymavlink) and any number of
vehicles: a vehicle is any sysid that sends LOCAL_POSITION_NED or a non-GCS HEARTBEAT. It reads
vehicle tracks (LOCAL_POSITION_NED), setpoints (SET_POSITION_TARGET_LOCAL_NED, by target system),
modes and arming (HEARTBEAT changes), STATUSTEXT, commands (COMMAND_LONG/INT, as a ground station's own
tlog has them) and COMMAND_ACK, and link loss from MAVLink sequence
gaps; then writes the same entities as the live sink with `send_columns`.

Frames: every vehicle reports LOCAL_POSITION_NED from its own EKF origin (the simulator's default, and
real autopilots), so `in_mission_frame` moves each vehicle's positions and setpoints by its origin as the
tlog tells it (GPS_GLOBAL_ORIGIN, HOME_POSITION, or a GLOBAL_POSITION_INT / LOCAL_POSITION_NED pair:
`bridge.origins.frame_of`, what the flight itself used) into the mission frame (with a mission) or
into the lowest sysid's frame.

Timelines: `time` is the vehicle clock (time_boot_ms; messages without one are mapped through the
sender's receive-time -> boot-time relation, which follows a sped-up sim; vehicles that booted at
different moments are lined up on the lowest sysid's clock), `tlog_time` the receive wall clock
shared by all vehicles.
"""

from __future__ import annotations

import dataclasses
import logging
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

from mavformation.telemetry import layout, scene, signals
from mavformation.telemetry.linkloss import LOSS_WINDOW_S, SequenceGaps
from mavformation.telemetry.stream import DeferredStream
from mavformation.telemetry.tlog import read_tlog
from mavformation.telemetry.tracks import send_track

if TYPE_CHECKING:
    from mavformation.bridge.origins import Anchor
    from mavformation.bridge.telemetry import VehicleTelemetry

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
MAV_TYPE_GCS = 6
_ARMED_FLAG = 128
_POSITION_IGNORED = 0b111  # POSITION_TARGET_TYPEMASK_{X,Y,Z}_IGNORE
# what `frame_of` reads to place a vehicle's LOCAL_NED frame
_FRAME_MESSAGES = frozenset({"GPS_GLOBAL_ORIGIN", "HOME_POSITION", "GLOBAL_POSITION_INT",
                             "LOCAL_POSITION_NED"})
_SEVERITY_LEVEL = ("CRITICAL", "CRITICAL", "CRITICAL", "ERROR", "WARN", "INFO", "INFO", "DEBUG")


@dataclass(slots=True)
class _Rows:
    """Growing columns of one message kind of one vehicle (tlog seconds + values)."""

    tlog_s: list[float] = field(default_factory=list)
    values: list[tuple[float, ...]] = field(default_factory=list)

    def array(self) -> FloatArray:
        return np.asarray(self.values, dtype=np.float64).reshape(len(self.values), -1)


@dataclass(slots=True)
class TlogContents:
    """What a tlog says about each vehicle. Arrays are built by `load_tlog`.

    positions[sysid]: tlog_s (K,), columns [time_boot_s, x, y, z, vx, vy, vz] (LOCAL_NED).
    setpoints[sysid]: tlog_s (K,), columns [x, y, z] of position setpoints sent to that vehicle.
    events: (tlog_s, sysid, text, level), in file order.
    seq_received / seq_lost[sysid]: tlog_s of every message and the number lost just before it.
    frames[sysid]: the vehicle's latest origin-related messages (a `VehicleTelemetry`, as the bridge's).
    """

    positions: dict[int, _Rows] = field(default_factory=dict)
    setpoints: dict[int, _Rows] = field(default_factory=dict)
    events: list[tuple[float, int, str, str]] = field(default_factory=list)
    seq_lost: dict[int, _Rows] = field(default_factory=dict)
    frames: dict[int, VehicleTelemetry] = field(default_factory=dict)
    records: int = 0

    @property
    def sysids(self) -> list[int]:
        return sorted(set(self.positions) | {s for _, s, _, _ in self.events})


def _mode_name(autopilot: int, base_mode: int, custom_mode: int) -> str:
    from mavformation.bridge.flavour_registry import select_flavour  # noqa: PLC0415 - bridge loaded on use

    return str(select_flavour("auto", autopilot).decode_mode(base_mode, custom_mode).value)


def load_tlog(path: str | Path) -> TlogContents:
    """Read every record of `path` into per-vehicle columns."""
    from mavformation.bridge.codec import command_name, result_name  # noqa: PLC0415
    from mavformation.bridge.telemetry import VehicleTelemetry  # noqa: PLC0415

    out = TlogContents()
    gaps = SequenceGaps()
    last_heartbeat: dict[int, tuple[str, bool]] = {}
    for stamp_us, msg in read_tlog(path):
        out.records += 1
        t = stamp_us * 1e-6
        kind = msg.get_type()
        sysid = msg.get_srcSystem()
        gap = gaps.gap(sysid, msg.get_srcComponent(), msg.get_seq())
        if gap is not None:
            rows = out.seq_lost.setdefault(sysid, _Rows())
            rows.tlog_s.append(t)
            rows.values.append((float(gap),))
        if kind in _FRAME_MESSAGES:
            out.frames.setdefault(sysid, VehicleTelemetry()).update(msg, t)
        if kind == "LOCAL_POSITION_NED":
            rows = out.positions.setdefault(sysid, _Rows())
            rows.tlog_s.append(t)
            rows.values.append((msg.time_boot_ms * 1e-3, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))
        elif kind == "SET_POSITION_TARGET_LOCAL_NED" and not msg.type_mask & _POSITION_IGNORED:
            rows = out.setpoints.setdefault(msg.target_system, _Rows())
            rows.tlog_s.append(t)
            rows.values.append((msg.x, msg.y, msg.z))
        elif kind == "HEARTBEAT" and msg.type != MAV_TYPE_GCS:
            state = (_mode_name(msg.autopilot, msg.base_mode, msg.custom_mode),
                     bool(msg.base_mode & _ARMED_FLAG))
            before = last_heartbeat.get(sysid)
            if before != state:
                last_heartbeat[sysid] = state
                if before is None or before[0] != state[0]:
                    out.events.append((t, sysid, f"mode {state[0]}", "INFO"))
                if before is None or before[1] != state[1]:
                    out.events.append((t, sysid, "armed" if state[1] else "disarmed", "INFO"))
        elif kind == "STATUSTEXT":
            level = _SEVERITY_LEVEL[min(int(msg.severity), 7)]
            out.events.append((t, sysid, str(msg.text).rstrip("\x00"), level))
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):  # sent by a ground station (in its own tlog)
            out.events.append((t, msg.target_system, f"command {command_name(msg.command)} from {sysid}",
                               "INFO"))
        elif kind == "COMMAND_ACK":
            text = f"ack {command_name(msg.command)} {result_name(msg.result)}"
            out.events.append((t, sysid, text, "INFO"))
    _align_boot_clocks(out)
    return out


def _align_boot_clocks(contents: TlogContents) -> None:
    """Put every vehicle's time_boot on the lowest sysid's clock when they disagree by > BOOT_SKEW_S
    (as the live sink does with the fleet clock).

    Real vehicles are powered up at different moments, so their boot clocks differ by minutes and the
    `time` timeline would show them at unrelated instants; the receive times say how to line them up.
    Vehicles that booted together (a simulator) are left exactly as they reported.
    """
    if len(contents.positions) < 2:
        return
    ref = min(contents.positions)
    rows = contents.positions[ref]
    ref_clock = _Clock(np.asarray(rows.tlog_s), rows.array()[:, 0], 0.0)
    for sysid, rows in contents.positions.items():
        data = rows.array()
        shift = float(np.median(ref_clock(np.asarray(rows.tlog_s)) - data[:, 0]))
        if sysid != ref and abs(shift) > layout.BOOT_SKEW_S:
            log.info("sysid %d: boot clock shifted by %+.3f s onto sysid %d's", sysid, shift, ref)
            rows.values = [(boot + shift, *rest) for boot, *rest in rows.values]


def _geodetic_zero(tel: VehicleTelemetry) -> Anchor | None:
    """A geodetic point the vehicle's frame is known from (its EKF origin, home or latest fix)."""
    if tel.ekf_origin is not None:
        return tel.ekf_origin
    if tel.home is not None:
        return tel.home.lat_deg, tel.home.lon_deg, tel.home.alt_amsl_m
    glob = tel.global_position
    return None if glob is None else (glob.lat_deg, glob.lon_deg, glob.alt_amsl_m)


def vehicle_origins(contents: TlogContents, anchor: Anchor | None) -> dict[int, FloatArray]:
    """Each tracked vehicle's LOCAL_NED zero (NED m) in the tangent plane at `anchor` (the mission's),
    or, without one, relative to the lowest sysid's own zero; a vehicle whose frame the tlog does not
    tell keeps its own frame (zero), logged."""
    from mavformation.bridge.origins import frame_of  # noqa: PLC0415 - the bridge, loaded on use
    known = {s: tel for s, tel in contents.frames.items() if s in contents.positions}
    reference = next((z for s in sorted(known) if (z := _geodetic_zero(known[s])) is not None), None)
    plane = anchor if anchor is not None else reference
    origins: dict[int, FloatArray] = {}
    unknown: list[int] = []
    for sysid in sorted(contents.positions):
        frame = frame_of(known[sysid], plane) if sysid in known and plane is not None else None
        if frame is None:
            unknown.append(sysid)
        origins[sysid] = np.zeros(3) if frame is None else frame.origin_ned_m
    if unknown:  # a warning when the others are placed: these may then be drawn off by their origins
        log.log(logging.WARNING if len(unknown) < len(origins) else logging.INFO,
                "sysids %s: the tlog does not say where their LOCAL_NED frames are (no GPS_GLOBAL_ORIGIN, "
                "HOME_POSITION or position fix): replayed in their own frames",
                ", ".join(map(str, unknown)))
    if anchor is None and origins:  # the lowest sysid's frame is the one drawn
        zero = origins[min(origins)].copy()
        origins = {s: o - zero for s, o in origins.items()}
    return origins


def in_mission_frame(contents: TlogContents, anchor: Anchor | None) -> TlogContents:
    """`contents` with every vehicle's positions and position setpoints moved by its origin
    (`vehicle_origins`): the fleet drawn where it flew, whatever frame each vehicle reported in."""
    origins = vehicle_origins(contents, anchor)

    def moved(rows: _Rows, origin: FloatArray, first: int) -> _Rows:
        data = rows.array().copy()
        data[:, first:first + 3] += origin
        return _Rows(list(rows.tlog_s), [tuple(map(float, row)) for row in data])

    zero = np.zeros(3)
    return dataclasses.replace(
        contents,
        positions={s: moved(r, origins.get(s, zero), 1) for s, r in contents.positions.items()},
        setpoints={s: moved(r, origins.get(s, zero), 0) for s, r in contents.setpoints.items()})


class _Clock:
    """Receive time -> vehicle time for one sysid, from its LOCAL_POSITION_NED pairs."""

    def __init__(self, tlog_s: FloatArray, boot_s: FloatArray | None, fallback_origin_s: float) -> None:
        self.tlog_s, self.boot_s, self.origin = tlog_s, boot_s, fallback_origin_s

    def __call__(self, t: FloatArray) -> FloatArray:
        t = np.asarray(t, dtype=np.float64)
        if self.boot_s is None or self.boot_s.size == 0:
            return np.asarray(t - self.origin, dtype=np.float64)
        inside = np.interp(t, self.tlog_s, self.boot_s)
        # outside the track: keep the offset of the nearest end
        before = self.boot_s[0] + (t - self.tlog_s[0])
        after = self.boot_s[-1] + (t - self.tlog_s[-1])
        return np.asarray(np.where(t < self.tlog_s[0], before, np.where(t > self.tlog_s[-1], after, inside)))


@dataclass(frozen=True, slots=True)
class FormationContext:
    """What the mission adds: the world, start/goal, and the formation (in formation order)."""

    world: Any = None
    start_xy_m: FloatArray | None = None
    goal_xy_m: FloatArray | None = None
    inflation_m: float = 0.0
    sysids: tuple[int, ...] = ()
    leader_sysids: tuple[int, ...] = ()
    edges: tuple[tuple[int, int], ...] = ()  # sysid pairs
    graph: Any = None  # FormationGraph (gain, shape.leaders/followers)
    offsets_m: FloatArray | None = None  # (N, 2) body offsets b_i, for the affine shape fit
    vehicle_radius_m: float = 0.0
    anchor: Anchor | None = None  # the mission frame's geodetic zero (`vehicles.home`)
    # the plan, rebuilt from the mission (deterministic from mission + seed + settings): PlanResult,
    # PathTape, pruned waypoints and the Maneuver (the footprint and the planned profile)
    plan: Any = None
    tape: Any = None
    pruned_xy_m: FloatArray | None = None
    maneuver: Any = None


def _times(vehicle_s: FloatArray, tlog_s: FloatArray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn(layout.TIME, duration=np.asarray(vehicle_s, dtype=np.float64)),
            rr.TimeColumn("tlog_time", timestamp=np.asarray(np.round(tlog_s * 1e6), dtype="datetime64[us]"))]


def _send_scalars(rec: rr.RecordingStream, path: str, index: list[rr.TimeColumn], rows: FloatArray) -> None:
    rows = np.asarray(rows, dtype=np.float64).reshape(rows.shape[0], -1)
    columns = rr.Scalars.columns(scalars=rows.ravel()).partition([rows.shape[1]] * rows.shape[0])
    rec.send_columns(path, indexes=index, columns=columns)


def _zero_order_hold(t_query: FloatArray, t_rows: FloatArray, rows: FloatArray) -> FloatArray:
    k = np.searchsorted(t_rows, t_query, side="right") - 1
    out = rows[np.clip(k, 0, len(t_rows) - 1)].astype(np.float64)
    out[k < 0] = np.nan
    return out


def fitted_bounds(contents: TlogContents) -> tuple[float, float, float, float] | None:
    """(xmin, xmax, ymin, ymax) around every tracked position (core frame), padded so no vehicle sits
    on the view's edge; None without positions."""
    if not contents.positions:
        return None
    xy = np.concatenate([rows.array()[:, [2, 1]] for rows in contents.positions.values()])
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = 0.1 * float(np.max(hi - lo)) + 5.0
    return float(lo[0] - pad), float(hi[0] + pad), float(lo[1] - pad), float(hi[1] + pad)


def replay_blueprint(contents: TlogContents, context: FormationContext | None = None) -> rrb.Blueprint:
    """The live layout for this tlog: the mission's world framed, else a view fitted to the data."""
    ctx = context or FormationContext()
    bounds = scene.bounds_tuple(ctx.world) if ctx.world is not None else fitted_bounds(contents)
    theta = getattr(ctx.maneuver, "theta_rad", None)
    theta_deg = float(np.max(np.abs(np.degrees(theta)))) if theta is not None and np.size(theta) else 0.0
    return layout.make_blueprint(_vehicles(contents, ctx), bounds=bounds,
                                 theta_deg=theta_deg)


def replay(contents: TlogContents, rec: rr.RecordingStream, context: FormationContext | None = None, *,
           rate_hz: float = 20.0, blueprint: rrb.Blueprint | None = None) -> dict[str, int]:
    """Write `contents` to `rec` (columnar), its blueprint first (`replay_blueprint` by default).
    Returns counts of what was written, per kind."""
    ctx = context or FormationContext()
    bp = blueprint if blueprint is not None else replay_blueprint(contents, ctx)
    if isinstance(rec, DeferredStream):
        rec.attach(bp)
    else:
        rec.send_blueprint(bp, make_active=False, make_default=True)
    rec.set_log_time_enabled(False)
    vehicles = _vehicles(contents, ctx)
    scene.log_series_styles(rec)
    scene.log_vehicle_styles(rec, vehicles, ctx.leader_sysids)
    if ctx.world is not None:
        scene.log_world(rec, ctx.world, ctx.start_xy_m if ctx.start_xy_m is not None else np.zeros(2),
                        ctx.goal_xy_m if ctx.goal_xy_m is not None else np.zeros(2), ctx.inflation_m)
    if ctx.plan is not None:
        scene.log_plan(rec, ctx.plan, ctx.tape, pruned_xy_m=ctx.pruned_xy_m)
    if ctx.maneuver is not None:
        scene.log_maneuver(rec, ctx.maneuver)
    counts = {"positions": 0, "setpoints": 0, "events": 0}
    for sysid, rows in contents.positions.items():
        data, tlog_s = rows.array(), np.asarray(rows.tlog_s)
        send_track(rec, sysid, data[:, [0, 2, 1, 5, 4]],  # NED -> core frame (east, north)
                   extra_index=_times(data[:, 0], tlog_s)[1:])
        counts["positions"] += len(tlog_s)
    for sysid, rows in contents.setpoints.items():
        tlog_s = np.asarray(rows.tlog_s)
        index = _times(_clock(contents, sysid)(tlog_s), tlog_s)
        rec.send_columns(layout.vehicle_path(sysid, "setpoint"), indexes=index,
                         columns=rr.Points2D.columns(positions=rows.array()[:, [1, 0]]))
        counts["setpoints"] += len(tlog_s)
    if contents.events:
        t_ev = np.array([e[0] for e in contents.events])
        clocks = {s: _clock(contents, s) for s in {e[1] for e in contents.events}}
        vt = np.array([clocks[s](np.array([t]))[0] for t, s, _, _ in contents.events])
        rec.send_columns(layout.EVENTS, indexes=_times(vt, t_ev), columns=rr.TextLog.columns(
            text=[f"uav{s}: {text}" for _, s, text, _ in contents.events],
            level=[lvl for _, _, _, lvl in contents.events]))
        counts["events"] = len(contents.events)
    counts["grid"] = _replay_signals(contents, rec, ctx, vehicles=vehicles, rate_hz=rate_hz)
    return counts


@dataclass(frozen=True, slots=True)
class Samples:
    """Vehicle tracks resampled on a common receive-time grid: at each grid time the latest position
    and setpoint received by then (a zero-order hold: what the ground station's controller saw, so the
    recomputed signals match the live ones): tlog_s / time_s (T,), positions / setpoints (T, N, 2) core
    frame in `sysids` order (NaN where a vehicle had no setpoint yet). `complete`: every formation
    vehicle is tracked."""

    tlog_s: FloatArray
    time_s: FloatArray
    sysids: tuple[int, ...]
    positions_xy_m: FloatArray
    setpoints_xy_m: FloatArray
    complete: bool


def _clock(contents: TlogContents, sysid: int) -> _Clock:
    t_first = min((r.tlog_s[0] for r in contents.positions.values()), default=0.0)
    rows = contents.positions.get(sysid)
    if rows is None:
        return _Clock(np.zeros(0), None, t_first)
    return _Clock(np.asarray(rows.tlog_s), rows.array()[:, 0], t_first)


def sample_tracks(contents: TlogContents, vehicles: Sequence[int], rate_hz: float) -> Samples | None:
    """Sample the tracked `vehicles` over the span where all of them have positions: at the control
    ticks when the tlog has them (the send times of the setpoints to the first vehicle, as a ground
    station logs its own traffic), else on a `rate_hz` grid."""
    tracked = tuple(s for s in vehicles if s in contents.positions)
    if not tracked:
        return None
    starts = [contents.positions[s].tlog_s[0] for s in tracked]
    ends = [contents.positions[s].tlog_s[-1] for s in tracked]
    if max(starts) >= min(ends):
        return None
    ticks = contents.setpoints.get(tracked[0])
    grid = np.arange(max(starts), min(ends), 1.0 / rate_hz)
    # a tick's setpoints go out one vehicle after another: look this far past the first one's send time
    same_tick_s = 0.0
    if ticks is not None:
        sent = np.unique(np.asarray(ticks.tlog_s))
        sent = sent[sent >= max(starts)]  # after a track ends the controller still holds its last state
        if sent.size >= 2:
            grid, same_tick_s = sent, 0.25 * float(np.min(np.diff(sent)))
    pos, sps = [], []
    for s in tracked:
        t_rows, rows = np.asarray(contents.positions[s].tlog_s), contents.positions[s].array()
        pos.append(_zero_order_hold(grid, t_rows, rows[:, [2, 1]]))  # east, north
        sp = contents.setpoints.get(s)
        sps.append(_zero_order_hold(grid + same_tick_s, np.asarray(sp.tlog_s), sp.array()[:, [1, 0]])
                   if sp is not None
                   else np.full((grid.size, 2), np.nan))
    return Samples(tlog_s=grid, time_s=_clock(contents, tracked[0])(grid), sysids=tracked,
                   positions_xy_m=np.stack(pos, axis=1), setpoints_xy_m=np.stack(sps, axis=1),
                   complete=len(tracked) == len(vehicles))


def recompute_signals(samples: Samples, ctx: FormationContext) -> dict[str, FloatArray]:
    """The live sink's signals from telemetry: separation always; clearances with a world; δpf and
    the flown θ, s⊥, s∥, sc when the formation is known and every vehicle is tracked."""
    full = samples.complete and ctx.graph is not None
    leader_sp = None
    if full:
        leader_sp = samples.setpoints_xy_m[:, list(ctx.graph.shape.leaders)]
        if np.isnan(leader_sp).all():
            leader_sp = None
    values = signals.compute_signals(samples.positions_xy_m, world=ctx.world,
                                     graph=ctx.graph if full else None,
                                     vehicle_radius_m=ctx.vehicle_radius_m, leader_setpoints_m=leader_sp)
    if samples.complete and ctx.offsets_m is not None:
        values.update(signals.affine_shape(samples.positions_xy_m, ctx.offsets_m))
    return values


def _vehicles(contents: TlogContents, ctx: FormationContext) -> list[int]:
    """The vehicles a replay draws: the mission's, else every one with positions in the tlog."""
    return list(ctx.sysids) or sorted(contents.positions)


def safety_figures(contents: TlogContents, ctx: FormationContext, rate_hz: float) -> str | None:
    """One line of what the tlog's positions say: the closest pair, with a mission the least clearance and
    δpf, on the samples the replay draws (the control ticks the tlog logged, else a `rate_hz` grid)."""
    samples = sample_tracks(contents, _vehicles(contents, ctx), rate_hz)
    if samples is None or len(samples.sysids) < 2:
        return None
    values = recompute_signals(samples, ctx)
    sep = values["min_separation_m"]
    k = int(np.nanargmin(sep))
    parts = [f"closest pair {sep[k]:.2f} m at t = {samples.time_s[k]:.1f} s"]
    if "clearance_closest_m" in values:
        clear = values["clearance_closest_m"]
        k = int(np.nanargmin(clear))
        parts.append(f"least clearance {clear[k]:.2f} m at t = {samples.time_s[k]:.1f} s")
    streamed = np.isfinite(samples.setpoints_xy_m).all(axis=(1, 2))  # the formation flown, not take-off
    if "dpf_actual" in values and streamed.any():
        dpf = values["dpf_actual"][streamed]
        parts.append(f"δpf max {np.nanmax(dpf):.2f} m, mean {np.nanmean(dpf):.2f} m while setpoints "
                     "streamed (the assembly included)")
    return f"from the tlog ({samples.tlog_s.size} samples): " + "; ".join(parts)


def _replay_signals(contents: TlogContents, rec: rr.RecordingStream, ctx: FormationContext, *,
                    vehicles: Sequence[int], rate_hz: float) -> int:
    samples = sample_tracks(contents, vehicles, rate_hz)
    if samples is None:
        return 0
    grid, pos = samples.tlog_s, samples.positions_xy_m
    index = _times(samples.time_s, grid)
    values = recompute_signals(samples, ctx)
    if "theta_rad" in values:
        values["theta_deg"] = np.degrees(values.pop("theta_rad"))
    for path, names in layout.SERIES.items():
        if any(n in values for n in names):
            cols = np.stack([values.get(n, np.full(grid.size, np.nan)) for n in names], axis=1)
            _send_scalars(rec, path, index, cols)
    received = {s: np.asarray(contents.positions[s].tlog_s) for s in samples.sysids}
    age = np.stack([grid - _zero_order_hold(grid, received[s], received[s]) if s in received
                    else np.full(grid.size, np.nan) for s in vehicles], axis=1)
    _send_scalars(rec, layout.LINK_AGE, index, age)
    loss = np.stack([_loss(contents, s, grid) for s in vehicles], axis=1)
    _send_scalars(rec, layout.LINK_LOSS, index, loss)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows (no vehicle known yet) stay NaN
        _send_scalars(rec, layout.LINK_WORST, index, np.c_[np.nanmax(age, axis=1), np.nanmax(loss, axis=1)])
    targets = samples.setpoints_xy_m  # what the controller commanded: the formation targets p_i*
    has_target: NDArray[np.bool_] = np.asarray(np.isfinite(targets).all(axis=2))
    if has_target.any():
        rows = [targets[k][has_target[k]] for k in range(grid.size)]
        ids = np.concatenate([np.asarray(samples.sysids)[has_target[k]] for k in range(grid.size)])
        rec.send_columns(f"{layout.FORMATION}/targets", indexes=index, columns=rr.Points2D.columns(
            positions=np.concatenate(rows), class_ids=ids).partition([len(r) for r in rows]))
    edges = [(a, b) for a, b in ctx.edges if a in received and b in received]
    if edges:
        col = {s: k for k, s in enumerate(samples.sysids)}
        strips = np.stack([np.stack([pos[:, col[a]], pos[:, col[b]]], axis=1) for a, b in edges], axis=1)
        rec.send_columns(f"{layout.FORMATION}/edges", indexes=index,
                         columns=rr.LineStrips2D.columns(strips=strips.reshape(-1, 2, 2).astype(np.float32))
                         .partition([len(edges)] * grid.size))
    return int(grid.size)


def _loss(contents: TlogContents, sysid: int, grid: FloatArray) -> FloatArray:
    """Fraction of messages lost in the LOSS_WINDOW_S before each grid time (sequence-gap estimate)."""
    rows = contents.seq_lost.get(sysid)
    if rows is None or not rows.tlog_s:
        return np.full(grid.size, np.nan)
    t = np.asarray(rows.tlog_s)
    lost = np.concatenate([[0.0], np.cumsum(rows.array()[:, 0])])
    got = np.arange(t.size + 1, dtype=np.float64)
    hi = np.searchsorted(t, grid, side="right")
    lo = np.searchsorted(t, grid - LOSS_WINDOW_S, side="right")
    d_lost, d_got = np.maximum(lost[hi] - lost[lo], 0.0), got[hi] - got[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(np.where(d_lost + d_got > 0, d_lost / (d_lost + d_got), np.nan))
