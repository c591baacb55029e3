"""Signals recomputed from telemetry: δpf vanishes on affine images, the fitted shape recovers the
rotation and scales that made the formation, separation and clearances are plain distances."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mavformation.config import FormationConfig, nominal_reference_point
from mavformation.formation.shape import build_shape
from mavformation.formation.stress import build_graph
from mavformation.geometry import Circle
from mavformation.telemetry.signals import affine_shape, compute_signals, min_separation_m
from mavformation.world import Bounds, World

NOMINAL = np.array([[4, 0], [2, 2], [2, -2], [0, 2], [0, -2], [-2, 2], [-2, -2]], dtype=float)
EDGES = ((0, 1), (0, 2), (0, 3), (0, 4), (1, 3), (2, 4), (2, 5), (3, 4), (3, 5), (1, 6), (4, 6), (5, 6))
CONFIG = FormationConfig(positions_m=NOMINAL, leaders=(0, 1, 2), edges=EDGES)
GRAPH = build_graph(build_shape(CONFIG))
OFFSETS = NOMINAL - nominal_reference_point(CONFIG)


def _image(theta: float, s_par: float, s_perp: float, center: np.ndarray) -> np.ndarray:
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    return np.asarray(center + (OFFSETS * np.array([s_par, s_perp])) @ rot.T)


@settings(max_examples=40, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(0.4, 1.3), st.floats(0.3, 1.3),
       st.tuples(st.floats(-50, 50), st.floats(-50, 50)))
def test_affine_images_have_zero_dpf_and_their_own_shape(theta: float, s_par: float, s_perp: float,
                                                         center: tuple[float, float]) -> None:
    p = _image(theta, s_par, s_perp, np.array(center))[None]
    values = compute_signals(p, graph=GRAPH)
    assert values["dpf_actual"][0] < 1e-9
    shape = affine_shape(p, OFFSETS)
    assert abs(np.angle(np.exp(1j * (shape["theta_rad"][0] - theta)))) < 1e-9
    np.testing.assert_allclose([shape["s_par"][0], shape["s_perp"][0], shape["sc"][0]],
                               [s_par, s_perp, np.sqrt(s_par * s_perp)], atol=1e-9)


def test_dpf_is_the_stacked_follower_error_and_commanded_uses_leader_setpoints() -> None:
    p = _image(0.3, 1.0, 1.0, np.array([10.0, 20.0]))
    moved = p.copy()
    moved[4] += [0.3, 0.4]  # one follower 0.5 m off its target
    ahead = np.array([1.0, 0.0])
    commanded = p[:3] + ahead  # leaders commanded 1 m ahead: followers' targets shift by 1 m
    values = compute_signals(moved[None], graph=GRAPH, leader_setpoints_m=commanded[None])
    np.testing.assert_allclose(values["dpf_actual"][0], 0.5, atol=1e-9)
    expected = np.linalg.norm(moved[3:] - (p[3:] + ahead))
    np.testing.assert_allclose(values["dpf_cmd"][0], expected, atol=1e-9)


def test_separation_and_clearances() -> None:
    p = np.array([[[0.0, 0.0], [3.0, 4.0], [10.0, 0.0]]])
    assert min_separation_m(p)[0] == 5.0
    world = World(Bounds(-20, 20, -20, 20), (Circle(np.array([10.0, 10.0]), 2.0),))
    values = compute_signals(p, world=world, vehicle_radius_m=0.3)
    centroid = p[0].mean(axis=0)
    np.testing.assert_allclose(values["clearance_centroid_m"][0], np.hypot(*(centroid - 10.0)) - 2.0)
    np.testing.assert_allclose(values["clearance_closest_m"][0], np.hypot(7.0, 6.0) - 2.0 - 0.3)
