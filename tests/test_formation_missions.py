"""Corridor-mode targets on the three shipped missions (docs/algorithms.md §8.2–§8.4): certified footprint,
separation, and s⊥ dips at the narrow places that recover to the nominal width in between."""

from __future__ import annotations

import time

import numpy as np
import pytest

from mavformation.bench.formation import MISSIONS as BENCH_MISSIONS
from mavformation.bench.formation import count_dips
from mavformation.formation.metrics import min_separation_m
from mavformation.maneuver_pipeline import plan_maneuver
from mavformation.mission import load_mission
from tests.support import MISSIONS

# junctions of the stair corridor: one per pair of consecutive steps (§8.3); the other maps squeeze at
# trap mouths and obstacle gaps, as many times as their (seeded, deterministic) plans pass one
EXPECTED_DIPS = {"u_trap": 3, "stair_corridor": 5, "random_dense": 5}


@pytest.mark.parametrize("name", list(BENCH_MISSIONS))
def test_corridor_mode_is_certified_separated_and_recovers_between_squeezes(name: str) -> None:
    filename, map_index = BENCH_MISSIONS[name]
    mission = load_mission(MISSIONS / filename, map_index=map_index)
    planned = plan_maneuver(mission, time.perf_counter, shape_mode="corridor")
    maneuver = planned.maneuver
    assert maneuver is not None and maneuver.certified, planned.reason
    r_safe = mission.formation.safety_radius_m
    inner = mission.world.bounds.shrink(r_safe)
    for targets in maneuver.station_targets_m[::4]:
        assert mission.world.polygon_distance(targets) >= r_safe - 1e-9
        assert bool(np.all(inner.contains(targets)))
        assert min_separation_m(targets) >= mission.formation.pair_distance_m - 1e-9
    assert float(np.min(maneuver.footprint_clearance_m)) >= r_safe - 1e-9
    assert float(np.min(maneuver.separation_m)) >= mission.formation.separation_m
    s_perp = np.asarray(maneuver.s_perp)
    dips = count_dips(s_perp)
    assert dips == EXPECTED_DIPS[name]
    # before the first dip, between consecutive dips and after the last one the nominal width returns
    below = s_perp < 0.95
    starts = np.flatnonzero(below[1:] & ~below[:-1]) + 1
    ends = np.flatnonzero(~below[1:] & below[:-1]) + 1
    assert starts.size == ends.size == dips  # no dip is still open at either end of the tape
    for lo, hi in zip((0, *ends), (*starts, s_perp.size), strict=True):
        assert float(np.max(s_perp[lo:hi])) >= 1.0 - 1e-9
    # the floor 0.40 keeps the 4 m lateral pairs at d_sep + margin
    assert float(np.min(s_perp)) >= mission.formation.s_perp_floor - 1e-12
    if name == "stair_corridor":
        assert float(np.min(s_perp)) <= 0.61  # 4 s⊥ + 2 r_safe <= 4.03 m at a junction
