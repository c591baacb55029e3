"""Generated formation graphs, leader choice, the barrier stress selection and its edge suggestions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings

from mavformation.config import ControlConfig, FormationConfig
from mavformation.errors import FormationError
from mavformation.formation.control import check_stability
from mavformation.formation.design import choose_leaders, complete_design, generate_graph, suggest_edges
from mavformation.formation.shape import build_shape
from mavformation.formation.stress import build_graph
from mavformation.formation.stress_select import affine_complement, equilibrium_matrix, select_stress
from tests.formation_cases import DENSE_EDGES, DESIGN_EDGES, DESIGN_POSITIONS_M
from tests.strategies import formation_points


def grid(rows: int, cols: int, spacing_m: float = 2.0) -> np.ndarray:
    return np.array([[spacing_m * c, spacing_m * r] for r in range(rows) for c in range(cols)], dtype=float)


def ring(count: int, radius_m: float = 10.0) -> np.ndarray:
    angle = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
    return radius_m * np.stack([np.cos(angle), np.sin(angle)], axis=1)


def x_braced_grid(rows: int, cols: int) -> tuple[np.ndarray, tuple[tuple[int, int], ...]]:
    """A grid with both diagonals in every cell: rigid, but no PSD stress of rank N - 3."""
    idx = lambda r, c: r * cols + c  # noqa: E731
    edges = [(idx(r, c), idx(r, c + 1)) for r in range(rows) for c in range(cols - 1)]
    edges += [(idx(r, c), idx(r + 1, c)) for r in range(rows - 1) for c in range(cols)]
    edges += [(idx(r, c), idx(r + 1, c + 1)) for r in range(rows - 1) for c in range(cols - 1)]
    edges += [(idx(r, c + 1), idx(r + 1, c)) for r in range(rows - 1) for c in range(cols - 1)]
    return grid(rows, cols), tuple(edges)


def stress_matrix(positions: np.ndarray, edges: tuple[tuple[int, int], ...],
                  weights: np.ndarray) -> np.ndarray:
    n = positions.shape[0]
    omega = np.zeros((n, n))
    for (i, j), w in zip(edges, weights, strict=True):
        omega[i, j] = omega[j, i] = -w
    omega[np.diag_indices(n)] = -omega.sum(axis=1)
    return omega


def check_generated(positions: np.ndarray) -> tuple[int, int]:
    """The generated graph's own stress is an equilibrium stress, PSD of rank N - 3, on edges of degree
    >= 3; and the selected one is at least as good. Returns (edge count, max degree)."""
    n = positions.shape[0]
    gen = generate_graph(positions)
    assert len(set(gen.edges)) == len(gen.edges) <= 3 * n - 6 and all(i < j for i, j in gen.edges)
    residual = np.linalg.norm(equilibrium_matrix(positions, gen.edges) @ gen.weights)
    assert residual < 1e-8 * np.abs(gen.weights).max()
    omega = stress_matrix(positions, gen.edges, gen.weights)
    eig = np.linalg.eigvalsh(omega)
    assert eig[0] > -1e-9 * eig[-1] and int(np.sum(eig > 1e-9 * eig[-1])) == n - 3
    degree = np.bincount(np.array(gen.edges).ravel(), minlength=n)
    assert degree.min() >= 3
    chosen = select_stress(positions, gen.edges)
    assert chosen.feasible
    # the selection maximises λ_min at the same trace: never worse than the constructed stress
    Q = affine_complement(positions)
    constructed = Q.T @ omega @ Q
    constructed *= (n - 3) / np.trace(constructed)
    assert chosen.lambda_min >= 0.99 * np.linalg.eigvalsh(constructed)[0]
    return len(gen.edges), int(degree.max())


@pytest.mark.parametrize(("rows", "cols", "max_degree"), [(2, 2, 3), (3, 3, 8), (4, 5, 10), (5, 10, 12),
                                                         (2, 12, 8)])
def test_generated_graphs_on_grids(rows: int, cols: int, max_degree: int) -> None:
    _, degree = check_generated(grid(rows, cols))
    assert degree <= max_degree


@pytest.mark.parametrize("count", [4, 5, 12, 40])
def test_generated_graphs_on_rings(count: int) -> None:
    _, degree = check_generated(ring(count))
    assert degree <= 8


# Hypothesis found this one: most points on the two axes, so the nearest triangles of many new vertices
# are thin and an anchor with Σ|a| ~ 1e3 made the stress's spread hide its rank N - 3 in rounding.
AXES_HEAVY = np.array([
    [31.08, 0.0], [0.0, 24.0], [0.0, 4.32], [0.0, 7.0], [0.0, 39.35], [2.95, 0.0], [0.0, 9.98],
    [29.85, 33.02], [34.75, 38.98], [0.0, 37.6], [21.1, 31.17], [2.39, 13.64], [39.0, 0.0], [0.0, 33.14],
    [37.91, 23.19], [0.0, 30.62], [10.25, 35.8], [20.36, 0.0], [12.25, 14.3], [0.0, 5.86], [27.91, 0.0],
    [0.0, 8.44], [21.61, 34.26], [1.53, 0.0], [0.0, 35.0], [20.0, 22.5], [4.0, 0.0], [0.0, 0.0],
    [0.0, 2.0], [0.0, 1.0]])


@settings(max_examples=30, deadline=None)
@given(formation_points())
@example(AXES_HEAVY)
def test_generated_graphs_on_random_point_sets(points: np.ndarray) -> None:
    check_generated(points)
    config = complete_design(FormationConfig(positions_m=points))
    graph = build_graph(build_shape(config))  # the whole design check passes, leaders included
    np.testing.assert_allclose(graph.gain @ points[list(config.leaders)], points[list(config.followers)],
                               atol=1e-7 * float(np.abs(points).max()))


@pytest.mark.parametrize("points", [
    np.array([[float(i), 0.0] for i in range(6)]),
    np.array([[float(i), 2.0 * i + 1.0] for i in range(40)]),
])
def test_collinear_positions_are_refused(points: np.ndarray) -> None:
    with pytest.raises(FormationError, match="collinear"):
        generate_graph(points)
    with pytest.raises(FormationError, match="collinear"):
        choose_leaders(points)


def test_leaders_span_the_widest_triangle() -> None:
    assert choose_leaders(grid(5, 10)) == (0, 9, 40)  # three corners of the rectangle
    assert choose_leaders(DESIGN_POSITIONS_M) == (0, 5, 6)


def test_selection_keeps_the_one_dimensional_design_and_handles_the_dense_one() -> None:
    single = select_stress(DESIGN_POSITIONS_M, DESIGN_EDGES)
    assert single.stress_dimension == 1 and single.newton_steps == 0 and single.weights is not None
    relative = single.weights / single.weights[0]
    np.testing.assert_allclose(relative, np.array([2, 2, -1, -1, 4, 4, -1, 0.5, 2, -1, 2, 1]) / 2, atol=1e-9)
    dense = select_stress(DESIGN_POSITIONS_M, DENSE_EDGES)
    assert dense.stress_dimension == 3 and dense.lambda_min > single.lambda_min  # more freedom, better


def test_infeasible_graph_gets_a_certificate_and_a_suggestion_that_works() -> None:
    positions, edges = x_braced_grid(3, 4)
    lines: list[str] = []
    result = select_stress(positions, edges, progress=lines.append)
    assert not result.feasible and result.certificate is not None and lines
    Y = result.certificate
    assert np.linalg.eigvalsh(Y)[0] > -1e-9 and np.trace(Y) == pytest.approx(1.0)
    basis = np.linalg.svd(equilibrium_matrix(positions, edges))[2][np.linalg.matrix_rank(
        equilibrium_matrix(positions, edges)):]
    for b in basis:  # every stress of the graph is orthogonal to the certificate
        assert abs(float(np.sum(stress_matrix(positions, edges, b) * Y))) < 1e-5
    extra = suggest_edges(positions, edges, Y)
    assert extra and not set(extra) & set(edges)
    assert select_stress(positions, (*edges, *extra)).feasible


def test_build_graph_names_the_edges_to_add() -> None:
    positions = grid(3, 3)
    idx = lambda r, c: 3 * r + c  # noqa: E731
    edges = [(idx(r, c), idx(r, c + 1)) for r in range(3) for c in range(2)]
    edges += [(idx(r, c), idx(r + 1, c)) for r in range(2) for c in range(3)]
    edges += [(0, 4), (2, 4), (4, 6), (4, 8)]  # spokes to the centre: the 3 x 3 grid of the issue
    config = FormationConfig(positions_m=positions, leaders=(0, 2, 6), edges=tuple(edges))
    with pytest.raises(FormationError, match=r"Adding the \d+ edge\(s\) ") as info:
        build_graph(build_shape(config))
    message = str(info.value)
    pairs = message.split("Adding the ")[1].split(" makes", maxsplit=1)[0].split(") ", 1)[1]
    added = [tuple(int(v) - 1 for v in p.strip("[] ").split(",")) for p in pairs.split("], [")]
    fixed = FormationConfig(positions_m=positions, leaders=(0, 2, 6), edges=(*config.edges, *added))
    build_graph(build_shape(fixed))


def test_low_degree_is_refused_with_the_edges_that_fix_it() -> None:
    config = FormationConfig(positions_m=grid(2, 3), leaders=(0, 2, 3),
                             edges=((0, 1), (1, 2), (3, 4), (4, 5), (0, 3), (1, 4), (2, 5), (0, 4)))
    with pytest.raises(FormationError, match=r"vehicle 3 \(degree 2\): add \[3, 5\]"):
        build_shape(config)


@pytest.mark.parametrize("count", [3, 5])
def test_leaders_only_formations_need_no_graph(count: int) -> None:
    positions = ring(count, 3.0)
    config = complete_design(FormationConfig(positions_m=positions, leaders=tuple(range(count))))
    graph = build_graph(build_shape(config))
    assert graph.gain.shape == (0, count) and not graph.shape.followers
    np.testing.assert_array_equal(graph.complete(positions), positions)
    assert check_stability(graph, ControlConfig()) == 0.0
    three = complete_design(FormationConfig(positions_m=ring(3, 3.0)))
    assert three.leaders == (0, 1, 2) and three.followers == ()
