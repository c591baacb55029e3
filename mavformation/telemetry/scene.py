"""Static parts of a recording: the world, the plan and the offline shape profile.

Shared by the live sink and the tlog replay. Inputs are duck-typed on the core types' attribute names
(`World.bounds`/`.obstacles`, `Circle.center_xy_m`/`.radius_m`, `Polygon.vertices_xy_m`,
`PlanResult.path_xy_m`/`.trees`, `TreeTrace.edges_xy_m()`), so telemetry never constrains how the
core builds them. Everything is in the core frame (x east, y north).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import rerun as rr
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull

from mavformation.tape import PathTape
from mavformation.telemetry import layout

FloatArray = NDArray[np.float64]
_CIRCLE_SAMPLES = 24
FOOTPRINT_SPACING_M = 2.0  # one certified footprint outline per this much arc length


@dataclass(frozen=True, slots=True)
class Strips:
    """Static lines drawn alike: the entity a recording logs them to, their radius, and their colour
    (`class_ids` of the annotation context, one for all or one per strip, or an explicit `color`)."""

    path: str
    strips: list[FloatArray]
    radius_m: float
    class_ids: int | list[int] | None = None
    color: tuple[int, int, int] | None = None

    def log(self, rec: rr.RecordingStream) -> None:
        rec.log(self.path, rr.LineStrips2D(self.strips, radii=self.radius_m, class_ids=self.class_ids,
                                           colors=None if self.color is None else [self.color],
                                           show_labels=False), static=True)

    def colors(self) -> list[tuple[int, int, int, int]]:
        """One RGBA colour per strip, as the viewer draws it."""
        if self.color is not None:
            return [(*self.color, 255)] * len(self.strips)
        ids = self.class_ids if isinstance(self.class_ids, list) else [self.class_ids] * len(self.strips)
        return [layout.class_color(k) if k is not None else (255, 255, 255, 255) for k in ids]


def merged(parts: Iterable[Strips]) -> rr.LineStrips2D:
    """`parts` as one entity's strips, each with its part's radius and colour (no class ids: their
    colours would be overridden anyway)."""
    parts = [p for p in parts if p.strips]
    return rr.LineStrips2D([s for p in parts for s in p.strips],
                           radii=[p.radius_m for p in parts for _ in p.strips],
                           colors=[c for p in parts for c in p.colors()], show_labels=False)


def _xy(value: ArrayLike) -> FloatArray:
    return np.asarray(value, dtype=np.float64).reshape(-1, 2)


def closed(vertices: ArrayLike) -> FloatArray:
    """A polygon outline as a closed strip (first vertex repeated)."""
    v = _xy(vertices)
    return np.vstack([v, v[:1]])


def bounds_tuple(world: Any) -> tuple[float, float, float, float]:
    b = world.bounds
    return float(b.xmin), float(b.xmax), float(b.ymin), float(b.ymax)


def inflated_outline(vertices: ArrayLike, radius_m: float) -> FloatArray:
    """Outline of a polygon grown by `radius_m`, for display only.

    The convex hull of the vertex disks is exact for convex polygons (rectangles, the scenario walls)
    and a slight over-approximation for concave ones, which is acceptable for a faint overlay.
    """
    v = _xy(vertices)
    angles = np.linspace(0.0, 2.0 * np.pi, _CIRCLE_SAMPLES, endpoint=False)
    ring = radius_m * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    cloud = (v[:, None, :] + ring[None, :, :]).reshape(-1, 2)
    hull = ConvexHull(cloud)
    return closed(cloud[hull.vertices])


def split_obstacles(world: Any) -> tuple[list[tuple[FloatArray, float]], list[FloatArray]]:
    """(circles as (centre, radius), polygons as (M, 2) vertex arrays)."""
    circles: list[tuple[FloatArray, float]] = []
    polygons: list[FloatArray] = []
    for obstacle in world.obstacles:
        if hasattr(obstacle, "radius_m"):
            circles.append((np.asarray(obstacle.center_xy_m, dtype=np.float64), float(obstacle.radius_m)))
        else:
            polygons.append(_xy(obstacle.vertices_xy_m))
    return circles, polygons


def circle_outline(center_xy_m: ArrayLike, radius_m: float) -> FloatArray:
    angles = np.linspace(0.0, 2.0 * np.pi, 2 * _CIRCLE_SAMPLES + 1)
    return _xy(center_xy_m) + radius_m * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def world_strips(world: Any, *, circles: bool = False) -> list[Strips]:
    """The bounds and the polygon obstacles as strips; with `circles` the circle obstacles too, as
    outlines (`log_world` logs those as `Ellipses2D`)."""
    xmin, xmax, ymin, ymax = bounds_tuple(world)
    box = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]])
    parts = [Strips("world/bounds", [closed(box)], 0.15, layout.BOUNDS_CLASS)]
    round_ones, polygons = split_obstacles(world)
    if circles and round_ones:
        parts.append(Strips(f"{layout.OBSTACLES}/circles", [circle_outline(c, r) for c, r in round_ones], 0.2,
                            layout.OBSTACLE_CLASS))
    if polygons:
        parts.append(Strips(f"{layout.OBSTACLES}/polygons", [closed(p) for p in polygons], 0.2,
                            layout.OBSTACLE_CLASS))
    return parts


def log_world(rec: rr.RecordingStream, world: Any, start_xy_m: ArrayLike, goal_xy_m: ArrayLike,
              inflation_m: float = 0.0) -> None:
    """Bounds, obstacles (and their inflated outlines), start and goal — all static."""
    rec.log(layout.WORLD, rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
    for part in world_strips(world):
        part.log(rec)
    circles, polygons = split_obstacles(world)
    # Ellipses2D labels ignore the parent flip (they would be drawn mirrored): no labels on them
    if circles:
        centers = np.array([c for c, _ in circles])
        radii = np.array([r for _, r in circles])
        rec.log(f"{layout.OBSTACLES}/circles",
                rr.Ellipses2D(centers=centers, half_sizes=np.c_[radii, radii], line_radii=0.2,
                              class_ids=layout.OBSTACLE_CLASS, show_labels=False), static=True)
        if inflation_m > 0.0:
            grown = radii + inflation_m
            rec.log(f"{layout.OBSTACLES_INFLATED}/circles",
                    rr.Ellipses2D(centers=centers, half_sizes=np.c_[grown, grown], line_radii=0.08,
                                  class_ids=layout.INFLATED_CLASS, show_labels=False), static=True)
    if polygons and inflation_m > 0.0:
        rec.log(f"{layout.OBSTACLES_INFLATED}/polygons",
                rr.LineStrips2D([inflated_outline(p, inflation_m) for p in polygons], radii=0.08,
                                class_ids=layout.INFLATED_CLASS, show_labels=False), static=True)
    log_start_goal(rec, start_xy_m, goal_xy_m)


def log_start_goal(rec: rr.RecordingStream, start_xy_m: ArrayLike, goal_xy_m: ArrayLike) -> None:
    rec.log("world/start_goal", rr.Points2D(np.vstack([_xy(start_xy_m), _xy(goal_xy_m)]), radii=0.8,
                                            labels=["start", "goal"], colors=[(90, 220, 90), (250, 210, 60)],
                                            show_labels=True), static=True)


def log_plan(rec: rr.RecordingStream, plan: Any, tape: PathTape | None, *,
             pruned_xy_m: ArrayLike | None = None,
             footprint_xy_m: Sequence[ArrayLike] | None = None, trees: bool = True) -> None:
    """Both RRT trees (if traced and `trees`), raw / pruned / smoothed paths and the footprint envelope.

    Logged temporal-less but not static, so a re-plan replaces them (a Clear first removes a tree
    the new plan does not have).
    """
    rec.log(layout.PLAN, rr.Clear(recursive=True), static=True)
    traced = tuple(getattr(plan, "trees", ()) or ()) if trees else ()
    for name, cls, tree in zip(("tree_start", "tree_goal"),
                               (layout.TREE_START_CLASS, layout.TREE_GOAL_CLASS), traced, strict=False):
        edges = np.asarray(tree.edges_xy_m(), dtype=np.float32)  # (E, 2, 2): one 2-point strip per edge
        if edges.size:
            rec.log(f"{layout.PLAN}/{name}", rr.LineStrips2D(edges, radii=0.05, class_ids=cls,
                                                             show_labels=False), static=True)
    for part in plan_strips(plan, tape, pruned_xy_m=pruned_xy_m, footprint_xy_m=footprint_xy_m):
        part.log(rec)


def plan_strips(plan: Any, tape: PathTape | None, *, pruned_xy_m: ArrayLike | None = None,
                footprint_xy_m: Sequence[ArrayLike] | None = None) -> list[Strips]:
    """The raw, pruned and smoothed (tape) paths and the footprint envelope, those that exist."""
    parts = []
    raw = _xy(getattr(plan, "path_xy_m", np.empty((0, 2))))
    if raw.shape[0] >= 2:
        parts.append(Strips(f"{layout.PLAN}/raw", [raw], 0.1, color=(255, 140, 60)))
    if pruned_xy_m is not None and _xy(pruned_xy_m).shape[0] >= 2:
        parts.append(Strips(f"{layout.PLAN}/pruned", [_xy(pruned_xy_m)], 0.1, color=(200, 200, 255)))
    if tape is not None:
        parts.append(Strips(f"{layout.PLAN}/tape", [_xy(tape.xy_m)], 0.15, layout.PLAN_CLASS))
    if footprint_xy_m:
        parts.append(Strips(f"{layout.PLAN}/footprint", [closed(p) for p in footprint_xy_m], 0.04,
                            layout.FOOTPRINT_CLASS))
    return parts


def assembly_strips(tracks_xy_m: Mapping[int, ArrayLike]) -> Strips:
    """The planned assembly: one line per vehicle (its sysid's colour) from where it held to its slot."""
    return Strips(f"{layout.PLAN}/assembly", [_xy(track) for track in tracks_xy_m.values()], 0.06,
                  [int(s) for s in tracks_xy_m])


def log_assembly(rec: rr.RecordingStream, tracks_xy_m: Mapping[int, ArrayLike]) -> None:
    assembly_strips(tracks_xy_m).log(rec)


def footprint_outlines(maneuver: Any, spacing_m: float = FOOTPRINT_SPACING_M) -> list[FloatArray]:
    """The certified footprint F(σ) = hull{p_i*(σ)} ⊕ disk(r_safe) (docs/algorithms.md §5.4) every
    `spacing_m` of arc length, from `maneuver.station_targets_m` (K, N, 2) and `.safety_radius_m`."""
    sigma = np.asarray(maneuver.sigma_m, dtype=np.float64)
    targets = np.asarray(maneuver.station_targets_m, dtype=np.float64)
    picks = np.unique(np.searchsorted(sigma, np.arange(0.0, sigma[-1], spacing_m)))
    picks = np.append(picks[picks < sigma.size - 1], sigma.size - 1)
    return [inflated_outline(targets[k], float(maneuver.safety_radius_m)) for k in picks]


def maneuver_footprint(maneuver: Any) -> Strips | None:
    """The certified footprint envelope of a maneuver that carries station targets."""
    if getattr(maneuver, "station_targets_m", None) is None:
        return None
    return Strips(f"{layout.PLAN}/footprint", footprint_outlines(maneuver), 0.03, layout.FOOTPRINT_CLASS)


def log_maneuver(rec: rr.RecordingStream, maneuver: Any, *, profile: bool = True) -> None:
    """The offline shape profile s⊥(σ), s∥(σ), θ(σ) on the `station` timeline (σ in cm; if `profile`),
    and the certified footprint envelope on the map (when the maneuver carries station targets)."""
    footprint = maneuver_footprint(maneuver)
    if footprint is not None:
        footprint.log(rec)
    if not profile:
        return
    sigma = np.asarray(maneuver.sigma_m, dtype=np.float64)
    stations = rr.TimeColumn(layout.STATION, sequence=np.round(sigma / layout.STATION_M).astype(np.int64))
    names = [n for n in ("s_perp", "s_par") if getattr(maneuver, n, None) is not None]
    if names:
        values = np.stack([np.asarray(getattr(maneuver, n), dtype=np.float64) for n in names], axis=1)
        rec.log("profile/scale", rr.SeriesLines(names=names), static=True)
        columns = rr.Scalars.columns(scalars=values.ravel()).partition([len(names)] * len(sigma))
        rec.send_columns("profile/scale", indexes=[stations], columns=columns)
    theta = getattr(maneuver, "theta_rad", None)
    if theta is not None:
        rec.log("profile/rotation_deg", rr.SeriesLines(names=["theta_deg"]), static=True)
        rec.send_columns("profile/rotation_deg", indexes=[stations],
                         columns=rr.Scalars.columns(scalars=np.degrees(np.asarray(theta, dtype=np.float64))))


def log_series_styles(rec: rr.RecordingStream,
                      groups: Mapping[str, Sequence[str]] | None = None) -> None:
    """The `layout.SERIES` line styles; with `groups` (entity -> the `SERIES` entities it
    concatenates, `layout.LIVE_SERIES`) those of the grouped entities."""
    for path, parts in (groups or {p: (p,) for p in layout.SERIES}).items():
        names = [n for part in parts for n in layout.SERIES[part]]
        colors = [c for part in parts for c in layout.SERIES_COLORS[part]]
        rec.log(path, rr.SeriesLines(names=names, colors=colors, widths=[2.0] * len(names)), static=True)


def log_vehicle_styles(rec: rr.RecordingStream, sysids: Sequence[int], leaders: Sequence[int]) -> None:
    """Static point styles of each vehicle's entities, and the fleet's (`log_fleet_styles`)."""
    for s in sysids:
        lead = s in leaders
        # no labels on the map: at full-map zoom a formation's labels pile up on each other (and at
        # N = 50 they hide it); hovering a point names it, the link panels give the colours
        rec.log(layout.vehicle_path(s, "pos"), rr.Points2D.from_fields(
            radii=0.55 if lead else 0.4, class_ids=s, show_labels=False, draw_order=30.0), static=True)
        rec.log(layout.vehicle_path(s, "setpoint"), rr.Points2D.from_fields(
            radii=0.2, class_ids=s, show_labels=False, draw_order=25.0), static=True)
        rec.log(layout.vehicle_path(s, "vel"), rr.Arrows2D.from_fields(
            radii=0.06, class_ids=s, show_labels=False), static=True)
    log_fleet_styles(rec, sysids, leaders)


def log_fleet_styles(rec: rr.RecordingStream, sysids: Sequence[int], leaders: Sequence[int], *,
                     per_vehicle: bool = True) -> None:
    """The styles shared by the whole fleet: the annotation context (colours and names by sysid),
    trails, the fleet's worst link values and the formation edges; with `per_vehicle` also the
    per-vehicle link series and the formation targets (the live web view sends neither)."""
    rec.log("/", layout.annotation_context(sysids, leaders), static=True)
    rec.log(layout.TRAILS, rr.Points2D.from_fields(radii=0.08, show_labels=False, draw_order=20.0),
            static=True)
    rec.log(layout.LINK_WORST, rr.SeriesLines(names=["oldest position [s]", "worst loss"],
                                              colors=[(120, 200, 255), (255, 120, 90)]), static=True)
    rec.log(f"{layout.FORMATION}/edges", rr.LineStrips2D.from_fields(
        radii=0.05, colors=[(200, 200, 200, 150)], show_labels=False), static=True)
    if not per_vehicle:
        return
    colors = [layout.vehicle_color(s) for s in sysids]
    for path in (layout.LINK_AGE, layout.LINK_LOSS):  # the per-vehicle panels double as a colour legend
        rec.log(path, rr.SeriesLines(names=[f"uav{s}" for s in sysids], colors=colors), static=True)
    rec.log(f"{layout.FORMATION}/targets", rr.Points2D.from_fields(
        radii=0.25, show_labels=False, draw_order=26.0), static=True)
