"""Independent dense check of every benchmark tape: not the certificate, the world's exact distance.

Every family (20 random maps, the U-trap and the corridor with seeds 0..19), both RRT planners, the full
pipeline (shortcut, tightening, certified smoothing, resampling). Each tape is sampled every 0.05 m by
linear interpolation between its samples and every sample must keep the inflation distance from the raw
obstacles by `World.distance` and lie in the shrunk bounds. Tolerance: the tape stores points ON the
curve 0.1 m apart; a chord between them sags inside a bend by at most κ·Δs²/8, which for the
inflation (1.60 m) and the curvatures the smoother produces stays below 1 mm, so 1 mm is allowed on the
interpolated points and 1e-9 m on the stored ones.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mavformation.config import PlannerName
from mavformation.mission import load_mission
from mavformation.planning import repulsion_field
from mavformation.planning.optimal import optimal_path
from mavformation.planning.pipeline import plan_tape
from mavformation.tape import PathTape
from mavformation.world import FreeSpace
from tests.support import MISSIONS

PLANNERS: tuple[PlannerName, ...] = ("bi-rrt", "bi-apf-rrt")
SEEDS = range(20)


def _clock() -> float:
    return 0.0


def _check_tape(tape: PathTape, space: FreeSpace, start: np.ndarray, goal: np.ndarray, what: str) -> None:
    rho = space.rho_m
    np.testing.assert_allclose(tape.xy_m[0], start, atol=1e-9, err_msg=what)
    np.testing.assert_allclose(tape.xy_m[-1], goal, atol=1e-9, err_msg=what)
    stored = space.world.distance(tape.xy_m)
    assert stored.min() >= rho - 1e-9, f"{what}: a stored tape point is {rho - stored.min():.2e} m too close"
    s = np.append(np.arange(0.0, tape.length_m, 0.05), tape.length_m)
    dense = tape.position_at(s)
    d = space.world.distance(dense)
    worst = int(np.argmin(d))
    assert d.min() >= rho - 1e-3, f"{what}: dense point at s={s[worst]:.2f} m is {rho - d.min():.4f} m in"
    assert np.all(space.bounds.contains(dense)), f"{what}: tape leaves the shrunk bounds"
    np.testing.assert_allclose(tape.clearance_m, stored, atol=1e-9, err_msg=f"{what}: reported clearance")


def _cases() -> list[tuple[str, int | None]]:
    return [("random_dense", k) for k in range(20)] + [("u_trap", None), ("stair_corridor", None)]


@pytest.mark.parametrize(("name", "map_index"), _cases(), ids=str)
def test_every_tape_of_every_family_and_seed_is_collision_free(name: str, map_index: int | None) -> None:
    mission = load_mission(MISSIONS / f"{name}.toml", map_index=map_index)
    space = mission.free_space()
    field = repulsion_field(space, mission.planner)
    optimal = optimal_path(space, mission.start_xy_m, mission.goal_xy_m).length_m
    planner_ids = {"bi-rrt": 0, "bi-apf-rrt": 1}
    for planner in PLANNERS:
        config = dataclasses.replace(mission.planner, algorithm=planner)
        # random maps: once per map with the seeds of docs/algorithms.md §8.4; fixed maps: seeds 0..19
        seeds = [np.random.default_rng([map_index, planner_ids[planner]])] if map_index is not None else [
            np.random.default_rng(s) for s in SEEDS]
        for k, rng in enumerate(seeds):
            out = plan_tape(space, mission.start_xy_m, mission.goal_xy_m, config, rng, _clock, field=field)
            what = f"{name} map {map_index} {planner} run {k}"
            assert out.result.succeeded, f"{what}: {out.result.status}"
            assert out.tape is not None
            _check_tape(out.tape, space, mission.start_xy_m, mission.goal_xy_m, what)
            # a feasible path can be at most ~0.1% shorter than the visibility-graph reference
            assert out.tape.length_m >= optimal * 0.998, what
