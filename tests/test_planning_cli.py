"""`mavformation plan` and `mavformation bench planners` run headless through cli.main."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from mavformation.cli import main
from mavformation.tape import PathTape
from tests.support import MISSIONS, LineReader, free_tcp_port, tcp_listeners


def test_plan_prints_a_summary_and_writes_the_tape(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "tape.json"
    argv = ["plan", str(MISSIONS / "u_trap.toml"), "--seed", "3", "--out", str(out), "--no-maneuver"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    for word in ("status EXACT", "iterations", "pruned", "optimal", "ratio", "certificate hull", "clearance"):
        assert word in text
    record = json.loads(out.read_text(encoding="utf-8"))
    assert record["planner"] == "bi-apf-rrt" and record["seed"] == 3 and record["status"] == "exact"
    t = record["tape"]
    tape = PathTape(np.array(t["s_m"]), np.array(t["xy_m"]), np.array(t["heading_rad"]),
                    np.array(t["curvature_1_m"]), np.array(t["clearance_m"]), t["certificate"])
    np.testing.assert_allclose(tape.xy_m[0], [8.0, 50.0])
    np.testing.assert_allclose(tape.xy_m[-1], [94.0, 50.0])
    assert min(t["clearance_m"]) >= record["inflation_m"] - 1e-9


def test_plan_reports_the_apf_stall_and_exits_nonzero(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", str(MISSIONS / "u_trap.toml"), "--planner", "apf", "--no-maneuver"]) == 1
    text = capsys.readouterr().out
    assert "status STALLED" in text
    line = next(ln for ln in text.splitlines() if ln.startswith("stalled at"))
    x, y = (float(v) for v in line.split("(")[1].split(")")[0].split(","))
    assert abs(x - 34.6) < 0.3 and abs(y - 50.0) < 0.01  # docs/algorithms.md §8.2


def test_plan_with_a_bad_mission_prints_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text((MISSIONS / "u_trap.toml").read_text(encoding="utf-8").replace(
        "start = [8.0, 50.0]", "start = [39.0, 50.0]"), encoding="utf-8")
    assert main(["plan", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0] and "start" in err[0]


def test_bench_planners_prints_the_table_and_writes_records(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "runs.json"
    assert main(["bench", "planners", "--family", "stair_corridor", "--seeds", "2", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "stair_corridor" in text and "bi-apf-rrt" in text and "paper Table 1" in text
    records = json.loads(out.read_text(encoding="utf-8"))
    ours = [r for r in records if r["planner"] != "ompl-rrtconnect"]  # + 2 OMPL rows with the [bench] extra
    assert len(ours) == 6 and len(records) in {6, 8}  # 3 planners x 2 seeds
    need = {"family", "map", "seed", "planner", "success", "status", "plan_ms", "total_ms", "iterations",
            "nodes", "length_raw_m", "length_tape_m", "optimal_m"}
    assert all(need <= set(r) for r in records)
    assert all(r["success"] for r in records if r["planner"] != "apf")
    assert all(r["min_clearance_m"] >= r["inflation_m"] - 1e-9 for r in records if r["planner"] != "apf")


def test_plan_records_the_map_trees_paths_and_maneuver_to_rerun(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    rrd = tmp_path / "plan.rrd"
    assert main(["plan", str(MISSIONS / "u_trap.toml"), "--seed", "1", "--rerun", "save", str(rrd)]) == 0
    assert f"rerun        save {rrd}" in capsys.readouterr().out
    paths = set(RrdReader(str(rrd)).stream().collect().schema().entity_paths())
    need = {"/world/obstacles/polygons", "/world/obstacles_inflated/polygons", "/world/start_goal",
            "/world/plan/tree_start", "/world/plan/tree_goal", "/world/plan/raw", "/world/plan/pruned",
            "/world/plan/tape"}
    assert need <= paths
    assert {"/world/plan/footprint", "/profile/scale", "/profile/rotation_deg"} <= paths  # the maneuver


@pytest.mark.integration
def test_plan_without_rerun_does_not_load_rerun(tmp_path: Path) -> None:
    code = ("import sys; from mavformation.cli import main; "
            f"rc = main(['plan', {str(MISSIONS / 'u_trap.toml')!r}, '--no-maneuver']); "
            "sys.exit(rc if 'rerun' not in sys.modules else 99)")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, check=False).returncode == 0


def test_plan_rejects_a_bad_rerun_target(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", str(MISSIONS / "u_trap.toml"), "--no-maneuver", "--rerun", "save"]) == 2
    assert "--rerun save" in capsys.readouterr().err


def test_bench_planners_writes_the_table_as_markdown(tmp_path: Path) -> None:
    md = tmp_path / "table1.md"
    assert main(["bench", "planners", "--family", "dense", "--seeds", "2", "--no-ompl",
                 "--markdown", str(md)]) == 0
    text = md.read_text(encoding="utf-8")
    assert "`mavformation bench planners --family dense --seeds 2`" in text
    rows = [ln for ln in text.splitlines() if ln.startswith("| dense |")]
    assert [r.split("|")[2].strip() for r in rows] == ["bi-rrt", "bi-apf-rrt"]
    assert all(r.split("|")[3].strip() == "2/2" for r in rows)
    assert "- dense: iterations" in text and "| BI-APF-RRT | 0.46 | 711 | 150 |" in text


def test_plan_rejects_a_negative_seed(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["plan", str(MISSIONS / "u_trap.toml"), "--seed", "-1"])
    assert info.value.code == 2 and "--seed: must be >= 0" in capsys.readouterr().err


def test_outputs_into_a_missing_folder_fail_before_any_work(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "no" / "such"
    assert main(["plan", str(MISSIONS / "u_trap.toml"), "--out", str(missing / "tape.json")]) == 2
    assert main(["bench", "planners", "--markdown", str(missing / "t.md")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("does not exist" in line for line in err)
    assert "--out" in err[0] and "--markdown" in err[1]


@pytest.mark.integration
@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_plan_serve_keeps_the_recording_up_until_interrupted(stop: signal.Signals) -> None:
    """`--rerun serve`: the recording lives in this process, so plan must not exit (and drop it) until
    Ctrl-C, SIGTERM or SIGHUP; it listens on loopback only, and its web server (a process in its own
    session) goes with it whichever of them ends it."""
    port = free_tcp_port()
    argv = [sys.executable, "-m", "mavformation.cli", "plan", str(MISSIONS / "u_trap.toml"), "--no-maneuver",
            "--rerun", "serve", str(port)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        LineReader(proc.stdout).until("press Ctrl-C to stop", timeout_s=120.0)
        assert tcp_listeners(port) == {"127.0.0.1"} and tcp_listeners(port + 1) == {"127.0.0.1"}
        assert proc.poll() is None
        proc.send_signal(stop)
        assert proc.wait(timeout=20) == 0
        assert tcp_listeners(port) == set() and tcp_listeners(port + 1) == set()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_plan_with_start_equal_to_goal_is_a_clean_result(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    same = tmp_path / "same.toml"
    same.write_text((MISSIONS / "u_trap.toml").read_text(encoding="utf-8").replace(
        "goal = [94.0, 50.0]", "goal = [8.0, 50.0]"), encoding="utf-8")
    out = tmp_path / "tape.json"
    assert main(["plan", str(same), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "status EXACT" in text and "ratio n/a" in text
    assert "tape         none: start and goal coincide" in text
    assert f"no tape written to {out}" in text and not out.exists()


def test_plan_reports_a_walled_off_goal_as_unreachable(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    # the goal of the U-trap mission shut in by a closed box of 1 m walls
    text = (MISSIONS / "u_trap.toml").read_text(encoding="utf-8")
    box = "".join(f'\n[[world.obstacles]]\nkind = "rectangle"\ncenter = [{x}, {y}]\nsize_m = [{w}, {h}]\n'
                  for x, y, w, h in ((94.0, 44.5, 12.0, 1.0), (94.0, 55.5, 12.0, 1.0),
                                     (88.5, 50.0, 1.0, 12.0), (99.5, 50.0, 1.0, 12.0)))
    head, sep, rest = text.partition("[planner]")
    walled = tmp_path / "walled.toml"
    walled.write_text(head + box + "\n" + sep + rest, encoding="utf-8")
    assert main(["plan", str(walled), "--no-maneuver"]) == 1
    out = capsys.readouterr().out
    assert "status UNREACHABLE" in out and "0 iterations" in out and "walled off" in out


def test_bench_planners_runs_the_generated_clutter_map(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "planners", "--family", "clutter", "--obstacles", "60", "--seeds", "1",
                 "--no-ompl"]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("clutter")]
    assert len(rows) == 2 and all(" 1/1 " in ln for ln in rows)
