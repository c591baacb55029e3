"""`mavformation sweep`: the spec's checks, stable case ids, sweeps on a real LocalCluster and on a real
`dask scheduler` + `dask worker` pair of processes, a case that raises, a resumed sweep, a flight sweep
against the built-in simulator, and `mavformation report` of a sweep folder."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from mavformation.cli import main
from mavformation.errors import MissionError
from mavformation.sweep.cases import expand
from mavformation.sweep.results import read_rows
from mavformation.sweep.spec import load_spec
from mavformation.sweep.summary import write_summary
from tests.support import MISSIONS

U_TRAP = MISSIONS / "u_trap.toml"


def write_spec(folder: Path, body: str, *, kind: str = "plan", missions: str = f'["{U_TRAP}"]') -> Path:
    path = folder / "spec.toml"
    path.write_text(f'schema_version = 1\nkind = "{kind}"\nmissions = {missions}\n{body}', encoding="utf-8")
    return path


@pytest.mark.parametrize(("kind", "body", "message"), [
    ("flight", "[grid]\nfollower_lwa = ['target']\n",
     r"spec\.toml: grid\.follower_lwa: unknown key \(allowed: .*follower_law"),
    ("plan", "[grid]\nfollower_law = ['target']\n",
     r"grid\.follower_law: unknown key \(allowed: planner, raw\)"),
    ("flight", "[grid]\nfollower_law = ['leader']\n", r"grid\.follower_law\[0\]: must be one of 'consensus'"),
    ("flight", "[grid]\nloss = [0.1, 1.5]\n", r"grid\.loss\[1\]: loss must lie in \[0, 1\) \(got 1\.5\)"),
    ("flight", "[grid]\nspeedup = ['fast']\n", r"grid\.speedup\[0\]: not a valid --speedup value"),
    ("flight", "[grid]\nfree_run = [1]\n", r"grid\.free_run\[0\]: must be true or false"),
    ("plan", "seeds = [0, 0]\n", r"seeds: duplicate value"),
    ("plan", "maps = [3]\n", r"u_trap\.toml: world\.random: map_index given but the mission has no random"),
    ("plan", "sedes = [1]\n", r"spec\.toml: sedes: unknown key"),
])
def test_a_bad_spec_is_one_line_naming_file_key_and_value(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                          kind: str, body: str, message: str) -> None:
    spec = write_spec(tmp_path, body, kind=kind)
    with pytest.raises(MissionError, match=message):
        load_spec(spec)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("mavformation sweep: error: ")
    assert not (tmp_path / "out").exists()  # refused before anything was written


def test_a_guard_abort_is_a_failure_with_its_reason_not_a_breach_nor_a_lost_case(tmp_path: Path) -> None:
    """summary.md of three flight rows: one reached the goal, one the separation guard aborted while the
    pair kept d_sep (the row `fly` writes for it: success false, its reason, no breach), one breached."""
    def flight(case: str, success: bool, reason: str, breach: bool) -> dict[str, object]:
        return {"case_id": case, "kind": "flight", "mission": "random_dense.toml", "map": 3, "seed": 2,
                "loss": 0.05, "success": success, "reason": reason, "error": None,
                "separation_breach": breach, "max_dpf_m": 0.2}
    aborted = ("aborted: separation guard: held 20 s without recovering (sysids 6-7, closest predicted "
               "1.50 m, d_sep 1.5 m)")
    rows = [flight("a" * 16, True, "goal reached", False), flight("b" * 16, False, aborted, False),
            flight("c" * 16, False, "separation breach: sysids 6 and 7 1.41 m apart", True)]
    text = write_summary(tmp_path, rows, ["loss"], title="t").read_text(encoding="utf-8")
    assert "| random_dense.toml | 0.05 | 3 | 1/3 (33 %) | 0 | 1 |" in text  # 3 cases, 0 errors, 1 breach
    failed = text.split("## Failed flights")[1]
    assert f"- `{'b' * 16}` (map 3, seed 2, loss 0.05): {aborted}" in failed
    assert f"`{'c' * 16}`" in failed and f"`{'a' * 16}`" not in failed


def test_missions_are_relative_to_the_spec_and_case_ids_survive_a_grown_grid(tmp_path: Path) -> None:
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "u.toml").write_text(U_TRAP.read_text(), encoding="utf-8")
    small = expand(load_spec(write_spec(tmp_path, "seeds = [0, 1]\n[grid]\nplanner = ['bi-rrt']\n",
                                        missions='["m/u.toml"]')))
    assert {c.mission_path for c in small} == {str(tmp_path / "m" / "u.toml")}
    assert {c.mission for c in small} == {"m/u.toml"}
    grown_grid = "seeds = [0, 1, 2]\n[grid]\nplanner = ['bi-apf-rrt', 'bi-rrt']\n"
    grown = expand(load_spec(write_spec(tmp_path, grown_grid, missions='["m/u.toml"]')))
    assert len(grown) == 6 and len({c.case_id for c in grown}) == 6
    assert {c.case_id for c in small} <= {c.case_id for c in grown}


@pytest.mark.integration
def test_local_cluster_plan_sweep_then_a_resumed_one_runs_only_the_new_cases(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    body = "[grid]\nplanner = ['bi-rrt', 'bi-apf-rrt']\n"
    spec = write_spec(tmp_path, "seeds = [0, 1]\n" + body)
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "2"]) == 0
    first = {r["case_id"]: r for r in read_rows(out / "results.parquet")}
    assert len(first) == 4
    assert len({r["worker"] for r in first.values()}) >= 1
    for row in first.values():
        assert row["success"] is True and row.get("error") is None
        assert row["kind"] == "plan" and row["mission"] == os.path.relpath(U_TRAP, tmp_path)
        assert row["plan_ms"] > 0 and row["length_tape_m"] >= row["optimal_m"] > 0
    assert sorted((r["planner"], r["seed"]) for r in first.values()) == [
        ("bi-apf-rrt", 0), ("bi-apf-rrt", 1), ("bi-rrt", 0), ("bi-rrt", 1)]
    summary = (out / "summary.md").read_text()
    assert "| bi-rrt | 2 | 2/2 (100 %) | 0 | - |" in summary
    capsys.readouterr()

    spec = write_spec(tmp_path, "seeds = [0, 1, 2]\n" + body)
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "2"]) == 0
    assert "6 plan cases, 4 already in" in capsys.readouterr().out
    rows = {r["case_id"]: r for r in read_rows(out / "results.parquet")}
    assert len(rows) == 6
    for case_id, row in first.items():  # the finished cases were not run again
        assert rows[case_id] == row
    assert sorted(r["seed"] for r in rows.values() if r["case_id"] not in first) == [2, 2]


@contextlib.contextmanager
def dask_processes(folder: Path) -> Iterator[str]:
    """A `dask scheduler` and one `dask worker` process on loopback; the scheduler's address."""
    scheduler_file = folder / "scheduler.json"
    scheduler = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
         "--no-dashboard", "--scheduler-file", str(scheduler_file)],
        stdout=subprocess.DEVNULL, stderr=(folder / "scheduler.log").open("wb"))
    worker: subprocess.Popen[bytes] | None = None
    try:
        deadline = time.monotonic() + 60.0
        while not scheduler_file.exists() or not scheduler_file.read_text():
            assert scheduler.poll() is None, (folder / "scheduler.log").read_text()
            assert time.monotonic() < deadline, "the scheduler wrote no scheduler file in 60 s"
            time.sleep(0.1)
        address = str(json.loads(scheduler_file.read_text())["address"])
        worker = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
             "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1", "--name", "external-worker"],
            stdout=subprocess.DEVNULL, stderr=(folder / "worker.log").open("wb"))
        yield address
    finally:
        for proc in (worker, scheduler):
            if proc is None:
                continue
            proc.terminate()
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@pytest.mark.integration
def test_sweep_on_an_existing_scheduler_and_worker(tmp_path: Path) -> None:
    spec = write_spec(tmp_path, "seeds = [0, 1]\n[grid]\nplanner = ['bi-rrt']\n")
    out = tmp_path / "out"
    with dask_processes(tmp_path) as address:
        from distributed import Client

        with Client(address, timeout=30) as client:
            client.wait_for_workers(1, timeout=60)
            workers = set(client.scheduler_info()["workers"])
        assert main(["sweep", str(spec), "--out", str(out), "--scheduler", address]) == 0
    rows = read_rows(out / "results.parquet")
    assert len(rows) == 2 and all(r["success"] for r in rows)
    assert {r["worker"] for r in rows} <= workers  # run by the external worker, not a local cluster


@pytest.mark.integration
def test_flight_sweep_flies_a_case_and_keeps_a_raising_one_as_its_row(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """One flight against the built-in simulator (20x, lockstep) and one case whose setting the
    mission refuses inside the worker (rate_hz 1 is below PX4's offboard minimum): the sweep finishes,
    exits 1 for the errored case, and keeps both rows; `report` then draws the sweep's figures."""
    spec = write_spec(tmp_path, "seeds = [3]\n[grid]\nspeedup = [20.0]\nrate_hz = [20.0, 1.0]\n",
                      kind="flight")
    out, runs = tmp_path / "out", tmp_path / "runs"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--runs-dir", str(runs)]) == 1
    rows = {r["rate_hz"]: r for r in read_rows(out / "results.parquet")}
    flown, refused = rows[20.0], rows[1.0]
    assert flown["success"] is True and flown["error"] is None, flown["reason"]
    assert flown["separation_breach"] is False and flown["min_separation_m"] >= flown["separation_required_m"]
    assert flown["settings.seed"] == 3 and flown["settings.lockstep"] is True
    assert flown["requested_speedup"] == 20.0 and flown["max_dpf_m"] is not None
    assert json.loads((runs / flown["case_id"] / "summary.json").read_text())["success"] is True
    assert refused["success"] is False and "control.rate_hz" in refused["reason"]
    assert "MissionError" in refused["error"]
    assert not (runs / refused["case_id"] / "summary.json").exists()  # refused before any flight
    summary = (out / "summary.md").read_text()
    assert f"`{refused['case_id']}`" in summary
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(out / "dpf_vs_loss.png"), str(out / "success_vs_map.png")]
    assert all((out / name).stat().st_size > 10_000 for name in ("dpf_vs_loss.png", "success_vs_map.png"))
