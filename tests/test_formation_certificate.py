"""The batched footprint certificate agrees with the exact reference `World.polygon_distance`.

On the shipped missions' own tapes (sampled stations, random scales down to heavy squeezes) and on
random worlds (Hypothesis) with overlapping, enclosing and enclosed obstacles.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavformation.formation.certificate import FootprintCertifier, pairwise_separation
from mavformation.formation.metrics import min_separation_m
from mavformation.formation.shape import build_shape
from mavformation.formation.trajectory import station_targets
from mavformation.geometry import Circle
from mavformation.mission import load_mission
from mavformation.planning.pipeline import plan_tape
from mavformation.world import Bounds, World
from tests.formation_cases import design_config
from tests.strategies import points, worlds
from tests.support import MISSIONS

OFFSETS = build_shape(design_config()).positions_m - build_shape(design_config()).reference_m


def reference_clearance(world: World, targets: np.ndarray, safety_radius_m: float) -> float:
    """The slow exact definition: 0 outside the shrunk bounds, else the hull's obstacle distance."""
    if not bool(np.all(world.bounds.shrink(safety_radius_m).contains(targets))):
        return 0.0
    return float(world.polygon_distance(targets))


@pytest.mark.parametrize("name", ["u_trap", "stair_corridor", "random_dense"])
def test_fast_certificate_matches_the_exact_reference_on_shipped_tapes(name: str) -> None:
    mission = load_mission(MISSIONS / f"{name}.toml")
    planned = plan_tape(mission.free_space(), mission.start_xy_m, mission.goal_xy_m, mission.planner,
                        np.random.default_rng(mission.planner.seed), time.perf_counter)
    tape = planned.tape
    assert tape is not None
    offsets = build_shape(mission.formation).positions_m - build_shape(mission.formation).reference_m
    r_safe = mission.formation.safety_radius_m
    certifier = FootprintCertifier(mission.world, tape.xy_m, offsets, r_safe, mission.formation.separation_m)
    rng = np.random.default_rng(7)
    stations = np.sort(rng.choice(tape.s_m.size, size=min(120, tape.s_m.size), replace=False))
    s_par = rng.uniform(0.6, 1.0, stations.size)
    s_perp = rng.uniform(0.2, 1.0, stations.size)
    theta = tape.heading_rad[stations] + rng.normal(0.0, 0.3, stations.size)  # off-tangent too
    fast = certifier.clearance(stations, theta, s_par, s_perp)
    targets = station_targets(tape.xy_m[stations], theta, s_par, s_perp, offsets)
    exact = np.array([reference_clearance(mission.world, t, r_safe) for t in targets])
    np.testing.assert_allclose(fast, exact, rtol=0.0, atol=1e-9)
    assert np.any(exact < r_safe) and np.any(exact >= r_safe)  # the sample exercises both verdicts
    passes = certifier.passes(stations, theta, s_par, s_perp)
    separated = np.array([min_separation_m(t) >= mission.formation.separation_m - 1e-9 for t in targets])
    np.testing.assert_array_equal(passes, separated & (exact >= r_safe))


@settings(max_examples=60, deadline=None)
@given(world=worlds(max_obstacles=5), center=points(-12.0, 12.0), theta=st.floats(-np.pi, np.pi),
       s_par=st.floats(0.05, 1.0), s_perp=st.floats(0.05, 1.0))
def test_fast_certificate_matches_the_exact_reference_in_random_worlds(
        world: World, center: np.ndarray, theta: float, s_par: float, s_perp: float) -> None:
    # a few stations around the drawn one, so the per-station feature culling is exercised together
    centers = center + np.array([[0.0, 0.0], [1.5, -0.5], [-3.0, 2.0], [6.0, 6.0]])
    certifier = FootprintCertifier(world, centers, OFFSETS, 0.8, 1.5)
    stations = np.arange(centers.shape[0])
    thetas = theta + 0.4 * stations
    pars, perps = np.full(4, s_par), np.full(4, s_perp)
    fast = certifier.clearance(stations, thetas, pars, perps)
    targets = station_targets(centers, thetas, pars, perps, OFFSETS)
    exact = np.array([reference_clearance(world, t, 0.8) for t in targets])
    np.testing.assert_allclose(fast, exact, rtol=0.0, atol=1e-9)


def test_repair_returns_the_largest_passing_scales_and_flags_infeasible_stations() -> None:
    mission = load_mission(MISSIONS / "stair_corridor.toml")
    # the pinch midpoint of the first junction (4.03 m wide) and the centre of room 0
    centers = np.array([[20.0, 19.25], [13.0, 13.0], [5.5, 13.0]])
    heading = np.array([np.arctan2(1.0, 1.0), 0.0, 0.0])
    certifier = FootprintCertifier(mission.world, centers, OFFSETS, 0.8, 1.5)
    stations = np.arange(3)
    ones = np.ones(3)
    par, perp, feasible = certifier.repair(stations, heading, ones, ones, s_par_min=0.75, s_perp_min=0.375)
    np.testing.assert_array_equal(feasible, [True, True, False])  # a centre 0.5 m from the wall cannot fit
    assert certifier.passes(stations[:2], heading[:2], par[:2], perp[:2]).all()
    assert perp[0] < 0.61 and perp[1] == pytest.approx(1.0, abs=1e-2)
    # one bisection step more would fail: the result is the largest passing scale to 2^-8
    above = np.minimum(perp[:1] + (1.0 - 0.375) / 2**8 * 1.01, 1.0)
    assert not certifier.passes(stations[:1], heading[:1], par[:1], above).any()
    np.testing.assert_allclose(pairwise_separation(OFFSETS, np.ones(1), np.full(1, 0.375)), 1.5)


def test_scales_above_one_are_refused() -> None:
    world = World(Bounds(-20.0, 20.0, -20.0, 20.0), (Circle(np.array([5.0, 5.0]), 1.0),))
    certifier = FootprintCertifier(world, np.zeros((1, 2)), OFFSETS, 0.8, 1.5)
    with pytest.raises(ValueError, match="scales must lie in"):
        certifier.clearance(np.arange(1), np.zeros(1), np.full(1, 1.2), np.ones(1))


@settings(max_examples=40, deadline=None)
@given(st.integers(min_value=2, max_value=60), st.integers(min_value=0, max_value=2**31 - 1))
def test_pairwise_separation_equals_the_full_pair_table(count: int, seed: int) -> None:
    """The pruned pair set gives exactly the brute-force minimum over all N(N-1)/2 pairs, per station."""
    rng = np.random.default_rng(seed)
    offsets = rng.uniform(-15.0, 15.0, (count, 2))
    s_par, s_perp = rng.uniform(0.05, 1.0, 25), rng.uniform(0.05, 1.0, 25)
    i, j = np.triu_indices(count, k=1)
    d = offsets[i] - offsets[j]
    full = np.hypot(s_par[:, None] * d[None, :, 0], s_perp[:, None] * d[None, :, 1]).min(axis=1)
    np.testing.assert_array_equal(pairwise_separation(offsets, s_par, s_perp), full)
