"""Hand-made formation cases shared by the tests/test_formation_*.py files (no planner involved)."""

from __future__ import annotations

import numpy as np

from mavformation.config import FormationConfig
from mavformation.geometry import rectangle
from mavformation.tape import PathTape
from mavformation.world import Bounds, World

# docs/algorithms.md §4.4: Zhao's benchmark scaled by 2 m; leaders 1..3 (0-based 0..2).
DESIGN_POSITIONS_M = 2.0 * np.array([[2, 0], [1, 1], [1, -1], [0, 1], [0, -1], [-1, 1], [-1, -1]],
                                    dtype=float)
DESIGN_EDGES = tuple((i - 1, j - 1) for i, j in ((1, 2), (1, 3), (1, 4), (1, 5), (2, 4), (3, 5), (3, 6),
                                                  (4, 5), (4, 6), (2, 7), (5, 7), (6, 7)))
DENSE_EDGES = (*DESIGN_EDGES, (1, 2), (3, 6))  # + 2-3 and 4-7: 3-D stress space


def design_config(**changes: object) -> FormationConfig:
    values: dict[str, object] = {"positions_m": DESIGN_POSITIONS_M, "leaders": (0, 1, 2),
                                 "edges": DESIGN_EDGES}
    values.update(changes)
    return FormationConfig(**values)  # type: ignore[arg-type]


def straight_tape(start_xy: tuple[float, float], length_m: float, heading_rad: float = 0.0,
                  spacing_m: float = 0.1) -> PathTape:
    s = np.arange(0.0, length_m + 1e-9, spacing_m)
    direction = np.array([np.cos(heading_rad), np.sin(heading_rad)])
    xy = np.asarray(start_xy) + s[:, None] * direction
    return PathTape(s, xy, np.full(s.shape, heading_rad), np.zeros(s.shape), np.full(s.shape, 10.0), "none")


def arc_tape(center_xy: tuple[float, float], radius_m: float, start_rad: float, sweep_rad: float,
             spacing_m: float = 0.1) -> PathTape:
    """A counter-clockwise circular arc (constant curvature 1/radius)."""
    s = np.arange(0.0, radius_m * sweep_rad + 1e-9, spacing_m)
    phi = start_rad + s / radius_m
    xy = np.asarray(center_xy) + radius_m * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    return PathTape(s, xy, phi + np.pi / 2.0, np.full(s.shape, 1.0 / radius_m), np.full(s.shape, 10.0),
                    "none")


def gap_world(gap_width_m: float, gap_x_m: float = 30.0, gap_length_m: float = 10.0) -> World:
    """A 60 x 40 m box with two walls leaving a straight passage of the given width around y = 0."""
    half = gap_width_m / 2.0
    return World(Bounds(0.0, 60.0, -20.0, 20.0), (
        rectangle((gap_x_m, -half - 10.0), (gap_length_m, 20.0)),
        rectangle((gap_x_m, half + 10.0), (gap_length_m, 20.0)),
    ))
