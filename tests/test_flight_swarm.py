"""End to end at fleet scale: missions/swarm_50.toml (50 vehicles, generated graph) flown by `fly_mission`
against the simulator subprocess over loopback UDP, and a leaders-only three-vehicle formation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mavformation.mission import load_mission
from tests.flight_cases import flight_positions, fly, read_tlog
from tests.support import MISSIONS

pytestmark = pytest.mark.integration


@pytest.mark.timeout(2400)  # 50 vehicles in lockstep: ~5 min idle, several times that on busy cores
def test_swarm_50_flies_through_the_clutter_keeping_separation(tmp_path: Path) -> None:
    path = MISSIONS / "swarm_50.toml"
    mission = load_mission(path)
    # in lockstep a speed-up is only an upper bound: 50 vehicles run as fast as this box can keep up
    result = fly(tmp_path, path)
    summary = result.summary
    assert summary["success"], summary["outcome"]
    assert summary["min_separation_m"] >= mission.formation.separation_m
    assert summary["min_clearance_m"] > 0.0
    tlog = read_tlog(result.run_dir / "flight.tlog")
    assert len(tlog.positions) == 50
    for xy in flight_positions(tlog, mission.vehicles.home):
        assert float(np.min(mission.world.distance(xy))) > mission.formation.vehicle_radius_m


def test_three_leaders_fly_without_followers(tmp_path: Path) -> None:
    text = (MISSIONS / "u_trap.toml").read_text(encoding="utf-8")
    head, rest = text.split("[formation]\n", 1)
    rest = rest[rest.index("vehicle_radius_m"):]
    three = head + "[formation]\npositions = [[2.0, 0.0], [-1.0, 2.0], [-1.0, -2.0]]\n" + rest
    path = tmp_path / "three.toml"
    path.write_text(three, encoding="utf-8")
    mission = load_mission(path)
    assert mission.formation.leaders == (0, 1, 2) and mission.formation.edges == ()
    summary = fly(tmp_path, path).summary
    assert summary["success"], summary["outcome"]
    assert summary["min_separation_m"] >= mission.formation.separation_m
    assert summary["max_dpf_m"] in (None, 0.0)  # no followers: nothing to be off
