"""Formation metrics (docs/algorithms.md §7): δpf actual and commanded, separation, clearances."""

from __future__ import annotations

import numpy as np
import pytest

from mavformation.config import MotionConfig
from mavformation.formation.maneuver import build_maneuver
from mavformation.formation.metrics import (
    footprint_clearance_m,
    formation_error_m,
    min_separation_m,
    shape_signals,
    vehicle_clearance_m,
)
from mavformation.formation.shape import build_shape
from mavformation.formation.stress import build_graph
from mavformation.formation.trajectory import Maneuver
from mavformation.geometry import Circle
from mavformation.world import Bounds, World
from tests.formation_cases import DESIGN_POSITIONS_M, design_config, gap_world, straight_tape

GRAPH = build_graph(build_shape(design_config()))


def test_formation_error_is_the_stacked_follower_norm_from_actual_or_commanded_leaders() -> None:
    A = np.array([[0.6, -0.8], [0.8, 0.6]]) @ np.diag([1.0, 0.5])
    image = DESIGN_POSITIONS_M @ A.T + [10.0, -3.0]
    assert formation_error_m(GRAPH, image) == pytest.approx(0.0, abs=1e-12)
    moved = image.copy()
    moved[4] += [0.3, 0.4]
    moved[6] += [0.0, -1.2]
    assert formation_error_m(GRAPH, moved) == pytest.approx(1.3)  # sqrt(0.5² + 1.2²)
    # commanded leaders shifted by d move every follower target by d (rows of G sum to 1)
    commanded = image[:3] + np.array([0.0, 1.0])
    assert formation_error_m(GRAPH, image, commanded) == pytest.approx(2.0)  # 4 followers x 1 m


def test_separation_and_the_two_clearances() -> None:
    world = World(Bounds(-20.0, 20.0, -20.0, 20.0), (Circle(np.array([0.0, 0.0]), 1.0),))
    ring = np.array([[3.0, 0.0], [-3.0, 0.0], [0.0, 3.5]])
    assert min_separation_m(ring) == pytest.approx(np.hypot(3.0, 3.5))
    assert vehicle_clearance_m(world, ring) == pytest.approx(2.0)
    assert footprint_clearance_m(world, ring) == 0.0  # the obstacle sits inside the vehicles' hull
    beside = ring + np.array([0.0, 2.0])
    assert footprint_clearance_m(world, beside) == pytest.approx(1.0)
    assert footprint_clearance_m(world, beside) <= vehicle_clearance_m(world, beside)


def test_shape_signals_follow_the_profiles_and_sc_is_the_area_scale() -> None:
    maneuver = build_maneuver(gap_world(4.5), straight_tape((5.0, 0.0), 50.0), GRAPH.shape, design_config(),
                              MotionConfig())
    assert isinstance(maneuver, Maneuver)
    k = int(np.argmin(maneuver.s_perp))
    signals = shape_signals(maneuver, float(maneuver.sigma_m[k]))
    assert signals.s_perp == pytest.approx(float(maneuver.s_perp[k]))
    assert signals.s_par == 1.0 and signals.theta_rad == 0.0
    assert signals.sc == pytest.approx(np.sqrt(signals.s_perp))
    assert shape_signals(maneuver, -5.0).s_perp == 1.0  # clamped to the tape
