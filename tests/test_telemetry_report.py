"""The run-directory files (scene.json, timeseries.csv) and `mavformation report` built from them or
from a tlog alone."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from mavformation.cli import main
from mavformation.telemetry.rundir import RunDirectorySink, read_scene, read_timeseries
from tests.telemetry_cases import SYSIDS, affine_positions, scripted_flight, write_third_party_tlog

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _min_separation(steps: int, vehicles: int) -> float:
    """The closest pair over the first `steps` of `telemetry_cases.affine_positions`."""
    xy = np.stack([affine_positions(k)[:vehicles] for k in range(steps)])
    gaps = np.linalg.norm(xy[:, :, None] - xy[:, None, :], axis=-1)
    return float(gaps[:, ~np.eye(vehicles, dtype=bool)].min())


def test_run_directory_sink_writes_what_the_flight_logged(tmp_path: Path) -> None:
    flown = scripted_flight(RunDirectorySink(tmp_path), ticks=30)
    scene = read_scene(tmp_path / "scene.json")
    assert scene["bounds"] == [0.0, 100.0, 0.0, 100.0]
    assert scene["circles"] == [[50.0, 50.0, 5.0]] and len(scene["polygons"]) == 1
    assert scene["sysids"] == list(SYSIDS) and scene["leaders"] == [1, 2, 3]
    assert scene["tape_xy_m"][0] == [0.0, 50.0] and scene["raw_path_xy_m"][1] == [40.0, 70.0]
    ts = read_timeseries(tmp_path / "timeseries.csv")
    assert ts.sysids == SYSIDS
    np.testing.assert_allclose(ts.t_s, 0.05 * np.arange(30))
    for k, sid in enumerate(SYSIDS):
        ned = np.array([snap[sid].position_ned_m for snap in flown])
        np.testing.assert_array_equal(ts.positions_xy_m[:, k], ned[:, [1, 0]])
        np.testing.assert_array_equal(ts.setpoints_xy_m[:, k], ned[:, [1, 0]] + np.array([0.0, 1.0]))
    np.testing.assert_allclose(ts.signals["dpf_cmd"], 0.02 * np.arange(30))
    assert np.all(np.isnan(ts.signals["s_par"]))


def test_report_from_the_run_directory_files(tmp_path: Path) -> None:
    scripted_flight(RunDirectorySink(tmp_path), ticks=30)
    (tmp_path / "summary.json").write_text(json.dumps({"success": True, "reason": "goal"}))
    assert main(["report", str(tmp_path)]) == 0
    for name in ("map.png", "signals.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG_MAGIC
    text = (tmp_path / "report.md").read_text()
    assert "| max / mean δpf commanded [m] | 0.580 / 0.290 |" in text  # no numbers in the summary
    assert "| success | True |" in text and "4 vehicles" in text


@pytest.mark.integration
def test_report_from_a_tlog_alone(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    source = tmp_path_factory.mktemp("src") / "mavutil.tlog"
    write_third_party_tlog(source, steps=20, sysids=(1, 2, 3))
    shutil.copy(source, tmp_path / "flight.tlog")
    assert main(["report", str(tmp_path)]) == 0
    assert (tmp_path / "map.png").read_bytes()[:8] == PNG_MAGIC
    text = (tmp_path / "report.md").read_text()
    assert "Curves from flight.tlog; 3 vehicles" in text
    # recomputed from the tracks: the closest pair of what the vehicles reported
    assert f"| min separation [m] | {_min_separation(20, 3):.3f} |" in text


def test_report_numbers_come_from_the_flight_summary_alone(tmp_path: Path) -> None:
    """One source: with the flight's summary.json the table is its numbers (every control tick, every
    reported position), not a second, decimated estimate from timeseries.csv beside them."""
    scripted_flight(RunDirectorySink(tmp_path), ticks=30)
    summary = {"success": True, "max_dpf_m": 0.262, "mean_dpf_m": 0.081, "max_dpf_all_m": 0.4,
               "min_clearance_m": 0.49, "min_separation_m": 1.59}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    assert main(["report", str(tmp_path)]) == 0
    text = (tmp_path / "report.md").read_text()
    assert "Numbers from summary.json." in text
    metrics = text.split("| metric | value |\n|---|---|\n", 1)[1].split("\n\n", 1)[0].splitlines()
    assert metrics == [  # every number once, from the one source; none estimated from the curves
        "| max δpf actual, t > 10 s into the maneuver [m] | 0.262 |",
        "| mean δpf actual, t > 10 s into the maneuver [m] | 0.081 |",
        "| max δpf actual, whole flight [m] | 0.400 |",
        "| min clearance, closest vehicle disk [m] | 0.490 |",
        "| min separation [m] | 1.590 |",
    ]


def test_report_names_a_run_directory_without_data(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(tmp_path)]) == 2
    assert "has neither timeseries.csv nor flight.tlog" in capsys.readouterr().err


@pytest.mark.integration
def test_report_from_a_tlog_with_the_mission_has_the_world_and_dpf(tmp_path: Path) -> None:
    write_third_party_tlog(tmp_path / "flight.tlog", steps=20)  # the 7 vehicles of the mission
    mission = Path(__file__).resolve().parents[1] / "missions" / "u_trap.toml"
    assert main(["report", str(tmp_path), "--mission", str(mission)]) == 0
    text = (tmp_path / "report.md").read_text()
    assert "Curves from flight.tlog; 7 vehicles" in text
    # the formation is known: the tracks are an affine image of its nominal shape, so δpf is zero
    assert "| max / mean δpf actual [m] | 0.000 / 0.000 |" in text
    assert "| min s⊥ / min sc | 0.810 / 0.900 |" in text  # s⊥ = 1 - 0.01 k down to k = 19
    assert f"| min separation [m] | {_min_separation(20, 7):.3f} |" in text
    assert re.search(r"\| min clearance, centroid \[m\] \| \d+\.\d{3} \|", text)  # the world is known
    from mavformation.commands.replay import context_from_mission
    from mavformation.telemetry.report import scene_from_context

    scene = scene_from_context(context_from_mission(mission, plan=False))
    assert scene["bounds"] == [0.0, 100.0, 0.0, 100.0] and len(scene["polygons"]) == 12
    assert scene["start_xy_m"] == [8.0, 50.0] and scene["leaders"] == [1, 2, 3]
    assert len(scene["edges"]) == 12 and scene["inflation_m"] > 0.0


@pytest.mark.integration
def test_report_without_matplotlib_says_how_to_install_it(tmp_path: Path) -> None:
    import subprocess
    import sys

    scripted_flight(RunDirectorySink(tmp_path), ticks=5)
    code = ("import sys; sys.modules['matplotlib'] = None\n"  # makes `import matplotlib` fail
            "from mavformation.cli import main; sys.exit(main(['report', sys.argv[1]]))")
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True,
                          timeout=60, check=False)
    assert done.returncode == 2, done.stderr
    assert "matplotlib is not installed; pip install 'mavformation[report]'" in done.stderr
    assert not (tmp_path / "map.png").exists()
