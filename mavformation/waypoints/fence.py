"""A world as a geofence and back: the workspace is the inclusion polygon, every obstacle grown by the
vehicle radius an exclusion polygon or circle (the fence bounds the vehicle's centre, the obstacle its
body). Positions go through the mission's geodetic origin (`frames`, an equirectangular tangent plane).

Polygons (concave ones too) are grown by moving every edge outward by the radius and joining
neighbouring edges where their lines meet (a mitred offset): exact along the edges and at reflex
corners, a little larger at convex ones (the grown shape's rounded corner fits inside the mitre), the
same vertex count, and shrinking by the same radius gives the polygon back. An offset whose edges flip
or cross (a feature narrower than twice the radius) is refused, naming the obstacle.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mavformation.errors import GeometryError
from mavformation.frames import enu_to_ned, geodetic_to_ned, ned_to_geodetic
from mavformation.geometry import Circle, Polygon
from mavformation.waypoints.items import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_VERTEX_EXCLUSION,
    FENCE_POLYGON_VERTEX_INCLUSION,
    FRAME_GLOBAL,
    WaypointItem,
)
from mavformation.world import Bounds, World

FloatArray = NDArray[np.float64]
Home = tuple[float, float, float]


def to_geodetic(xy_m: FloatArray, home: Home) -> FloatArray:
    """(K, 2) core-frame points -> (K, 2) (lat, lon) degrees."""
    return ned_to_geodetic(enu_to_ned(np.atleast_2d(xy_m), 0.0), home)[:, :2]


def to_core(lat_lon_deg: FloatArray, home: Home) -> FloatArray:
    """(K, 2) (lat, lon) degrees -> (K, 2) core-frame points (x east, y north)."""
    ll = np.atleast_2d(np.asarray(lat_lon_deg, dtype=np.float64))
    ned = geodetic_to_ned(ll[:, 0], ll[:, 1], np.full(ll.shape[0], home[2]), home)
    return np.stack([ned[:, 1], ned[:, 0]], axis=1)


def offset_polygon(vertices: FloatArray, distance_m: float) -> FloatArray:
    """The counter-clockwise polygon with every edge moved outward by `distance_m` (< 0: inward);
    GeometryError if an edge would flip or the outline cross itself."""
    v = np.asarray(vertices, dtype=np.float64)
    edge = np.roll(v, -1, axis=0) - v
    normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1) / np.hypot(*edge.T)[:, None]  # outward (CCW)
    before, after = np.roll(normal, 1, axis=0), normal
    # vertex k joins the edge ending there (normal k-1) and the one starting there (normal k)
    out = v + distance_m * (before + after) / (1.0 + np.sum(before * after, axis=1))[:, None]
    new_edge = np.roll(out, -1, axis=0) - out
    if np.any(np.sum(new_edge * edge, axis=1) <= 0.0):
        raise GeometryError(f"offset by {distance_m:g} m: an edge vanishes (a feature narrower than that)")
    Polygon(out)  # refuses a self-crossing outline
    return np.asarray(out, dtype=np.float64)


def _vertex_items(command: int, ring_xy: FloatArray, home: Home) -> list[WaypointItem]:
    ll = to_geodetic(ring_xy, home)
    n = float(ll.shape[0])
    return [WaypointItem(command, FRAME_GLOBAL, (n, 0.0, 0.0, 0.0), float(lat), float(lon), 0.0,
                         autocontinue=False)
            for lat, lon in ll]


def fence_items(world: World, margin_m: float, home: Home) -> tuple[WaypointItem, ...]:
    """FENCE plan items: the workspace inclusion polygon, the obstacle polygons grown by `margin_m`, then
    the grown circles (polygons before circles: the order QGroundControl plans are sent in)."""
    b = world.bounds
    box = np.array([[b.xmin, b.ymin], [b.xmax, b.ymin], [b.xmax, b.ymax], [b.xmin, b.ymax]])
    items = _vertex_items(FENCE_POLYGON_VERTEX_INCLUSION, box, home)
    circles = []
    for k, obstacle in enumerate(world.obstacles):
        if isinstance(obstacle, Circle):
            (lat, lon), = to_geodetic(obstacle.center_xy_m, home)
            circles.append(WaypointItem(FENCE_CIRCLE_EXCLUSION, FRAME_GLOBAL,
                                        (obstacle.radius_m + margin_m, 0.0, 0.0, 0.0), float(lat), float(lon),
                                        0.0, autocontinue=False))
        else:
            try:
                grown = offset_polygon(obstacle.vertices_xy_m, margin_m)
            except GeometryError as exc:
                raise GeometryError(f"obstacle {k}: cannot fence it: {exc}") from exc
            items += _vertex_items(FENCE_POLYGON_VERTEX_EXCLUSION, grown, home)
    return (*items, *circles)


def world_from_fence(items: tuple[WaypointItem, ...], margin_m: float, home: Home, source: str) -> World:
    """The world a FENCE plan describes: the inclusion polygon's bounding box as workspace, exclusions
    shrunk by `margin_m` as obstacles. GeometryError naming `source` and the item if it is not one."""
    bounds: Bounds | None = None
    obstacles: list[Circle | Polygon] = []
    k = 0
    while k < len(items):
        item = items[k]
        if item.command in (FENCE_CIRCLE_EXCLUSION, FENCE_CIRCLE_INCLUSION):
            if item.command == FENCE_CIRCLE_INCLUSION:
                raise GeometryError(f"{source}: fence item {k}: inclusion circles are not supported")
            radius = item.params[0] - margin_m
            if not radius > 0.0:
                raise GeometryError(f"{source}: fence item {k}: circle radius {item.params[0]:g} m is not "
                                    f"larger than the vehicle radius {margin_m:g} m")
            obstacles.append(Circle(to_core(np.array([[item.lat_deg, item.lon_deg]]), home)[0], radius))
            k += 1
            continue
        if item.command not in (FENCE_POLYGON_VERTEX_INCLUSION, FENCE_POLYGON_VERTEX_EXCLUSION):
            raise GeometryError(f"{source}: fence item {k}: command {item.command} is not a fence item")
        count = int(item.params[0])
        ring = items[k:k + count]
        if count < 3 or len(ring) < count or any(i.command != item.command for i in ring):
            raise GeometryError(f"{source}: fence item {k}: a polygon of {count} vertices is incomplete")
        xy = to_core(np.array([[i.lat_deg, i.lon_deg] for i in ring]), home)
        if item.command == FENCE_POLYGON_VERTEX_INCLUSION:
            if bounds is not None:
                raise GeometryError(f"{source}: fence item {k}: more than one inclusion polygon")
            lo, hi = xy.min(axis=0), xy.max(axis=0)
            bounds = Bounds(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
        else:
            try:
                obstacles.append(Polygon(offset_polygon(Polygon(xy).vertices_xy_m, -margin_m)))
            except GeometryError as exc:
                raise GeometryError(f"{source}: fence item {k}: {exc}") from exc
        k += count
    if bounds is None:
        raise GeometryError(f"{source}: the geofence has no inclusion polygon (the workspace)")
    return World(bounds, tuple(obstacles))
