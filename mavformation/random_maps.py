"""The random obstacle maps of docs/algorithms.md §8.4 (Scenario C, the paper's Table 1), reproducibly.

Map k is drawn from `np.random.default_rng(seed_base + k + attempt_stride * attempt)`, attempt = 0, 1, ...
Each attempt adds candidates until `count` are placed; the RNG call order for one candidate is fixed:

    kind = rng.integers(3)                       0 circle, 1 rectangle, 2 convex polygon
    circle:    center = rng.uniform(0, 1, 2) scaled to the region; radius = rng.uniform(3, 8)
    rectangle: center (as above); w = rng.uniform(5, 16); h = rng.uniform(4, 10); angle = rng.uniform(0, π)
    polygon:   center (as above); n_v = rng.integers(5, 8); R = rng.uniform(4, 8);
               radii = R * rng.uniform(0.75, 1.0, n_v); angles = sort(rng.uniform(0, 2π, n_v)); convex hull

A candidate is rejected if it comes within `keepout_m` of the start or goal, leaves the obstacle region,
or comes closer than `gap_m` to an obstacle already placed. After `max_rejections` rejected candidates
the attempt is abandoned; an attempt whose map is infeasible (no 4-connected path between the start and
goal nodes of a `feasibility_grid_m` grid of the free space for inflation rho) is abandoned too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from mavformation.clearance import DistanceGrid
from mavformation.errors import GeometryError
from mavformation.geometry import Circle, Obstacle, Polygon, convex_hull, obstacle_distance, rectangle
from mavformation.world import Bounds, World

FloatArray = NDArray[np.float64]


_REGION = Bounds(0.0, 100.0, 0.0, 100.0)


@dataclass(frozen=True, slots=True)
class RandomMapSpec:
    """Generator settings; the defaults are §8.4's. Lengths in metres."""

    count: int = 18
    seed_base: int = 1000
    region: Bounds = _REGION  # every obstacle lies inside this box
    keepout_m: float = 12.0
    gap_m: float = 4.0
    max_rejections: int = 2000
    attempt_stride: int = 100
    max_attempts: int = 50
    feasibility_grid_m: float = 0.5
    maps: int = 20  # how many maps the scenario defines (map_index in 0..maps-1)

    def __post_init__(self) -> None:
        for name in ("count", "max_rejections", "attempt_stride", "max_attempts", "maps"):
            if getattr(self, name) < 1:
                raise ValueError(f"world.random.{name}: must be >= 1 (got {getattr(self, name)!r})")
        for name in ("keepout_m", "gap_m", "feasibility_grid_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"world.random.{name}: must be a finite number >= 0 (got {value!r})")
        if self.feasibility_grid_m <= 0.0:
            raise ValueError(f"world.random.feasibility_grid_m: must be > 0 (got {self.feasibility_grid_m!r})"
                             )


@dataclass(frozen=True, slots=True, eq=False)
class RandomMap:
    """A generated map: its obstacles and the attempt/seed that produced it."""

    obstacles: tuple[Obstacle, ...]
    attempt: int
    seed: int


def _draw(rng: np.random.Generator, region: Bounds) -> Obstacle | None:
    kind = int(rng.integers(3))
    lo = np.array([region.xmin, region.ymin])
    center = lo + rng.uniform(0.0, 1.0, 2) * np.array(region.size_m)
    try:
        if kind == 0:
            return Circle(center, float(rng.uniform(3.0, 8.0)))
        if kind == 1:
            w, h = float(rng.uniform(5.0, 16.0)), float(rng.uniform(4.0, 10.0))
            return rectangle(center, (w, h), float(rng.uniform(0.0, math.pi)))
        n_v = int(rng.integers(5, 8))
        radius = float(rng.uniform(4.0, 8.0))
        radii = radius * rng.uniform(0.75, 1.0, n_v)
        angles = np.sort(rng.uniform(0.0, 2.0 * math.pi, n_v))
        pts = center + radii[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        return Polygon(convex_hull(pts))
    except GeometryError:
        return None  # a degenerate hull (all angles nearly equal): counts as a rejection


def _acceptable(cand: Obstacle, placed: list[Obstacle], boxes: FloatArray, spec: RandomMapSpec,
                anchors: FloatArray) -> bool:
    """`boxes` (len(placed), 4): the placed obstacles' bounding boxes."""
    x0, y0, x1, y1 = cand.bbox
    r = spec.region
    if x0 < r.xmin or y0 < r.ymin or x1 > r.xmax or y1 > r.ymax:
        return False
    if np.any(cand.signed_distance(anchors) < spec.keepout_m):
        return False
    # the bounding-box gap is a lower bound on the distance: only the obstacles it cannot clear are
    # measured exactly (one numpy pass instead of a Python loop over every placed obstacle)
    gx = np.maximum(np.maximum(boxes[:, 0] - x1, x0 - boxes[:, 2]), 0.0)
    gy = np.maximum(np.maximum(boxes[:, 1] - y1, y0 - boxes[:, 3]), 0.0)
    near = np.flatnonzero(np.hypot(gx, gy) < spec.gap_m)
    return all(obstacle_distance(cand, placed[k]) >= spec.gap_m for k in near.tolist())


def feasible(world: World, start_xy_m: FloatArray, goal_xy_m: FloatArray, *, rho_m: float, grid_m: float
             ) -> bool:
    """BFS (4-connected) on the nodes of a grid_m grid over the bounds: free nodes are those in the
    bounds shrunk by rho with distance >= rho to every obstacle. True if start and goal nodes connect."""
    # the capped distance grid is all the BFS needs (exact at the nodes, cap > rho)
    g = DistanceGrid(world.obstacles, world.bounds.bbox, grid_m, rho_m + 1.0)
    xs = g.x0 + g.h * np.arange(g.nx)
    ys = g.y0 + g.h * np.arange(g.ny)
    sb = world.bounds.shrink(rho_m)
    inside = ((ys[:, None] >= sb.ymin) & (ys[:, None] <= sb.ymax)
              & (xs[None, :] >= sb.xmin) & (xs[None, :] <= sb.xmax))
    free = inside & (g.array >= rho_m)
    labels, _ = ndimage.label(free)  # default structure = 4-connectivity

    def node(p: FloatArray) -> tuple[int, int]:
        return (int(np.clip(round((p[1] - g.y0) / g.h), 0, g.ny - 1)),
                int(np.clip(round((p[0] - g.x0) / g.h), 0, g.nx - 1)))

    a, b = labels[node(start_xy_m)], labels[node(goal_xy_m)]
    return bool(a != 0 and a == b)


def generate_random_map(spec: RandomMapSpec, map_index: int, *, bounds: Bounds, start_xy_m: FloatArray,
                        goal_xy_m: FloatArray, rho_m: float) -> RandomMap:
    """Map `map_index` of the scenario (§8.4). GeometryError if no attempt yields a feasible map."""
    if not 0 <= map_index < spec.maps:
        raise GeometryError(f"random map index {map_index} out of range 0..{spec.maps - 1}")
    anchors = np.array([start_xy_m, goal_xy_m], dtype=np.float64)
    for attempt in range(spec.max_attempts):
        seed = spec.seed_base + map_index + spec.attempt_stride * attempt
        rng = np.random.default_rng(seed)
        placed: list[Obstacle] = []
        boxes = np.zeros((0, 4))
        rejected = 0
        while len(placed) < spec.count and rejected < spec.max_rejections:
            cand = _draw(rng, spec.region)
            if cand is not None and _acceptable(cand, placed, boxes, spec, anchors):
                placed.append(cand)
                boxes = np.vstack([boxes, cand.bbox])
            else:
                rejected += 1
        if len(placed) < spec.count:
            continue
        world = World(bounds, tuple(placed))
        if feasible(world, anchors[0], anchors[1], rho_m=rho_m, grid_m=spec.feasibility_grid_m):
            return RandomMap(tuple(placed), attempt, seed)
    raise GeometryError(f"random map {map_index}: no feasible map in {spec.max_attempts} attempts")
