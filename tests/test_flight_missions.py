"""End to end: the U-trap and the stair corridor flown by `fly_mission` against the simulator subprocess
over real loopback UDP, judged by the summary's numbers from telemetry and by the tlog read back with
pymavlink."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from flight_cases import MISSIONS, SAFE_PX4_MODES, flight_positions, fly, read_tlog

from mavformation.bridge.codec import GCS_SYSID
from mavformation.mission import load_mission

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("name", ["u_trap", "stair_corridor"])
def test_mission_flies_safely_end_to_end(tmp_path: Path, name: str) -> None:
    path = MISSIONS / f"{name}.toml"
    mission = load_mission(path)
    result = fly(tmp_path, path)
    summary = result.summary
    assert summary["success"], summary["outcome"]
    assert summary["reason"] == "goal reached"
    # safety from TELEMETRY: no vehicle disk touches an obstacle, separation, formation error
    assert summary["min_clearance_m"] > 0.0
    assert summary["min_separation_m"] >= mission.formation.separation_m
    assert summary["max_dpf_m"] is not None and summary["max_dpf_m"] <= 1.0
    assert summary["vehicles"] and all(v["mode"] == "LAND" for v in summary["vehicles"])
    assert summary["sim_duration_s"] > summary["maneuver"]["duration_s"]
    # the file on disk is the same summary
    on_disk = json.loads((result.run_dir / "summary.json").read_text())
    for key in ("mission", "success", "reason", "sim_duration_s", "wall_s", "min_clearance_m",
                "min_separation_m", "max_dpf_m", "mean_dpf_m", "vehicles"):
        assert on_disk[key] == summary[key]

    tlog = read_tlog(result.run_dir / "flight.tlog")
    sysids = [mission.vehicles.sysid_of(i) for i in range(mission.formation.count)]
    for sysid in sysids:
        assert tlog.counts[(sysid, "LOCAL_POSITION_NED")] > 100
        assert tlog.last_mode[sysid] in SAFE_PX4_MODES
    # our own side of the conversation is in the tlog too
    assert tlog.counts[(GCS_SYSID, "SET_POSITION_TARGET_LOCAL_NED")] > 100 * len(sysids)
    assert tlog.counts[(GCS_SYSID, "HEARTBEAT")] > 0
    # the clearance claim holds for every airborne position pymavlink reads back
    for xy in flight_positions(tlog):
        assert float(np.min(mission.world.distance(xy))) > mission.formation.vehicle_radius_m
