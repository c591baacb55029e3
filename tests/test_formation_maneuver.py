"""The offline maneuver on hand-made tapes: corridor certificate, re-plan requests, paper mode, speeds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavformation.config import MotionConfig, planner_inflation_m
from mavformation.formation.maneuver import ReplanRequest, build_maneuver, paper_scale_floor
from mavformation.formation.metrics import min_separation_m
from mavformation.formation.shape import build_shape
from mavformation.formation.stress import build_graph
from mavformation.formation.trajectory import Maneuver, maneuver_summary, references_to_json
from mavformation.geometry import rectangle
from mavformation.world import Bounds, World
from tests.formation_cases import arc_tape, design_config, gap_world, straight_tape

CONFIG = design_config()
SHAPE = build_shape(CONFIG)
GRAPH = build_graph(SHAPE)
MOTION = MotionConfig()
GAP_WIDTH_M = 4.5  # needs s⊥ = (2.25 - 0.8) / 2 = 0.725


@pytest.fixture(scope="module")
def corridor() -> tuple[World, Maneuver]:
    world = gap_world(GAP_WIDTH_M)
    maneuver = build_maneuver(world, straight_tape((5.0, 0.0), 50.0), SHAPE, CONFIG, MOTION)
    assert isinstance(maneuver, Maneuver)
    return world, maneuver


def test_corridor_footprint_is_certified_at_every_station(corridor: tuple[World, Maneuver]) -> None:
    world, maneuver = corridor
    assert maneuver.certified
    r_safe = CONFIG.safety_radius_m
    inner = world.bounds.shrink(r_safe)
    for targets in maneuver.station_targets_m[::3]:
        assert world.polygon_distance(targets) >= r_safe - 1e-9
        assert bool(np.all(inner.contains(targets)))
        assert min_separation_m(targets) >= CONFIG.pair_distance_m - 1e-9  # d_sep + the pair margin
    assert float(np.min(maneuver.footprint_clearance_m)) >= r_safe - 1e-9


def test_corridor_squeezes_laterally_only_in_the_passage(corridor: tuple[World, Maneuver]) -> None:
    _, maneuver = corridor
    x = maneuver.center_m[:, 0]
    inside = (x > 26.0) & (x < 34.0)
    assert float(np.max(maneuver.s_perp[inside])) == pytest.approx(0.725, abs=0.01)
    assert float(np.min(maneuver.s_perp)) >= CONFIG.s_perp_floor
    np.testing.assert_allclose(maneuver.s_perp[(x < 10.0) | (x > 50.0)], 1.0, atol=1e-12)
    np.testing.assert_allclose(maneuver.s_par, 1.0, atol=1e-12)
    # slope limit k_s = ṡ_max / v_ref holds along σ
    slope = np.abs(np.diff(maneuver.s_perp)) / np.diff(maneuver.sigma_m)
    assert float(np.max(slope)) <= MOTION.max_scale_rate_1_s / MOTION.cruise_speed_m_s + 1e-6


def _property_maneuvers() -> dict[str, Maneuver]:
    """Both shape modes, on a straight passage and on a curve (rotation and squeeze at once)."""
    cases = {
        "corridor straight": (gap_world(GAP_WIDTH_M), straight_tape((5.0, 0.0), 50.0), CONFIG),
        "paper straight": (gap_world(GAP_WIDTH_M), straight_tape((5.0, 0.0), 50.0),
                           design_config(shape_mode="paper")),
        "corridor arc": (World(Bounds(-40.0, 40.0, -40.0, 40.0), (rectangle((0.0, 0.0), (16.0, 16.0)),)),
                         arc_tape((0.0, 0.0), 14.0, 0.0, np.pi), CONFIG),
    }
    out = {}
    for name, (world, tape, config) in cases.items():
        built = build_maneuver(world, tape, SHAPE, config, MOTION)
        assert isinstance(built, Maneuver), name
        out[name] = built
    return out


_PROPERTY_MANEUVERS = _property_maneuvers()


def test_the_curved_property_case_rotates_and_squeezes() -> None:
    arc = _PROPERTY_MANEUVERS["corridor arc"]
    assert float(np.ptp(arc.theta_rad)) > 3.0 and float(np.min(arc.s_perp)) < 0.95


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(sorted(_PROPERTY_MANEUVERS)), st.floats(min_value=0.0, max_value=1.0))
def test_maneuver_targets_are_affine_images_of_the_nominal_shape(name: str, fraction: float) -> None:
    maneuver = _PROPERTY_MANEUVERS[name]
    ref = maneuver.reference_at_time(fraction * maneuver.duration_s)
    lifted = np.hstack([SHAPE.positions_m, np.ones((7, 1))])
    fit, *_ = np.linalg.lstsq(lifted, ref.position_m, rcond=None)
    np.testing.assert_allclose(lifted @ fit, ref.position_m, atol=1e-9)
    assert abs(float(np.linalg.det(fit[:2]))) > 0.1  # a non-degenerate image (det A = s∥ s⊥)
    np.testing.assert_allclose(GRAPH.follower_targets(ref.position_m[:3]), ref.position_m[3:], atol=1e-9)
    np.testing.assert_allclose(GRAPH.follower_targets(ref.velocity_m_s[:3]), ref.velocity_m_s[3:], atol=1e-9)
    np.testing.assert_allclose(GRAPH.follower_targets(ref.acceleration_m_s2[:3]), ref.acceleration_m_s2[3:],
                               atol=1e-8)


@pytest.mark.parametrize("name", sorted(_PROPERTY_MANEUVERS))
def test_a_horizon_of_targets_equals_the_targets_one_time_at_a_time(name: str) -> None:
    maneuver = _PROPERTY_MANEUVERS[name]
    times = np.linspace(-2.0, maneuver.duration_s + 2.0, 97)  # both ends clipped, as at run time
    one_by_one = np.stack([maneuver.targets_at(maneuver.progress(float(t)).sigma_m) for t in times])
    np.testing.assert_allclose(maneuver.targets_at_times(times), one_by_one, rtol=0.0, atol=1e-12)


def test_too_narrow_passage_asks_for_a_replan_with_obstacles_at_the_bad_stations() -> None:
    result = build_maneuver(gap_world(2.6), straight_tape((5.0, 0.0), 50.0), SHAPE, CONFIG, MOTION)
    assert isinstance(result, ReplanRequest)
    assert result.reason == "formation_infeasible" and result.extra_obstacles
    for circle, station in zip(result.extra_obstacles, result.stations_m, strict=True):
        assert circle.radius_m == 3.0
        assert 20.0 <= float(circle.center_xy_m[0]) <= 40.0
        assert station == pytest.approx(circle.center_xy_m[0] - 5.0)


def test_speed_profile_respects_every_rate_limit_on_an_arc() -> None:
    world = World(Bounds(-40.0, 40.0, -40.0, 40.0), ())
    tape = arc_tape((0.0, 0.0), 3.0, 0.0, np.pi)  # tight: v = min(sqrt(a_lat R), ω R) = 1.5 → 1.5 m/s cap
    maneuver = build_maneuver(world, tape, SHAPE, CONFIG, MOTION)
    assert isinstance(maneuver, Maneuver)
    v = maneuver.speed_m_s
    assert v[0] == 0.0 and v[-1] == 0.0 and float(np.max(v)) <= MOTION.cruise_speed_m_s
    assert float(np.max(v**2 / 3.0)) <= MOTION.max_lateral_accel_m_s2 + 1e-9
    assert float(np.max(v / 3.0)) <= MOTION.max_rotation_rate_rad_s + 1e-9
    accel = np.diff(v**2) / (2.0 * np.diff(maneuver.sigma_m))
    assert float(np.max(np.abs(accel))) <= MOTION.max_accel_m_s2 + 1e-9
    assert maneuver.duration_s > maneuver.length_m / MOTION.cruise_speed_m_s


def test_paper_mode_scales_uniformly_with_the_obstacle_distance() -> None:
    config = design_config(shape_mode="paper")
    maneuver = build_maneuver(gap_world(14.0), straight_tape((5.0, 0.0), 50.0), SHAPE, config, MOTION)
    assert isinstance(maneuver, Maneuver) and not maneuver.certified
    np.testing.assert_array_equal(maneuver.s_par, maneuver.s_perp)
    assert float(np.min(maneuver.s_perp)) == pytest.approx(7.0 / config.kd_max_m, abs=0.02)
    np.testing.assert_allclose(maneuver.s_perp[[0, -1]], 1.0, atol=1e-12)
    # about the leader centroid: at σ = 0 the leader centroid sits on the tape start
    np.testing.assert_allclose(maneuver.station_targets_m[0, :3].mean(axis=0), [5.0, 0.0], atol=1e-9)


def test_paper_mode_floor_keeps_the_separation_not_the_spec_sc_min() -> None:
    # d/kd_max = 2.25/8 and sc_min = 0.375 would put the 2 m pairs 0.75 m apart; the floor is the
    # uniform scale keeping d_sep + margin = 1.6 m, i.e. 0.8, and the footprint is measured, not repaired
    config = design_config(shape_mode="paper")
    assert config.sc_min == 0.375
    assert paper_scale_floor(SHAPE, config) == pytest.approx(0.8)
    maneuver = build_maneuver(gap_world(4.5), straight_tape((5.0, 0.0), 50.0), SHAPE, config, MOTION)
    assert isinstance(maneuver, Maneuver) and not maneuver.certified
    assert float(np.min(maneuver.s_perp)) == pytest.approx(0.8)
    assert float(np.min(maneuver.separation_m)) == pytest.approx(config.pair_distance_m)
    assert float(np.min(maneuver.footprint_clearance_m)) < config.safety_radius_m  # uncertified: touches
    assert paper_scale_floor(SHAPE, design_config(shape_mode="paper", sc_min=0.9)) == 0.9


def test_progress_law_pauses_when_the_leaders_lag(corridor: tuple[World, Maneuver]) -> None:
    _, maneuver = corridor
    start = maneuver.progress(5.0)
    assert maneuver.advance(start, 0.1, 0.05).time_s == pytest.approx(5.05)
    assert maneuver.advance(start, 0.65, 0.05).time_s == pytest.approx(5.025)
    paused = maneuver.advance(start, 2.0, 0.05)
    assert paused.time_s == 5.0 and paused.sigma_dot_m_s == 0.0


def test_summary_and_json_references(corridor: tuple[World, Maneuver]) -> None:
    _, maneuver = corridor
    summary = maneuver_summary(maneuver)
    assert summary["s_perp_min"] == pytest.approx(0.725, abs=0.01)
    assert summary["s_perp_max"] == pytest.approx(1.0)
    assert summary["min_footprint_clearance_m"] >= CONFIG.safety_radius_m - 1e-9
    assert summary["min_separation_m"] >= CONFIG.pair_distance_m - 1e-9
    doc = references_to_json(maneuver, 1.0)
    assert len(doc["vehicles"]) == 7  # type: ignore[arg-type]
    assert len(doc["time_s"]) == len(doc["vehicles"][0]["position_m"])  # type: ignore[arg-type, index]


def test_a_wall_at_the_tape_end_is_repaired_by_longitudinal_compression() -> None:
    # The tape ends 3.5 m before a wall: the nose vehicle (3 m ahead of r_c) must pull in, which lateral
    # squeezing cannot do, so the repair bisects s∥ (3 s∥ + r_safe <= 3.5 -> s∥ <= 0.9).
    world = World(Bounds(0.0, 60.0, -20.0, 20.0), (rectangle((48.5, 0.0), (10.0, 30.0)),))
    maneuver = build_maneuver(world, straight_tape((5.0, 0.0), 35.0), SHAPE, CONFIG, MOTION)
    assert isinstance(maneuver, Maneuver)
    assert float(maneuver.s_par[-1]) == pytest.approx(0.9, abs=0.01)
    assert float(np.min(maneuver.s_par)) >= CONFIG.s_par_floor
    assert float(np.min(maneuver.footprint_clearance_m)) >= CONFIG.safety_radius_m - 1e-9
    assert world.polygon_distance(maneuver.station_targets_m[-1]) >= CONFIG.safety_radius_m - 1e-9


def test_pair_margin_sets_the_scale_floors_and_the_planner_inflation() -> None:
    # docs/algorithms.md §4.4: the 4 m lateral pairs (2-3, 4-5, 6-7) bind s⊥, the 2 m longitudinal ones s∥
    assert CONFIG.pair_distance_m == pytest.approx(1.6)
    assert (CONFIG.s_par_floor, CONFIG.s_perp_floor) == pytest.approx((0.80, 0.40))
    assert planner_inflation_m(CONFIG) == pytest.approx(0.40 * 2.0 + 0.80)
    assert SHAPE.min_separation_m(CONFIG.s_par_floor, CONFIG.s_perp_floor) == pytest.approx(1.6)
    # no margin: the spec's separation limits 0.375 / 0.75 and ρ_infl = 1.55 m
    bare = design_config(separation_margin_m=0.0)
    assert (bare.s_par_floor, bare.s_perp_floor) == pytest.approx((0.75, 0.375))
    assert planner_inflation_m(bare) == pytest.approx(1.55)
    # the user's floors are hard floors: the effective floor is the larger one
    firm = design_config(s_perp_min=0.5, s_par_min=0.9)
    assert (firm.s_par_floor, firm.s_perp_floor) == pytest.approx((0.9, 0.5))
    assert planner_inflation_m(firm) == pytest.approx(1.8)
    with pytest.raises(ValueError, match="vehicles 2 and 4 are closer than"):
        _ = design_config(separation_margin_m=0.6).s_perp_floor  # 2.1 m > the nominal 2 m spacing
    with pytest.raises(ValueError, match="separation_margin_m"):
        design_config(separation_margin_m=-0.1)


def test_the_pair_margin_holds_where_the_squeeze_binds() -> None:
    # a 3.25 m gap needs s⊥ <= (1.625 - 0.8) / 2 = 0.4125, just above the 0.40 floor: the squeezed
    # lateral pairs keep d_sep + margin = 1.6 m and the footprint stays certified
    maneuver = build_maneuver(gap_world(3.25), straight_tape((5.0, 0.0), 50.0), SHAPE, CONFIG, MOTION)
    assert isinstance(maneuver, Maneuver)
    assert CONFIG.s_perp_floor <= float(np.min(maneuver.s_perp)) <= 0.4125 + 1e-9
    assert float(np.min(maneuver.separation_m)) >= CONFIG.pair_distance_m - 1e-9
    assert float(np.min(maneuver.footprint_clearance_m)) >= CONFIG.safety_radius_m - 1e-9
    # a 3.15 m gap fits only below the margin (s⊥ <= 0.3875): without it the pairs would be certified
    # at 1.55 m, leaving 5 cm for tracking error; with it the builder asks for a re-plan instead
    narrow = gap_world(3.15)
    assert isinstance(build_maneuver(narrow, straight_tape((5.0, 0.0), 50.0), SHAPE, CONFIG, MOTION),
                      ReplanRequest)
    bare = build_maneuver(narrow, straight_tape((5.0, 0.0), 50.0), SHAPE,
                          design_config(separation_margin_m=0.0), MOTION)
    assert isinstance(bare, Maneuver)
    assert CONFIG.separation_m - 1e-9 <= float(np.min(bare.separation_m)) < CONFIG.pair_distance_m
