"""End to end: the U-trap and the stair corridor flown by `fly_mission` against the simulator subprocess
over real loopback UDP, judged by the summary's numbers from telemetry and by the tlog read back with
pymavlink; the U-trap also saves flight.rrd (the `fly` default), read back with rerun's RrdReader; and
`mavformation report` reads each flight's run directory."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mavformation.bridge.codec import GCS_SYSID
from mavformation.cli import main
from mavformation.mission import load_mission
from tests.flight_cases import SAFE_PX4_MODES, flight_positions, fly, read_tlog
from tests.support import MISSIONS, LineReader, free_tcp_port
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
    for xy in flight_positions(tlog):
        assert float(np.min(mission.world.distance(xy))) > mission.formation.vehicle_radius_m
    if rerun is None:
        _check_recording(result.run_dir / "flight.rrd", mission.formation.count)
    else:
        assert summary["files"]["rrd"] is None and not (result.run_dir / "flight.rrd").exists()
    _check_report(result.run_dir, summary)


def _check_report(run_dir: Path, summary: dict[str, object]) -> None:
    """`mavformation report` on the flight's own run directory: its table is the summary's numbers."""
    assert main(["report", str(run_dir)]) == 0
    text = (run_dir / "report.md").read_text(encoding="utf-8")
    assert "Numbers from summary.json." in text and "| success | True |" in text
    for label, key in (("max δpf actual, t > 10 s into the maneuver", "max_dpf_m"),
                       ("mean δpf actual, t > 10 s into the maneuver", "mean_dpf_m"),
                       ("min clearance, closest vehicle disk", "min_clearance_m"),
                       ("min separation", "min_separation_m")):
        assert f"| {label} [m] | {summary[key]:.3f} |" in text, label
    for image in ("map.png", "signals.png"):
        assert (run_dir / image).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _check_recording(rrd: Path, count: int) -> None:
    """flight.rrd has both RRT trees of the flown plan and each vehicle's link loss (unimpaired: ~0)."""
    paths = entity_paths(rrd)
    assert {"/world/plan/tree_start", "/world/plan/tree_goal", "/world/plan/tape",
            "/metrics/link/loss"} <= paths
    _, loss = read_rows(rrd, "/metrics/link/loss", "Scalars:scalars")
    rows = np.array(loss, dtype=np.float64)
    assert rows.shape[0] > 100 and rows.shape[1] == count
    assert np.all(np.isfinite(rows[-1])) and float(np.nanmax(rows)) < 0.05


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # `rerun --save` streams, writes no footer
def test_fly_rerun_connect_streams_the_flight_to_a_listening_rerun(tmp_path: Path) -> None:
    """`fly --rerun connect URL`: the live recording goes to a running Rerun (`rerun --save`, which writes
    what it receives), with the plan and every vehicle's track, row for row what flight.rrd keeps."""
    import os
    import signal
    import subprocess

    from mavformation.telemetry.targets import rerun_cli

    port, received = free_tcp_port(), tmp_path / "received.rrd"
    argv = [str(rerun_cli()), "--save", str(received), "--bind", "127.0.0.1", "--port", str(port)]
    viewer = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                              env={**os.environ, "RERUN_ANALYTICS": "0"})
    try:
        LineReader(viewer.stderr).until("Listening for gRPC connections", timeout_s=60.0)
        path = MISSIONS / "stair_corridor.toml"
        result = fly(tmp_path, path, rerun=("connect", f"rerun+http://127.0.0.1:{port}/proxy"))
    finally:
        viewer.send_signal(signal.SIGINT)  # rerun --save ends its file on Ctrl-C
        viewer.wait(timeout=20)
    assert result.summary["success"], result.summary["outcome"]
    saved = result.run_dir / "flight.rrd"  # streamed, and saved beside the other files all the same
    assert result.summary["files"]["rrd"] == str(saved)
    assert {"/world/plan/tape", "/metrics/link/loss"} <= entity_paths(received)
    mission = load_mission(path)
    for i in range(mission.formation.count):
        entity = f"/world/uav/{mission.vehicles.sysid_of(i)}/pos"
        t, cells = read_rows(received, entity, "Points2D:positions")
        t_saved, cells_saved = read_rows(saved, entity, "Points2D:positions")
        assert len(t) > 100
        np.testing.assert_array_equal(t, t_saved)  # the viewer got every row the file has
        np.testing.assert_array_equal(np.array(cells, dtype=float), np.array(cells_saved, dtype=float))
