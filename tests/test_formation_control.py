"""Control laws and their discrete stability check (docs/algorithms.md §6.1–§6.3)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from mavformation.bench.ideal_fleet import FlightResult, fly_ideal
from mavformation.config import ControlConfig, MotionConfig
from mavformation.errors import StabilityError
from mavformation.formation.control import (
    FormationController,
    check_stability,
    closed_loop_spectral_radius,
    derated_gains,
)
from mavformation.formation.maneuver import build_maneuver
from mavformation.formation.metrics import formation_error_m
from mavformation.formation.shape import build_shape
from mavformation.formation.stress import build_graph
from mavformation.formation.trajectory import Maneuver
from tests.formation_cases import design_config, gap_world, straight_tape

CONFIG = design_config()
GRAPH = build_graph(build_shape(CONFIG))
WORLD = gap_world(4.5)


def _passage_maneuver() -> Maneuver:
    built = build_maneuver(WORLD, straight_tape((5.0, 0.0), 50.0), GRAPH.shape, CONFIG, MotionConfig())
    assert isinstance(built, Maneuver)
    return built


MANEUVER = _passage_maneuver()


@functools.cache  # the ideal fleet is deterministic: each law's flight is flown once for every test
def _flown(law: str) -> FlightResult:
    """The passage flown by the ideal fleet with `law` and its derated gains."""
    return fly_ideal(FormationController(GRAPH, MANEUVER, derated_gains(GRAPH, ControlConfig(), law)), WORLD,
                     vehicle_radius_m=CONFIG.vehicle_radius_m)

# §6.3: (dt, law, k_p, k_v) -> spectral radius of the semi-implicit Euler loop, no telemetry delay.
TABLE = [
    (0.100, "feedforward", 1.0, 2.0, 1.144), (0.100, "consensus", 1.0, 2.0, 7.52),
    (0.100, "consensus", 0.25, 0.5, 1.093),
    (0.050, "feedforward", 1.0, 2.0, 1.032), (0.050, "consensus", 1.0, 2.0, 3.16),
    (0.050, "consensus", 0.25, 0.5, 0.987),
    (0.020, "feedforward", 1.0, 2.0, 0.986), (0.020, "consensus", 1.0, 2.0, 0.990),
    (0.020, "consensus", 0.25, 0.5, 0.995),
    (0.010, "feedforward", 1.0, 2.0, 0.993), (0.010, "consensus", 1.0, 2.0, 0.995),
    (0.010, "consensus", 0.25, 0.5, 0.998),
]


@pytest.mark.parametrize(("dt", "law", "kp", "kv", "expected"), TABLE)
def test_spectral_radius_reproduces_the_table_of_section_4_1_5(dt: float, law: str, kp: float, kv: float,
                                                               expected: float) -> None:
    rho = closed_loop_spectral_radius(GRAPH, law, kp=kp, kv=kv, loop_dt_s=dt,  # type: ignore[arg-type]
                                      integration_dt_s=dt, delay_ticks=0, discretisation="semi_implicit")
    assert rho == pytest.approx(expected, abs=0.006 * max(1.0, expected))
    assert (rho < 1.0) == (expected < 1.0)


def test_default_configuration_is_stable_and_unstable_ones_are_rejected_with_numbers() -> None:
    assert check_stability(GRAPH, ControlConfig()) < 1.0  # target law at 20 Hz, one tick of delay
    for law in ("consensus", "feedforward"):
        with pytest.raises(StabilityError, match=r"spectral radius 1\.\d+ >= 1 at 20 Hz") as caught:
            FormationController(GRAPH, MANEUVER, ControlConfig(follower_law=law))
        assert "k_p=1" in str(caught.value) and "1 tick(s)" in str(caught.value)
    # derated gains make both acceleration laws stable at 20 Hz with one tick of delay
    for law in ("consensus", "feedforward"):
        slow = ControlConfig(follower_law=law, follower_kp=0.25, follower_kv=1.0)  # type: ignore[arg-type]
        assert FormationController(GRAPH, MANEUVER, slow).spectral_radius < 1.0
    # and a longer delay breaks the derated consensus law again
    with pytest.raises(StabilityError):
        check_stability(GRAPH, ControlConfig(follower_law="consensus", follower_kp=0.25, follower_kv=1.0,
                                             measurement_delay_ticks=2))


def test_target_law_commands_the_followers_onto_the_leaders_affine_image() -> None:
    controller = FormationController(GRAPH, MANEUVER, ControlConfig())
    state = controller.initial_state()
    rng = np.random.default_rng(5)
    p = np.array(MANEUVER.targets_at(0.0)) + rng.normal(scale=0.2, size=(7, 2))
    v = rng.normal(scale=0.1, size=(7, 2))
    a = np.zeros((7, 2))
    state, cmd = controller.step(state, 0.0, p, v, a)
    age = 1.0 / 20.0
    np.testing.assert_allclose(cmd.position_m[3:], GRAPH.follower_targets(p[:3] + v[:3] * age), atol=1e-12)
    np.testing.assert_allclose(cmd.velocity_m_s[3:], GRAPH.follower_targets(v[:3]), atol=1e-12)
    leader_targets = MANEUVER.targets_at(state.progress.sigma_m)[:3]
    np.testing.assert_allclose(cmd.position_m[:3], leader_targets, atol=1e-12)
    assert formation_error_m(GRAPH, np.array(cmd.position_m), p[:3] + v[:3] * age) < 1e-12
    with pytest.raises(ValueError, match="positions_m"):
        controller.step(state, 0.05, p[:6], v, a)


def test_ideal_closed_loop_holds_the_formation_through_the_passage() -> None:
    result = _flown("target")  # the default law, whose gains derating leaves as they are (test below)
    assert result.success, result
    assert result.max_dpf_m <= 0.5
    assert result.min_separation_m >= CONFIG.separation_m
    assert result.min_clearance_m >= CONFIG.safety_radius_m - CONFIG.tracking_margin_m


def test_derating_picks_the_most_stable_gains_and_keeps_k_p_for_consensus() -> None:
    # consensus is unstable at 20 Hz through k_v alone (k_v λ_max over the held neighbour telemetry):
    # halving k_v suffices, and keeping k_p = 1 keeps its steady error under acceleration 4x smaller
    assert derated_gains(GRAPH, ControlConfig(), "target") == ControlConfig()  # stable: unchanged
    chosen = {}
    for law in ("consensus", "feedforward"):
        control = derated_gains(GRAPH, ControlConfig(), law)
        assert control.follower_law == law
        chosen[law] = (control.follower_kp, control.follower_kv)
        rho = check_stability(GRAPH, control)
        for j in range(4):
            for k in range(4):
                other = closed_loop_spectral_radius(GRAPH, law, kp=1.0 / 4**j, kv=2.0 / 2**k,
                                                    loop_dt_s=0.05, integration_dt_s=0.01, delay_ticks=1)
                assert rho <= other + 1e-12
    assert chosen == {"consensus": (1.0, 1.0), "feedforward": (0.25, 1.0)}
    with pytest.raises(StabilityError, match="spectral radius"):
        derated_gains(GRAPH, ControlConfig(rate_hz=2.5), "consensus")  # 0.4 s ticks: nothing is stable


def test_every_law_flies_the_passage_with_its_derated_gains_target_best() -> None:
    errors = {}
    for law in ("consensus", "feedforward", "target"):
        result = _flown(law)
        assert result.success, (law, result)
        # the flight settles on the goal instead of stopping a fixed time after the maneuver
        assert result.goal_error_m <= 1.0 and result.duration_s >= MANEUVER.duration_s + 3.0
        errors[law] = result.max_dpf_m
    assert errors["target"] < min(errors["consensus"], errors["feedforward"])
    # the ideal fleet is deterministic: these are the laws' δpf on this passage (a change in a law, its
    # derating or the maneuver moves them)
    assert errors == pytest.approx({"consensus": 1.328, "feedforward": 1.228, "target": 0.058}, abs=5e-3)
