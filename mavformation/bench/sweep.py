"""Sweep throughput: cases per minute of a plan sweep and of a flight sweep, per LocalCluster size.

For each `--workers` count (default 1,2) a fresh LocalCluster runs `--plan-cases` plan cases
(random_dense maps x {bi-rrt, bi-apf-rrt}, seed 0) and `--flights` flights (u_trap, seeds 0.., at
`--speedup`, lockstep, no Rerun recording, ending at the confirmed LAND unless `--wait-landed`: what
`mavformation sweep` flies by default). Cases per minute
count from the first submitted case to the last row (the cluster's start is printed apart). Then where
a flight case's wall time goes, as medians over the flights: the worker's case wall; the flight's own
start-up (mission load and planning, simulator start, discovery and health wait, on the ground clock);
the vehicle-time phases from the flight's events (sim boot to fleet healthy, take-off, failsafe setup
and OFFBOARD entry with the assembly, the maneuver, the hold and landing) and the achieved speed-up.
The CPU each control tick costs the ground and the simulator shows what bounds the achieved speed-up.
Numbers only: nothing here is asserted.
"""

from __future__ import annotations

import argparse
import re
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from mavformation.sweep.cases import Case, expand
from mavformation.sweep.execute import dask_client, run_cases
from mavformation.sweep.results import ResultStore
from mavformation.sweep.run_case import FlightSettings
from mavformation.sweep.spec import Kind, SweepSpec

MISSIONS_DIR = Path(__file__).resolve().parent.parent.parent / "missions"
# (label, event text that ends the phase) in flight order; each phase starts where the previous ended
_PHASES = (("boot -> healthy", "fleet healthy"), ("take-off", "all vehicles at"),
           ("failsafe+offboard+assembly", "assembled"), ("maneuver", "goal reached: holding"))
_EVENT = re.compile(r"^\s*([0-9.]+) fleet: (.*)$")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", default="1,2", help="comma-separated LocalCluster sizes (1,2)")
    parser.add_argument("--plan-cases", type=int, default=40, help="plan cases per size (40)")
    parser.add_argument("--flights", type=int, default=4, help="flight cases per size (4)")
    parser.add_argument("--speedup", type=float, default=10.0, help="flight speed-up, lockstep (10)")
    parser.add_argument("--wait-landed", action="store_true", help="flights wait for touchdown (sweep "
                        "--wait-landed), to measure what ending at the confirmed LAND saves")


def _cases(kind: Kind, mission: str, n: int, *, maps: tuple[int, ...] = (),
           grid: tuple[tuple[str, tuple[Any, ...]], ...] = (), seeds: int = 1) -> list[Case]:
    spec = SweepSpec(MISSIONS_DIR / "bench.toml", kind, (MISSIONS_DIR / mission,), maps,
                     tuple(range(seeds)), grid)
    return expand(spec)[:n]


def _rate(cases: list[Case], workers: int, wait_landed: bool) -> tuple[float, float, list[dict[str, Any]]]:
    """(cluster start s, cases per minute, rows) of `cases` on a fresh cluster of `workers`."""
    with tempfile.TemporaryDirectory(prefix="mavformation-bench-sweep-") as folder:
        store = ResultStore(Path(folder), flush_every_s=1e9)  # one write at the end: time the cases
        t0 = time.monotonic()
        with dask_client(workers, None) as client:
            client.wait_for_workers(workers)
            client.run(_warm)
            t1 = time.monotonic()
            run_cases(cases, store, scheduler=client.scheduler.address,
                      flights=FlightSettings(wait_landed=wait_landed))
            t2 = time.monotonic()
        return t1 - t0, 60.0 * len(cases) / (t2 - t1), store.rows


def _warm() -> None:
    """Each worker imports the plan and flight code before the clock starts (once per worker in any
    sweep; it would weigh on a short benchmark only)."""
    import mavformation.bench.planners  # noqa: PLC0415
    import mavformation.runtime.session  # noqa: PLC0415
    import mavformation.sweep.run_case  # noqa: F401, PLC0415


def _phases(row: dict[str, Any]) -> dict[str, float]:
    times: dict[str, float] = {}
    for event in row.get("events") or []:
        match = _EVENT.match(str(event))
        if match:
            for label, text in _PHASES:
                if match.group(2).startswith(text) and label not in times:
                    times[label] = float(match.group(1))
    out, previous = {}, 0.0
    for label, _ in _PHASES:
        if label in times:
            out[label] = times[label] - previous
            previous = times[label]
    if row.get("sim_duration_s") is not None and previous:
        out["hold+landing"] = float(row["sim_duration_s"]) - previous
    return out


def _per_tick(rows: list[dict[str, Any]], key: str) -> str:
    values = [1e3 * float(r[key]) / float(r["loop.ticks"]) for r in rows
              if isinstance(r.get(key), int | float) and r.get("loop.ticks")]
    return f"{statistics.median(values):.2f}" if values else "-"


def _median(rows: list[dict[str, Any]], key: str) -> str:
    values = [float(r[key]) for r in rows if isinstance(r.get(key), int | float)]
    return f"{statistics.median(values):.2f}" if values else "-"


def run(args: argparse.Namespace) -> int:
    sizes = [int(w) for w in args.workers.split(",")]
    plan = _cases("plan", "random_dense.toml", args.plan_cases, maps=tuple(range(20)),
                  grid=(("planner", ("bi-rrt", "bi-apf-rrt")),))
    flights = _cases("flight", "u_trap.toml", args.flights, seeds=args.flights,
                     grid=(("speedup", (args.speedup,)),))
    print(f"{'workers':>7}  {'kind':<6}  {'cases':>5}  {'ok':>3}  {'cluster start+warm-up s':>23}"
          f"  {'cases/min':>9}")
    flown: list[dict[str, Any]] = []
    for workers in sizes:
        for kind, cases in (("plan", plan), ("flight", flights)):
            start, rate, rows = _rate(cases, workers, args.wait_landed)
            ok = sum(bool(r.get("success")) for r in rows)
            print(f"{workers:>7}  {kind:<6}  {len(cases):>5}  {ok:>3}  {start:23.1f}  {rate:9.1f}",
                  flush=True)
            if kind == "flight":
                flown += rows
    print()
    print(f"where a flight case's time goes (medians over {len(flown)} flights, u_trap x{args.speedup:g}):")
    print(f"  case wall s {_median(flown, 'case_wall_s')}  flight start-up wall s "
          f"{_median(flown, 'startup_wall_s')} (of which planning {_median(flown, 'planner.prepare_s')})  "
          f"flown wall s {_median(flown, 'flight_wall_s')}")
    print(f"  achieved speed-up {_median(flown, 'achieved_speedup')} (requested {args.speedup:g}); "
          f"CPU ms per control tick: ground {_per_tick(flown, 'cpu_s.ground_flight')} + simulator "
          f"{_per_tick(flown, 'cpu_s.simulator')} (in lockstep the speed-up is what the CPU left allows)")
    phases = [_phases(r) for r in flown]
    labels = [label for label, _ in _PHASES] + ["hold+landing"]
    cells = []
    for label in labels:
        values = [p[label] for p in phases if label in p]
        if values:
            cells.append(f"{label} {statistics.median(values):.1f}")
    print("  vehicle s: " + "  ".join(cells))
    return 0
