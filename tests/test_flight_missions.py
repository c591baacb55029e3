"""End to end: the U-trap and the stair corridor flown by `fly_mission` against the simulator subprocess
over real loopback UDP, judged by the summary's numbers from telemetry and by the tlog read back with
pymavlink; the U-trap also saves flight.rrd (the `fly` default), read back with rerun's RrdReader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mavformation.bridge.codec import GCS_SYSID
from mavformation.mission import load_mission
from tests.flight_cases import SAFE_PX4_MODES, flight_positions, fly, read_tlog
from tests.support import MISSIONS
from tests.telemetry_cases import entity_paths, read_rows

pytestmark = pytest.mark.integration


@pytest.mark.parametrize(("name", "rerun"), [("u_trap", None), ("stair_corridor", ("off",))])
def test_mission_flies_safely_end_to_end(tmp_path: Path, name: str, rerun: tuple[str, ...] | None) -> None:
    path = MISSIONS / f"{name}.toml"
    mission = load_mission(path)
    result = fly(tmp_path, path, rerun=rerun)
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
    # what the sinks cost the control loop, on both clocks, one entry per sink tick
    overhead = on_disk["telemetry_overhead_ms"]
    for clock in ("wall", "cpu"):
        cost = overhead[clock]
        assert cost["ticks"] > 100 and cost["vehicles"] == mission.formation.count
        assert 0.0 <= cost["median_ms"] <= cost["p99_ms"] <= cost["max_ms"] and cost["mean_ms"] > 0.0

    tlog = read_tlog(result.run_dir / "flight.tlog")
    sysids = [mission.vehicles.sysid_of(i) for i in range(mission.formation.count)]
    for sysid in sysids:
        assert tlog.counts[(sysid, "LOCAL_POSITION_NED")] > 100
        assert tlog.last_mode[sysid] in SAFE_PX4_MODES
    # our own side of the conversation is in the tlog too
    assert tlog.counts[(GCS_SYSID, "SET_POSITION_TARGET_LOCAL_NED")] > 100 * len(sysids)
    assert tlog.counts[(GCS_SYSID, "HEARTBEAT")] > 0
    # the clearance claim holds for every airborne position pymavlink reads back
    for xy in flight_positions(tlog, mission.vehicles.home):
        assert float(np.min(mission.world.distance(xy))) > mission.formation.vehicle_radius_m
    if rerun is None:
        _check_recording(result.run_dir / "flight.rrd", mission.formation.count)
    else:
        assert summary["files"]["rrd"] is None and not (result.run_dir / "flight.rrd").exists()


def _check_recording(rrd: Path, count: int) -> None:
    """flight.rrd has both RRT trees of the flown plan and each vehicle's link loss (unimpaired: ~0)."""
    paths = entity_paths(rrd)
    assert {"/world/plan/tree_start", "/world/plan/tree_goal", "/world/plan/tape",
            "/metrics/link/loss"} <= paths
    _, loss = read_rows(rrd, "/metrics/link/loss", "Scalars:scalars")
    rows = np.array(loss, dtype=np.float64)
    assert rows.shape[0] > 100 and rows.shape[1] == count
    assert np.all(np.isfinite(rows[-1])) and float(np.nanmax(rows)) < 0.05
