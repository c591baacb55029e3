"""The paper's figures and a short markdown summary of one run directory (matplotlib, optional extra).

Inputs (see `rundir.py`): `timeseries.csv` and `scene.json` when the runtime wrote them; otherwise the
tracks and signals are rebuilt from `flight.tlog` (with a `FormationContext` for δpf and the shape).
`summary.json`, when present, is quoted in the markdown. Outputs in the run directory:
`map.png` (obstacles, inflated outlines, tape, raw path, trajectories, formation snapshots),
`signals.png` (δpf, scale, rotation, nearest distances, stacked like Fig. 7/9) and `report.md`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mavformation.errors import MavformationError
from mavformation.telemetry import layout
from mavformation.telemetry.replay import FormationContext, load_tlog, recompute_signals, sample_tracks
from mavformation.telemetry.rundir import (
    SCENE_FILE,
    TIMESERIES_FILE,
    Timeseries,
    read_scene,
    read_timeseries,
    world_scene,
)
from mavformation.telemetry.scene import inflated_outline

FloatArray = NDArray[np.float64]
SNAPSHOTS = 6
SETTLE_S = 10.0  # docs/algorithms.md §7: statistics also over the non-initial phase t > 10 s


def _pyplot() -> Any:
    try:
        import matplotlib  # noqa: PLC0415 - optional extra

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415
    except ImportError:
        raise MavformationError("report: matplotlib is not installed; "
                                "pip install 'mavformation[report]'") from None
    return plt


def timeseries_from_tlog(tlog: Path, context: FormationContext | None, rate_hz: float = 20.0) -> Timeseries:
    """The same columns as `timeseries.csv`, recomputed from a tlog."""
    ctx = context or FormationContext()
    contents = load_tlog(tlog)
    vehicles = list(ctx.sysids) or sorted(contents.positions)
    samples = sample_tracks(contents, vehicles, rate_hz)
    if samples is None:
        raise MavformationError(f"report: {tlog} has no overlapping LOCAL_POSITION_NED tracks to plot")
    return Timeseries(t_s=samples.time_s, sysids=samples.sysids, positions_xy_m=samples.positions_xy_m,
                      setpoints_xy_m=samples.setpoints_xy_m, signals=recompute_signals(samples, ctx))


def scene_from_context(context: FormationContext | None) -> dict[str, Any]:
    """What `scene.json` would hold, from a mission's context (for a run directory without one)."""
    if context is None or context.world is None:
        return {}
    scene = world_scene(context.world, context.start_xy_m, context.goal_xy_m, context.inflation_m)
    scene.update(sysids=list(context.sysids), leaders=list(context.leader_sysids),
                 edges=[list(e) for e in context.edges])
    return scene


def _color(sysid: int) -> tuple[float, float, float]:
    r, g, b = layout.vehicle_color(sysid)
    return (r / 255, g / 255, b / 255)


def plot_map(plt: Any, scene: dict[str, Any], ts: Timeseries, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(8, 8))
    inflation = float(scene.get("inflation_m", 0.0))
    for x, y, r in scene.get("circles", []):
        ax.add_patch(plt.Circle((x, y), r, color=(0.78, 0.27, 0.27)))
        if inflation > 0:
            ax.add_patch(plt.Circle((x, y), r + inflation, fill=False, ls=":", color=(0.78, 0.27, 0.27, 0.5)))
    for poly in scene.get("polygons", []):
        ax.add_patch(plt.Polygon(poly, closed=True, color=(0.78, 0.27, 0.27)))
        if inflation > 0:
            outline = inflated_outline(poly, inflation)
            ax.plot(outline[:, 0], outline[:, 1], ":", color=(0.78, 0.27, 0.27, 0.5), lw=0.8)
    if "raw_path_xy_m" in scene:
        raw = np.asarray(scene["raw_path_xy_m"])
        ax.plot(raw[:, 0], raw[:, 1], "--", color="0.55", lw=1, label="raw path")
    if "tape_xy_m" in scene:
        tape = np.asarray(scene["tape_xy_m"])
        ax.plot(tape[:, 0], tape[:, 1], color="0.15", lw=2.5, alpha=0.5, label="tape", zorder=1)
    leaders = set(scene.get("leaders", []))
    for k, sysid in enumerate(ts.sysids):
        xy = ts.positions_xy_m[:, k]
        ax.plot(xy[:, 0], xy[:, 1], color=_color(sysid), lw=1.6 if sysid in leaders else 1.0,
                label=f"uav{sysid}" + (" (leader)" if sysid in leaders else ""))
    col = {s: k for k, s in enumerate(ts.sysids)}
    edges = [(a, b) for a, b in scene.get("edges", []) if a in col and b in col]
    for i in np.linspace(0, ts.t_s.size - 1, SNAPSHOTS).astype(int):
        p = ts.positions_xy_m[i]
        for a, b in edges:
            ax.plot([p[col[a], 0], p[col[b], 0]], [p[col[a], 1], p[col[b], 1]], color="0.25", lw=0.7)
        ax.scatter(p[:, 0], p[:, 1], s=14, c=[_color(s) for s in ts.sysids], zorder=3)
    for key, marker, label in (("start_xy_m", "o", "start"), ("goal_xy_m", "*", "goal")):
        if key in scene:
            ax.plot(*scene[key], marker, color="k", ms=10, label=label)
    if "bounds" in scene:
        xmin, xmax, ymin, ymax = scene["bounds"]
        ax.set_xlim(xmin, xmax)
        ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.legend(loc="best", fontsize=7)
    ax.set_title("Trajectories and formation snapshots")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_signals(plt: Any, ts: Timeseries, path: Path) -> None:
    panels = (("δpf [m]", (("dpf_actual", "δpf actual"), ("dpf_cmd", "δpf commanded"))),
              ("scale", (("s_perp", "s⊥"), ("s_par", "s∥"), ("sc", "sc"))),
              ("θ [deg]", (("theta_rad", "θ"),)),
              ("distance [m]", (("clearance_centroid_m", "centroid to obstacle"),
                                ("clearance_closest_m", "closest vehicle to obstacle"),
                                ("min_separation_m", "min separation"))))
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 9), sharex=True)
    for ax, (ylabel, series) in zip(axes, panels, strict=True):
        for name, label in series:
            values = ts.signals.get(name)
            if values is None or np.all(np.isnan(values)):
                continue
            shown = np.isfinite(values)  # a runtime may compute some signals on fewer ticks
            y = np.degrees(values[shown]) if name == "theta_rad" else values[shown]
            ax.plot(ts.t_s[shown], y, label=label, lw=1.2)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(loc="best", fontsize=7)
    axes[-1].set_xlabel("vehicle time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _stat(values: FloatArray | None, fn: Any, mask: NDArray[np.bool_] | None = None) -> str:
    if values is None:
        return "—"
    v = values if mask is None else values[mask]
    v = v[np.isfinite(v)]
    return f"{float(fn(v)):.3f}" if v.size else "—"


def _max_mean(values: FloatArray | None, mask: NDArray[np.bool_] | None = None) -> str:
    return f"{_stat(values, np.max, mask)} / {_stat(values, np.mean, mask)}"


# summary.json keys of the numbers the table shows when the flight's own summary is there
SUMMARY_METRICS: tuple[tuple[str, str], ...] = (
    ("max_dpf_m", f"max δpf actual, t > {SETTLE_S:.0f} s into the maneuver [m]"),
    ("mean_dpf_m", f"mean δpf actual, t > {SETTLE_S:.0f} s into the maneuver [m]"),
    ("max_dpf_all_m", "max δpf actual, whole flight [m]"),
    ("min_clearance_m", "min clearance, closest vehicle disk [m]"),
    ("min_separation_m", "min separation [m]"),
)


def _metric_rows(ts: Timeseries, summary: dict[str, Any] | None) -> list[str]:
    """The metrics table from one source: the flight's summary.json when it has the numbers (every
    control tick, every reported position), else recomputed from the curves."""
    if summary is not None and any(summary.get(key) is not None for key, _ in SUMMARY_METRICS):
        return [f"| {label} | {'—' if summary.get(key) is None else f'{float(summary[key]):.3f}'} |"
                for key, label in SUMMARY_METRICS]
    late = ts.t_s - ts.t_s[0] > SETTLE_S
    sig = ts.signals.get
    return [f"| max / mean δpf actual [m] | {_max_mean(sig('dpf_actual'))} |",
            f"| max / mean δpf actual, t > {SETTLE_S:.0f} s [m] | {_max_mean(sig('dpf_actual'), late)} |",
            f"| max / mean δpf commanded [m] | {_max_mean(sig('dpf_cmd'))} |",
            f"| min s⊥ / min sc | {_stat(sig('s_perp'), np.min)} / {_stat(sig('sc'), np.min)} |",
            f"| min clearance, centroid [m] | {_stat(sig('clearance_centroid_m'), np.min)} |",
            f"| min clearance, closest vehicle disk [m] | {_stat(sig('clearance_closest_m'), np.min)} |",
            f"| min separation [m] | {_stat(sig('min_separation_m'), np.min)} |"]


def summary_markdown(run_dir: Path, ts: Timeseries, source: str) -> str:
    summary_path = run_dir / "summary.json"
    summary = json.loads(summary_path.read_text(encoding="utf-8")) if summary_path.is_file() else None
    numbers_from = "summary.json" if summary is not None and any(
        summary.get(key) is not None for key, _ in SUMMARY_METRICS) else source
    lines = [f"# Flight report: {run_dir.name}", "",
             f"Curves from {source}; {len(ts.sysids)} vehicles ({', '.join(f'uav{s}' for s in ts.sysids)}); "
             f"{ts.t_s[-1] - ts.t_s[0]:.1f} s of vehicle time, {ts.t_s.size} samples. "
             f"Numbers from {numbers_from}.", "",
             "| metric | value |", "|---|---|", *_metric_rows(ts, summary), ""]
    if summary is not None:
        shown = {key for key, _ in SUMMARY_METRICS}
        lines += ["## summary.json", "", "| key | value |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in summary.items()
                  if isinstance(v, str | int | float | bool) and k not in shown]
        lines.append("")
    lines += ["![map](map.png)", "", "![signals](signals.png)", ""]
    return "\n".join(lines)


def write_report(run_dir: str | Path, *, context: FormationContext | None = None) -> list[Path]:
    """Write map.png, signals.png and report.md into `run_dir`; returns their paths."""
    run = Path(run_dir)
    if not run.is_dir():
        raise MavformationError(f"report: {run} is not a directory")
    plt = _pyplot()
    csv_path, tlog = run / TIMESERIES_FILE, run / "flight.tlog"
    if csv_path.is_file():
        try:
            ts, source = read_timeseries(csv_path), TIMESERIES_FILE
        except ValueError as exc:
            raise MavformationError(f"report: {exc}") from None
    elif tlog.is_file():
        ts, source = timeseries_from_tlog(tlog, context), "flight.tlog"
    else:
        raise MavformationError(f"report: {run} has neither {TIMESERIES_FILE} nor flight.tlog")
    if ts.t_s.size == 0 or not math.isfinite(float(ts.t_s[0])):
        raise MavformationError(f"report: {source} in {run} has no samples")
    scene = read_scene(run / SCENE_FILE) if (run / SCENE_FILE).is_file() else scene_from_context(context)
    outputs = [run / "map.png", run / "signals.png", run / "report.md"]
    plot_map(plt, scene, ts, outputs[0])
    plot_signals(plt, ts, outputs[1])
    outputs[2].write_text(summary_markdown(run, ts, source), encoding="utf-8")
    return outputs
