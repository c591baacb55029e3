"""`fly --mode mission` end to end: every vehicle gets its waypoint plan over the mission protocol, the
fleet assembles in OFFBOARD, then flies its missions in AUTO with the ground watching and its mission
guard pausing a vehicle that runs ahead into a pair; judged like an offboard flight (verdict from every
reported position), plus every vehicle's track against its plan at the same time."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from mavformation.mission import load_mission
from mavformation.runtime.simproc import SimOptions
from tests.flight_cases import SPEEDUP, fly
from tests.support import MISSIONS

pytestmark = pytest.mark.integration
PLAN_TRACKING_M = 1.0  # each vehicle's largest distance from where its plan puts it at that time ...
PAUSED_M_S = 2.0  # ... plus this much per second the guard held it (it is then behind its plan)


def check(summary: dict[str, Any], name: str) -> None:
    mission = load_mission(MISSIONS / f"{name}.toml")
    assert summary["settings"]["mode"] == "mission"
    assert any("waypoint plans uploaded and verified" in e for e in summary["events"])
    assert any("missions started" in e for e in summary["events"])
    assert summary["success"], summary["outcome"]
    assert summary["min_separation_m"] >= mission.formation.separation_m
    assert summary["min_clearance_m"] > 0.0
    flown = summary["mission_mode"]
    guard = flown["guard"]
    assert guard["pauses"] == sum(e["action"] == "pause" for e in guard["events"])
    assert len([e for e in summary["events"] if "mission guard: paused" in e]) == guard["pauses"]
    # the plans are flown at the vehicles' progress factor, as the offboard maneuver is
    factor = summary["vehicle_setup"]["progress_limit"]["factor"]
    paused = max(guard["paused_s"].values())
    assert flown["duration_s"] == pytest.approx(summary["maneuver"]["duration_s"] / factor + paused / 2.0,
                                                abs=3.0 + paused / 2.0)
    assert max(flown["plan_deviation_m"]) <= PLAN_TRACKING_M + PAUSED_M_S * paused, flown


@pytest.mark.parametrize("name", ["u_trap", "stair_corridor", "random_dense"])
def test_vehicle_missions_fly_the_formation_safely(tmp_path: Path, name: str) -> None:
    check(fly(tmp_path, MISSIONS / f"{name}.toml", speedup=SPEEDUP, flight={"mode": "mission"}).summary, name)


def test_ardupilot_vehicle_missions_fly_the_formation_safely(tmp_path: Path) -> None:
    result = fly(tmp_path, MISSIONS / "u_trap.toml", sim=SimOptions(speedup=SPEEDUP, flavour="ardupilot"),
                 flavour="ardupilot", flight={"mode": "mission"})
    check(result.summary, "u_trap")
