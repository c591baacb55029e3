"""`fly --mode mission` end to end: every vehicle gets its waypoint plan over the mission protocol, the
fleet assembles in OFFBOARD, then flies its missions in AUTO with the ground only watching; judged like
an offboard flight (verdict from every reported position), plus every vehicle's track against its plan
at the same time."""

from __future__ import annotations

from pathlib import Path

import pytest

from mavformation.mission import load_mission
from tests.flight_cases import fly
from tests.support import MISSIONS

pytestmark = pytest.mark.integration
PLAN_TRACKING_M = 1.0  # each vehicle's largest distance from where its plan puts it at that time


@pytest.mark.parametrize("name", ["u_trap", "stair_corridor", "random_dense"])
def test_vehicle_missions_fly_the_formation_safely(tmp_path: Path, name: str) -> None:
    path = MISSIONS / f"{name}.toml"
    mission = load_mission(path)
    summary = fly(tmp_path, path, speedup=8.0, flight={"mode": "mission"}).summary
    assert summary["settings"]["mode"] == "mission"
    assert any("waypoint plans uploaded and verified" in e for e in summary["events"])
    assert any("missions started" in e for e in summary["events"])
    assert summary["success"], summary["outcome"]
    assert summary["min_separation_m"] >= mission.formation.separation_m
    assert summary["min_clearance_m"] > 0.0
    flown = summary["mission_mode"]
    assert flown["duration_s"] == pytest.approx(summary["maneuver"]["duration_s"], abs=3.0)
    assert max(flown["plan_deviation_m"]) <= PLAN_TRACKING_M, flown
