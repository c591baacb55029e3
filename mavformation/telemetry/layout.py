"""The shape of a mavformation Rerun recording: entity paths, colours, timelines and the blueprint.

The live sink and the tlog replay write the same paths, so a replayed recording can be compared with
the live one entity by entity. Map entities are in the core frame (x east, y north); `/world` carries
the y-flip that makes Rerun's y-down 2-D view north-up.

    /                                  AnnotationContext: class id = sysid -> "uavN" + colour
    /world                             Transform3D(scale=[1, -1, 1]) (static)
    /world/bounds, /world/start_goal   static
    /world/obstacles/{circles,polygons,labels}, /world/obstacles_inflated/{circles,polygons}
    /world/plan/{tree_start,tree_goal,raw,pruned,smoothed,tape,footprint}
    /world/uav/{sysid}/{pos,vel,setpoint}
    /world/trails                      every vehicle's positions (class id = sysid), shown 10 s back
    /world/fleet                       live web view only (`liveview.py`): all vehicles, one entity
    /world/scene                       live web view only: bounds, obstacles and plan lines, one entity
    /world/formation/{edges,targets}
    /metrics/{dpf,dpf_cmd,scale,rotation_deg,clearance,separation}   Scalars (+ static SeriesLines)
    /metrics/link/{age,loss}           one series per vehicle, in formation order
    /metrics/link_worst                the oldest position and the worst loss over the fleet
    /profile/{scale,rotation_deg}      offline shape profile on the `station` timeline
    /events                            TextLog
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun as rr
import rerun.blueprint as rrb

APP_ID = "mavformation"
TIME = "time"  # duration timeline: vehicle (sim) clock, seconds
STATION = "station"  # sequence timeline: tape station index (offline profile)
STATION_M = 0.01  # one station step in metres of arc length
# Vehicles whose boot clocks differ by more than this (real vehicles powered up apart) are put on the
# fleet's clock: positions are stamped with the vehicle's own time plus a constant per-vehicle shift.
# Large enough that telemetry lag at a sim speed-up of 20 is never mistaken for a boot skew.
BOOT_SKEW_S = 5.0

WORLD = "world"
OBSTACLES = "world/obstacles"
OBSTACLES_INFLATED = "world/obstacles_inflated"
PLAN = "world/plan"
FORMATION = "world/formation"
TRAILS = "world/trails"  # one entity for all vehicles: one blueprint override whatever the fleet size
FLEET = "world/fleet"  # the live web view's vehicles: one point per vehicle in formation order
SCENE = "world/scene"  # the live web view's static lines, all in one entity (`liveview.py`)
EVENTS = "events"
LINK_AGE = "metrics/link/age"  # Scalars, one value per vehicle in formation order (NaN = unknown)
LINK_LOSS = "metrics/link/loss"
LINK_WORST = "metrics/link_worst"  # Scalars [max age, max loss]: readable at any fleet size
LEGEND_MAX_VEHICLES = 10  # per-vehicle legends beyond this many entries are cut by the panel: hidden
MAP_BACKGROUND = (24, 26, 32)  # also how `screenshot.map_fraction` recognises a rendered map

# Vector-valued time series: entity -> series names (one Scalars entity each; cheaper than one per name)
# δpf actual and commanded are separate entities: the actual one is recorded at every control tick
# (`on_signals`), the commanded one only at the sink cadence, and a NaN-padded vector would break its line.
SERIES: dict[str, tuple[str, ...]] = {
    "metrics/dpf": ("dpf_actual",),
    "metrics/dpf_cmd": ("dpf_cmd",),
    "metrics/scale": ("s_perp", "s_par", "sc"),
    "metrics/rotation_deg": ("theta_deg",),
    "metrics/clearance": ("clearance_centroid_m", "clearance_closest_m"),
    "metrics/separation": ("min_separation_m",),
}
SERIES_COLORS: dict[str, tuple[tuple[int, int, int], ...]] = {
    "metrics/dpf": ((230, 80, 80),),
    "metrics/dpf_cmd": ((240, 190, 60),),
    "metrics/scale": ((80, 160, 255), (120, 220, 120), (230, 230, 230)),
    "metrics/rotation_deg": ((200, 140, 255),),
    "metrics/clearance": ((80, 220, 200), (240, 130, 60)),
    "metrics/separation": ((255, 110, 180),),
}
# The live web view's series: one entity per panel (a web viewer spends a frame on each new entity,
# `liveview.py`), each the concatenation of these `SERIES` entities' vectors
LIVE_SERIES: dict[str, tuple[str, ...]] = {
    "metrics/dpf": ("metrics/dpf", "metrics/dpf_cmd"),
    "metrics/scale": ("metrics/scale",),
    "metrics/rotation_deg": ("metrics/rotation_deg",),
    "metrics/clearance": ("metrics/clearance",),  # every 10th tick: NaNs in a vector would break
    "metrics/separation": ("metrics/separation",),  # the line of the other
}

# Tableau-like palette; sysid k gets PALETTE[(k - 1) % len]
PALETTE: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
)
OBSTACLE_CLASS = 1000
INFLATED_CLASS = 1001
PLAN_CLASS = 1002
TREE_START_CLASS = 1003
TREE_GOAL_CLASS = 1004
FOOTPRINT_CLASS = 1005
BOUNDS_CLASS = 1006


def vehicle_color(sysid: int) -> tuple[int, int, int]:
    return PALETTE[(sysid - 1) % len(PALETTE)]


def vehicle_path(sysid: int, part: str) -> str:
    return f"world/uav/{sysid}/{part}"


# Classes of the scene's lines: class id -> (label, colour) of the annotation context
CLASSES: dict[int, tuple[str, tuple[int, ...]]] = {
    OBSTACLE_CLASS: ("obstacle", (200, 70, 70)),
    INFLATED_CLASS: ("inflated", (200, 70, 70, 70)),
    PLAN_CLASS: ("plan", (80, 200, 255)),
    TREE_START_CLASS: ("tree (start)", (90, 150, 90, 110)),
    TREE_GOAL_CLASS: ("tree (goal)", (150, 110, 170, 110)),
    FOOTPRINT_CLASS: ("footprint", (250, 220, 90, 60)),
    BOUNDS_CLASS: ("bounds", (160, 160, 160)),
}


def class_color(class_id: int) -> tuple[int, int, int, int]:
    """The RGBA colour the annotation context gives `class_id` (a scene class, else a sysid)."""
    color = CLASSES[class_id][1] if class_id in CLASSES else vehicle_color(class_id)
    r, g, b = color[:3]
    return r, g, b, color[3] if len(color) > 3 else 255


def annotation_context(sysids: Sequence[int], leaders: Sequence[int]) -> rr.AnnotationContext:
    infos = [rr.AnnotationInfo(id=s, label=f"uav{s}" + (" L" if s in leaders else ""),
                               color=vehicle_color(s)) for s in sysids]
    infos += [rr.AnnotationInfo(id=k, label=label, color=color) for k, (label, color) in CLASSES.items()]
    return rr.AnnotationContext(infos)


# Names shown by the viewer stay ASCII: its bundled font lacks some math glyphs (⊥, ∥) and the native
# viewer aborts on a missing glyph (observed with rerun 0.41 headless).
def make_blueprint(sysids: Sequence[int] = (), *, trail_s: float = 10.0,
                   bounds: tuple[float, float, float, float] | None = None, theta_deg: float = 0.0,
                   live: bool = False) -> rrb.Blueprint:
    """North-up map beside stacked time series (the paper's Fig. 7/9/13/14/16).

    Trails come from the position history through a visible time range on `/world/trails`, not from
    re-logged strips. `bounds` frames the map; `theta_deg` (the largest planned |θ|)
    sets the rotation axis, which otherwise collapses to one "0" tick for a formation that never
    turns; `live` makes the time cursor follow the newest data.

    Kept small on purpose: the viewer streams a file's blueprint before its recording, and a screen
    drawn in between stays on "Data source finished without loading a recording" (`stream.py`), so
    every view and override lengthens that window; nothing in it grows with the fleet.
    """
    trail_range = rrb.VisibleTimeRanges(rrb.VisibleTimeRange(
        TIME, start=rrb.TimeRangeBoundary.cursor_relative(seconds=-trail_s),
        end=rrb.TimeRangeBoundary.cursor_relative()))
    visual_bounds = None
    if bounds is not None:
        xmin, xmax, ymin, ymax = bounds
        pad = 0.03 * max(xmax - xmin, ymax - ymin)
        # the view frame is after the y-flip: screen y = -north
        visual_bounds = rrb.VisualBounds2D(x_range=[xmin - pad, xmax + pad],
                                           y_range=[-ymax - pad, -ymin + pad])
    theta_span = max(5.0, 1.25 * abs(theta_deg))
    map_view = rrb.Spatial2DView(name="Map (north up)", origin="/", contents=["+ /world/**"],
                                 visual_bounds=visual_bounds, background=list(MAP_BACKGROUND),
                                 overrides={f"/{TRAILS}": trail_range})
    series = rrb.Vertical(
        rrb.TimeSeriesView(name="dpf [m] (actual, commanded)", origin="/metrics",
                           contents=["+ /metrics/dpf/**", "+ /metrics/dpf_cmd/**"]),
        rrb.TimeSeriesView(name="scale (s_perp, s_par, sc)", origin="/metrics/scale",
                           axis_y=rrb.ScalarAxis(range=(0.0, 1.1))),
        rrb.TimeSeriesView(name="rotation theta [deg]", origin="/metrics/rotation_deg",
                           axis_y=rrb.ScalarAxis(range=(-theta_span, theta_span))),
        rrb.TimeSeriesView(name="nearest obstacle / separation [m]", origin="/metrics",
                           contents=["+ /metrics/clearance/**", "+ /metrics/separation/**"]),
        rrb.TimeSeriesView(name="link: oldest position [s] / worst loss", origin=f"/{LINK_WORST}"),
    )
    # per vehicle, the link ages double as the colour legend of the (label-free) map points
    profile = rrb.Vertical(
        rrb.TimeSeriesView(name="planned scale and rotation [deg] vs station", origin="/profile"),
        rrb.TimeSeriesView(name="link age [s] per vehicle", origin=f"/{LINK_AGE}",
                           plot_legend=rrb.PlotLegend(visible=len(sysids) <= LEGEND_MAX_VEHICLES)),
        rrb.TextLogView(name="events", origin=f"/{EVENTS}"),
    )
    return rrb.Blueprint(
        rrb.Horizontal(map_view, rrb.Tabs(series, profile, active_tab=0), column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIME, play_state="following" if live else None),
        auto_views=False)
