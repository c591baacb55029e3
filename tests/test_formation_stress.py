"""Formation shape validation and the stress matrix (docs/algorithms.md §4.1, §4.3, §4.4)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings

from mavformation.errors import FormationError
from mavformation.formation.shape import FormationShape, build_shape
from mavformation.formation.stress import build_graph, equilibrium_matrix
from tests.formation_cases import DENSE_EDGES, DESIGN_EDGES, DESIGN_POSITIONS_M, design_config
from tests.strategies import affine_maps

R = DESIGN_POSITIONS_M
DESIGN = build_graph(build_shape(design_config()))


def test_design_gain_matches_the_closed_form_of_section_4_3() -> None:
    expected = np.array([[-1, 1.5, 0.5], [-1, 0.5, 1.5], [-2, 2, 1], [-2, 1, 2]])
    np.testing.assert_allclose(DESIGN.gain, expected, atol=1e-9)
    np.testing.assert_allclose(DESIGN.gain.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.eigvalsh(DESIGN.l_ff), [1.0, 11.657, 33.971, 40.799], atol=2e-3)
    np.testing.assert_allclose(np.linalg.eigvalsh(DESIGN.laplacian),
                               [0, 0, 0, 14.390, 25.378, 56.220, 61.380], atol=2e-3)
    assert DESIGN.laplacian[0, 1] == pytest.approx(-11.6569, abs=1e-3)  # w12 = +11.657
    np.testing.assert_array_equal(DESIGN.damping, np.ones(4))


def test_design_reference_point_and_degrees() -> None:
    np.testing.assert_allclose(DESIGN.shape.reference_m, [1.0, 0.0])
    assert DESIGN.shape.degrees == (4, 3, 3, 4, 4, 3, 3)
    assert DESIGN.shape.min_separation_m(1.0, 0.375) == pytest.approx(1.5)


@settings(max_examples=25, deadline=None)
@given(affine_maps())
def test_stress_kills_affine_span_and_is_affine_invariant(affine: tuple[np.ndarray, np.ndarray]) -> None:
    A, b = affine
    image = R @ A.T + b
    graph = build_graph(build_shape(design_config(positions_m=image)))
    lifted = np.hstack([image, np.ones((7, 1))])
    assert np.linalg.norm(graph.laplacian @ lifted) < 1e-8 * max(1.0, float(np.abs(image).max()))
    np.testing.assert_allclose(graph.laplacian, DESIGN.laplacian, atol=1e-6)


@settings(max_examples=50, deadline=None)
@given(affine_maps(invertible=False))
def test_gain_reproduces_any_affine_image_of_the_leaders(affine: tuple[np.ndarray, np.ndarray]) -> None:
    A, b = affine
    image = R @ A.T + b
    tol = 1e-9 * max(1.0, float(np.abs(b).max()))
    np.testing.assert_allclose(DESIGN.follower_targets(image[:3]), image[3:], atol=tol)
    np.testing.assert_allclose(DESIGN.complete(image[:3]), image, atol=1e-8)


def test_dense_variant_needs_the_sdp_free_selection() -> None:
    shape = build_shape(design_config(edges=DENSE_EDGES))
    E = equilibrium_matrix(shape.positions_m, shape.edges)
    assert len(DENSE_EDGES) - np.linalg.matrix_rank(E) == 3  # stress-space dimension
    graph = build_graph(shape)
    eig = np.linalg.eigvalsh(graph.laplacian)
    assert eig[0] > -1e-8 and int(np.sum(eig > 1e-6)) == 4
    assert np.linalg.eigvalsh(graph.l_ff)[0] == pytest.approx(1.0)
    np.testing.assert_allclose(graph.gain @ R[:3], R[3:], atol=1e-9)


def test_directed_barycentric_variant_needs_and_gets_a_stabilising_diagonal() -> None:
    graph = build_graph(DESIGN.shape, "directed_barycentric")
    assert np.min(np.linalg.eigvals(graph.l_ff).real) < 0.0  # L_ff alone is not positive stable
    assert np.min(np.linalg.eigvals(graph.consensus_matrix).real) > 0.0
    np.testing.assert_allclose(graph.laplacian @ np.hstack([R, np.ones((7, 1))]), 0.0, atol=1e-9)
    np.testing.assert_allclose(graph.gain, DESIGN.gain, atol=1e-9)  # D never changes the shape
    np.testing.assert_array_equal(graph.laplacian[:3], 0.0)


@pytest.mark.parametrize(("changes", "message"), [
    ({"leaders": (0, 1)}, "at least 3 leaders"),
    ({"positions_m": np.vstack([R[:6], R[5]])}, "share the position"),
    ({"positions_m": np.array([[0, 0], [2, 0], [4, 0], [0, 2], [1, -3], [-2, 2], [-2, -2]], float)},
     "collinear"),
    ({"edges": DESIGN_EDGES[1:]}, "degree >= 3"),
    ({"edges": (*DESIGN_EDGES, (0, 0))}, "self-loop"),
    ({"edges": (*DESIGN_EDGES, (1, 0))}, "duplicate edge 1-2"),
    ({"edges": DESIGN_EDGES[:2] + DESIGN_EDGES[3:]}, "no equilibrium stress"),
])
def test_bad_designs_are_rejected_with_a_clear_message(changes: dict[str, object], message: str) -> None:
    with pytest.raises(FormationError, match=message):
        build_graph(build_shape(design_config(**changes)))


def test_indefinite_stress_is_rejected() -> None:
    positions = np.array([[1, -2], [4, -3], [0, -1], [-2, 2], [1, 2], [-3, -1]], dtype=float)
    edges = ((3, 4), (2, 3), (2, 5), (1, 5), (0, 1), (2, 4), (1, 4), (0, 3), (0, 5), (1, 2))
    with pytest.raises(FormationError, match="is positive semidefinite with rank N-d-1"):
        build_graph(build_shape(design_config(positions_m=positions, edges=edges)))


def test_leaders_that_cannot_localise_the_followers_make_omega_ff_singular() -> None:
    # Vehicles 2, 4, 6 lie on y = 2. build_shape refuses them as leaders, so build the shape directly
    # to reach the stress-level check (the stress itself stays PSD with rank 4).
    shape = FormationShape(positions_m=R, leaders=(1, 3, 5), followers=(0, 2, 4, 6), edges=DESIGN_EDGES,
                           reference_m=np.array([1.0, 0.0]))
    with pytest.raises(FormationError, match="Ω_ff is not positive definite"):
        build_graph(shape)


def test_directed_variant_rejects_collinear_neighbourhoods() -> None:
    bad = np.array(R, copy=True)
    bad[5] = [-2.0, -6.0]  # neighbours of vehicle 7: 2 (2, 2), 5 (0, -2), 6 (-2, -6) on one line
    shape = FormationShape(positions_m=bad, leaders=(0, 1, 2), followers=(3, 4, 5, 6), edges=DESIGN_EDGES,
                           reference_m=np.zeros(2))
    with pytest.raises(FormationError, match="collinear"):
        build_graph(shape, "directed_barycentric")
