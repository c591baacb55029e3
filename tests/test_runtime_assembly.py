"""The assembly planner without vehicles: crossing, swapped, scattered and already-placed vehicles, an
obstacle in the way, and the cases with no plan. Every plan is judged on its own samples *and* on a
dense resampling of what the ground would command (`targets_at`), not on the planner's closed form alone."""

from __future__ import annotations

import numpy as np
import pytest

from mavformation.geometry import Circle, Polygon
from mavformation.mission import load_mission
from mavformation.runtime.assembly import (
    DT_S,
    MARGIN_M,
    AssemblyError,
    AssemblyPlan,
    Mover,
    min_pair_distance,
    plan_assembly,
    rest_to_rest,
)
from mavformation.world import Bounds, World
from tests.support import MISSIONS

D_SEP = 1.5
RADIUS = 0.3
REQUIRED = D_SEP + MARGIN_M
MOVER = Mover(speed_m_s=1.5, accel_m_s2=1.0)
OPEN = World(Bounds(-60.0, 60.0, -60.0, 60.0))
SLOTS = load_mission(MISSIONS / "u_trap.toml").formation.positions_m + np.array([30.0, 30.0])


def plan(starts: list[list[float]] | np.ndarray, slots: list[list[float]] | np.ndarray,
         world: World = OPEN) -> AssemblyPlan:
    starts, slots = np.asarray(starts, dtype=float), np.asarray(slots, dtype=float)
    return plan_assembly(starts, slots, [MOVER] * len(starts), separation_m=D_SEP, world=world,
                         vehicle_radius_m=RADIUS, sysids=list(range(1, len(starts) + 1)))


def flown_min_distance(result: AssemblyPlan) -> float:
    """The closest pair over the commanded targets sampled every 10 ms (independent of the closed form)."""
    times = np.arange(0.0, result.duration_s + 0.5, 0.01)
    targets = np.stack([result.targets_at(t) for t in times])
    i, j = np.triu_indices(targets.shape[1], k=1)
    return float(np.min(np.hypot(*(targets[:, i] - targets[:, j]).transpose(2, 0, 1))))


def check(result: AssemblyPlan, starts: np.ndarray | list[list[float]],
          slots: np.ndarray | list[list[float]]) -> None:
    """No jump, every vehicle at its slot, within its limits, and the planned minimum is what is flown."""
    starts, slots = np.asarray(starts, dtype=float), np.asarray(slots, dtype=float)
    np.testing.assert_allclose(result.targets_at(0.0), starts, atol=1e-12)
    np.testing.assert_allclose(result.targets_at(result.duration_s), slots, atol=1e-9)
    assert result.done(result.duration_s) and not result.done(result.duration_s - DT_S)
    velocity = np.diff(result.tracks_m, axis=1) / DT_S
    assert float(np.max(np.hypot(*velocity.transpose(2, 0, 1)))) <= MOVER.speed_m_s + 1e-9
    assert float(np.max(np.hypot(*(np.diff(velocity, axis=1) / DT_S).transpose(2, 0, 1)))) \
        <= MOVER.accel_m_s2 + 1e-6
    assert flown_min_distance(result) >= result.min_separation_m - 1e-9
    assert flown_min_distance(result) <= result.min_separation_m + 0.02  # the closed form is the minimum
    commands = result.commands(result.duration_s)
    np.testing.assert_allclose(commands.velocity_m_s, 0.0)


def test_two_linearly_moving_points_closest_approach_in_closed_form() -> None:
    a = np.array([[0.0, 0.0], [10.0, 0.0]])  # along x through the origin ...
    b = np.array([[5.0, -5.0], [5.0, 5.0]])  # ... b along x = 5: both at (5, 0) halfway
    assert min_pair_distance(a, b) == pytest.approx(0.0, abs=1e-12)
    assert min_pair_distance(a, b + np.array([0.0, 3.0])) == pytest.approx(3.0 / np.sqrt(2.0))


def test_the_rest_to_rest_leg_stays_within_the_limits_and_arrives() -> None:
    for length in (0.3, 2.0, 25.0):  # triangle, just about, trapezoid
        leg = rest_to_rest(np.zeros(2), np.array([length, 0.0]), MOVER)
        speed = np.diff(leg[:, 0]) / DT_S
        assert leg[-1, 0] == length and np.all(speed >= 0.0)
        assert np.max(speed) <= MOVER.speed_m_s + 1e-12
        assert np.max(np.abs(np.diff(speed))) / DT_S <= MOVER.accel_m_s2 + 1e-9


def test_crossing_vehicles_are_kept_apart() -> None:
    starts, slots = [[0.0, 0.0], [10.0, 0.0]], [[10.0, 10.0], [0.0, 10.0]]  # straight lines meet halfway
    straight = np.stack([starts, slots], axis=1)  # (vehicle, [from, to], xy)
    assert min_pair_distance(straight[0], straight[1]) < 0.01  # flown straight and together they collide
    result = plan(starts, slots)
    check(result, starts, slots)
    assert result.min_separation_m >= REQUIRED - 1e-9


def test_a_search_out_of_time_gives_the_straight_moves_marked_as_such() -> None:
    """Past its budget the planner stops searching: straight moves at once, flagged for the summary (the
    guard keeps the pairs apart in flight); the crossing pair then meets halfway, and the plan says so."""
    starts, slots = [[0.0, 0.0], [10.0, 0.0]], [[10.0, 10.0], [0.0, 10.0]]
    result = plan_assembly(np.array(starts), np.array(slots), [MOVER] * 2, separation_m=D_SEP, world=OPEN,
                           vehicle_radius_m=RADIUS, sysids=[1, 2], budget_s=0.0)
    assert result.searched_out and result.as_dict()["searched_out"] is True
    assert result.min_separation_m < 0.01 and result.wait_s == 0.0 and result.sidesteps == 0
    np.testing.assert_allclose(result.tracks_m[:, -1], slots)
    assert not plan(starts, slots).searched_out


def test_swapped_vehicles_sidestep_and_pass() -> None:
    starts, slots = [[0.0, 0.0], [10.0, 0.0]], [[10.0, 0.0], [0.0, 0.0]]
    result = plan(starts, slots)
    check(result, starts, slots)
    assert result.min_separation_m >= REQUIRED - 1e-9
    assert result.sidesteps >= 1


def test_a_swapped_pair_inside_the_formation() -> None:
    starts = SLOTS.copy()
    starts[[1, 4]] = starts[[4, 1]]
    result = plan(starts, SLOTS)
    check(result, starts, SLOTS)
    assert result.min_separation_m >= min(REQUIRED, float(_closest(SLOTS))) - 1e-9


def _closest(points: np.ndarray) -> float:
    d = np.hypot(*(points[:, None] - points[None]).transpose(2, 0, 1))
    return float(np.min(d[np.triu_indices(len(points), k=1)]))


@pytest.mark.parametrize("seed", range(6))
def test_scattered_homes_assemble_into_the_formation(seed: int) -> None:
    rng = np.random.default_rng(seed)
    starts = rng.uniform(5.0, 55.0, (len(SLOTS), 2))  # homes scattered over 50 m, as --origin-scatter-m 50
    while _closest(starts) < D_SEP:
        starts = rng.uniform(5.0, 55.0, (len(SLOTS), 2))
    result = plan(starts, SLOTS)
    check(result, starts, SLOTS)
    assert result.min_separation_m >= min(REQUIRED, _closest(SLOTS), _closest(starts)) - 1e-9


def test_a_take_off_line_reversed_into_a_line() -> None:
    starts = [[3.0 * i, 0.0] for i in range(7)]
    slots = [[18.0 - 3.0 * i, 0.0] for i in range(7)]  # every vehicle's slot is another's start
    result = plan(starts, slots)
    check(result, starts, slots)
    assert result.min_separation_m >= REQUIRED - 1e-9


def test_a_vehicle_starting_at_its_slot_in_the_others_way() -> None:
    starts = [[0.0, 0.0], [10.0, 10.0], [5.0, 5.0]]
    slots = [[10.0, 10.0], [0.0, 0.0], [5.0, 5.0]]  # the third is where the other two cross
    result = plan(starts, slots)
    check(result, starts, slots)
    assert result.min_separation_m >= REQUIRED - 1e-9


def test_a_pillar_on_the_straight_line_is_flown_around() -> None:
    world = OPEN.with_obstacles([Circle(np.array([10.0, 0.0]), 2.0)])
    starts, slots = [[0.0, 0.0], [0.0, 5.0]], [[20.0, 0.0], [20.0, 5.0]]
    result = plan(starts, slots, world)
    check(result, starts, slots)
    dense = np.stack([result.targets_at(t) for t in np.arange(0.0, result.duration_s, 0.01)])
    assert float(np.min(world.distance(dense.reshape(-1, 2)))) >= RADIUS + 0.3 - 1e-9


def test_a_long_wall_between_take_off_and_slots_is_flown_round() -> None:
    wall = Polygon(np.array([[10.0, -20.0], [11.0, -20.0], [11.0, 20.0], [10.0, 20.0]]))
    world = OPEN.with_obstacles([wall])  # no via point 6 m off the straight line clears it
    starts, slots = [[0.0, 0.0], [0.0, 4.0]], [[20.0, 4.0], [20.0, 0.0]]  # and the two cross behind it
    result = plan(starts, slots, world)
    check(result, starts, slots)
    assert result.min_separation_m >= REQUIRED - 1e-9
    dense = np.stack([result.targets_at(t) for t in np.arange(0.0, result.duration_s, 0.01)])
    assert float(np.min(world.distance(dense.reshape(-1, 2)))) >= RADIUS + 0.3 - 1e-9


def test_a_slot_inside_an_obstacle_has_no_plan() -> None:
    world = OPEN.with_obstacles([Circle(np.array([20.0, 0.0]), 3.0)])
    with pytest.raises(AssemblyError, match=r"no collision-free move for sysid 1 from \(0.0, 0.0\) to its"):
        plan([[0.0, 0.0], [0.0, 5.0]], [[20.0, 0.0], [20.0, 5.0]], world)


def test_slots_closer_than_d_sep_have_no_plan() -> None:
    with pytest.raises(AssemblyError, match=r"slots of sysids 1 and 2 are 0.50 m apart, below d_sep 1.5 m"):
        plan([[0.0, 0.0], [10.0, 0.0]], [[5.0, 0.0], [5.5, 0.0]])
