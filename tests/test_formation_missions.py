"""Corridor-mode targets on the shipped stair corridor (ALGORITHMS.md §6.3): certified, separated, s⊥ dips."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from mavformation.bench.formation import count_dips
from mavformation.formation.metrics import min_separation_m
from mavformation.mission import load_mission
from mavformation.scenario import plan_maneuver

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def test_stair_corridor_squeezes_at_each_junction_with_a_certified_footprint() -> None:
    mission = load_mission(MISSIONS / "stair_corridor.toml")
    planned = plan_maneuver(mission, time.perf_counter, shape_mode="corridor")
    maneuver = planned.maneuver
    assert maneuver is not None, planned.reason
    r_safe = mission.formation.safety_radius_m
    inner = mission.world.bounds.shrink(r_safe)
    for targets in maneuver.station_targets_m[::4]:
        assert mission.world.polygon_distance(targets) >= r_safe - 1e-9
        assert bool(np.all(inner.contains(targets)))
        assert min_separation_m(targets) >= mission.formation.pair_distance_m - 1e-9
    s_perp = np.asarray(maneuver.s_perp)
    assert count_dips(s_perp) == 5  # one per junction between the six steps
    # between consecutive dips (inside each step) the formation recovers its nominal width
    below = s_perp < 0.95
    starts = np.flatnonzero(below[1:] & ~below[:-1]) + 1
    ends = np.flatnonzero(~below[1:] & below[:-1]) + 1
    for end, start in zip(ends[:-1], starts[1:], strict=True):
        assert float(np.max(s_perp[end:start])) >= 1.0 - 1e-9
    # the floor 0.40 keeps the 4 m lateral pairs at d_sep + margin; 4 s⊥ + 2 r_safe <= 4.03 m at a junction
    assert mission.formation.s_perp_floor <= float(np.min(s_perp)) <= 0.61
