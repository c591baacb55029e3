"""Fly every shipped mission over MAVLink against the built-in simulator and print the summary rows.

Rows: each mission with its default settings (random_dense: map 0; swarm_50: 50 vehicles) at
`--speedup`; the three paper missions with `--loss` / `--delay-ms` impairment on every link, each way
(default 30 % and 50 ms); the three paper missions against the simulator's ArduPilot flavour (GUIDED,
its WPNAV limits) with every vehicle's EKF origin scattered over `--origin-scatter-m` (default 50 m); the
U-trap at
`--fast-speedup` (default 20) on an otherwise idle machine; and the U-trap at that speed-up with every
core busy (`os.cpu_count()` busy-loop processes that the bench starts, each bounded to `--busy-max-s`
seconds and stopped after the row). The simulator runs in lockstep with the flight, so a busy machine
lowers the achieved speed-up (printed next to the requested one) instead of the flight's safety. The
plain mission rows save flight.rrd as `fly` does by default, so their "logging ms/tick" (what the sinks
cost the control loop per tick, wall and thread-CPU clock) includes Rerun; the other rows log only the
run directory. Every run leaves its run directory under `--runs` (default runs/bench-flights-<timestamp>/).

The verdict of a row is the flight's own (`success`: goal reached, separation >= d_sep and clearance
> 0 from time-aligned telemetry) plus the δpf target (peak <= 1.0 m); the busy row also needs an
achieved speed-up >= 5. Numbers are from the vehicles' telemetry (summary.json), never asserted here.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mavformation.runtime.session import FlyRequest, fly_mission
from mavformation.runtime.simproc import SimOptions
from mavformation.runtime.summary import format_table

log = logging.getLogger(__name__)

MISSIONS_DIR = Path(__file__).resolve().parent.parent.parent / "missions"
MISSIONS = ("u_trap", "stair_corridor", "random_dense", "swarm_50")
IMPAIRED = ("u_trap", "stair_corridor", "random_dense")  # swarm_50 gets its plain row only
TARGET_MAX_DPF_M = 1.0
TARGET_BUSY_SPEEDUP = 5.0
_BUSY_LOOP = ("import sys, time\n"
              "end = time.monotonic() + float(sys.argv[1])\n"
              "while time.monotonic() < end:\n"
              "    pass\n")


@dataclass(frozen=True, slots=True)
class Case:
    label: str
    mission: str
    sim: SimOptions
    rerun: tuple[str, ...] | None = ("off",)  # None = save flight.rrd (the `fly` default)
    busy: bool = False  # every core busy with a bounded busy loop during the flight
    flavour: str = "auto"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--speedup", type=float, default=4.0, help="sim speed-up of the mission rows (4)")
    parser.add_argument("--loss", type=float, default=0.30, help="impaired rows: loss each way (0.30)")
    parser.add_argument("--delay-ms", type=float, default=50.0, help="impaired rows: delay each way (50)")
    parser.add_argument("--fast-speedup", type=float, default=20.0, help="the U-trap speed-up rows (20)")
    parser.add_argument("--missions", nargs="+", choices=MISSIONS, default=list(MISSIONS))
    parser.add_argument("--no-impaired", action="store_true", help="skip the impaired rows")
    parser.add_argument("--no-ardupilot", action="store_true", help="skip the ArduPilot-flavour rows")
    parser.add_argument("--origin-scatter-m", type=float, default=50.0,
                        help="ArduPilot rows: the vehicles' EKF origins spread over this many metres (50)")
    parser.add_argument("--no-fast", action="store_true", help="skip the idle fast speed-up row")
    parser.add_argument("--no-busy", action="store_true", help="skip the busy-cores fast speed-up row")
    parser.add_argument("--busy-max-s", type=float, default=600.0,
                        help="upper bound of each busy-loop process's life, seconds (600)")
    parser.add_argument("--missions-dir", type=Path, default=MISSIONS_DIR)
    parser.add_argument("--runs", type=Path, default=None, help="parent of the run directories")
    parser.add_argument("--json", type=Path, default=None, help="write every summary to this JSON file")


def cases(args: argparse.Namespace) -> list[Case]:
    out = [Case(m, m, SimOptions(speedup=args.speedup), rerun=None) for m in args.missions]
    if not args.no_impaired:
        tag = f"+{args.loss * 100:g}%/{args.delay_ms:g}ms"
        impaired = SimOptions(speedup=args.speedup, loss=args.loss, delay_ms=args.delay_ms)
        out += [Case(f"{m} {tag}", m, impaired) for m in args.missions if m in IMPAIRED]
    if not args.no_ardupilot:
        ardupilot = SimOptions(speedup=args.speedup, flavour="ardupilot",
                               origin_scatter_m=args.origin_scatter_m)
        out += [Case(f"{m} ardupilot homes/{args.origin_scatter_m:g}m", m, ardupilot, flavour="ardupilot")
                for m in args.missions if m in IMPAIRED]
    fast = SimOptions(speedup=args.fast_speedup)
    if not args.no_fast:
        out.append(Case(f"u_trap x{args.fast_speedup:g}", "u_trap", fast))
    if not args.no_busy:
        out.append(Case(f"u_trap x{args.fast_speedup:g} busy", "u_trap", fast, busy=True))
    return out


@contextlib.contextmanager
def busy_cores(enabled: bool, max_s: float) -> Iterator[int]:
    """One busy-loop process per core while inside (each ends by itself after `max_s` at the latest)."""
    procs: list[subprocess.Popen[bytes]] = []
    if enabled:
        procs = [subprocess.Popen([sys.executable, "-c", _BUSY_LOOP, f"{max_s:g}"],
                                  stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
                 for _ in range(os.cpu_count() or 1)]
    try:
        yield len(procs)
    finally:
        for proc in procs:
            proc.kill()
        for proc in procs:
            proc.wait()


def verdict(summary: dict[str, Any], *, busy: bool = False) -> str:
    """The row's targets: the flight's own success (goal, separation, clearance), δpf, busy speed-up."""
    problems = []
    if not summary["success"]:
        problems.append("failed")
    dpf = summary["max_dpf_m"]
    if dpf is None or dpf > TARGET_MAX_DPF_M:
        problems.append("dpf")
    achieved = summary.get("achieved_speedup")
    if busy and (achieved is None or achieved < TARGET_BUSY_SPEEDUP):
        problems.append(f"speed-up < {TARGET_BUSY_SPEEDUP:g}")
    return "PASS" if not problems else "MISS " + ",".join(problems)


def run(args: argparse.Namespace) -> int:
    root = args.runs or Path("runs") / f"bench-flights-{time.strftime('%Y%m%d-%H%M%S')}"
    rows: list[dict[str, Any]] = []
    summaries: list[dict[str, Any]] = []
    for k, case in enumerate(cases(args)):
        out = root / f"{k:02d}-{case.label.replace(' ', '_').replace('/', '-').replace('%', 'pc')}"
        request = FlyRequest(mission_path=args.missions_dir / f"{case.mission}.toml", sim=case.sim, out=out,
                             rerun=case.rerun, flavour=case.flavour)
        with busy_cores(case.busy, args.busy_max_s) as busy:
            extra = f", {busy} busy-loop processes" if busy else ""
            print(f"[{k + 1}] {case.label} (speed-up {case.sim.speedup:g}{extra}) ...", file=sys.stderr,
                  flush=True)
            summary = asyncio.run(fly_mission(request)).summary
        summary["label"] = case.label
        summary["busy_processes"] = busy
        summary["verdict"] = verdict(summary, busy=case.busy)
        summaries.append(summary)
        reason = f"{summary['verdict']}: {summary['reason']}"
        rows.append({**summary, "mission": case.label, "reason": reason})
        print(f"    {summary['verdict']}: {summary['outcome']}", file=sys.stderr, flush=True)
    print(format_table(rows))
    print()
    # the speed-up target: wall <= sim duration / K + start-up (planning, sim start, connect, health)
    print("requested  achieved  wall s  sim s/K + start-up s  loop period (vehicle ms) mean/p99/max"
          "  overruns  sim waited s  cpu ms/tick ground+sim"
          "  logging ms per sink call mean/p99, per control tick (wall; cpu)  label")
    for s in summaries:
        period = s["loop"]["period_vehicle_ms"]
        waited = (s.get("sim_lockstep") or {}).get("wait_wall_s")
        print(f"{s['requested_speedup']:9g}  {_num(s['achieved_speedup'], '.2f'):>8}  {s['wall_s']:6.2f}  "
              f"{_budget(s):>20}  "
              f"{_num(period['mean'], '.1f')}/{_num(period['p99'], '.1f')}/{_num(period['max'], '.1f'):<22}"
              f"  {s['loop']['overruns']:8d}  {_num(waited, '.2f'):>12}  {_cpu(s):>22}  {_logging(s):<37}"
              f"  {s['label']}")
    if args.json is not None:
        args.json.write_text(json.dumps(summaries, indent=2) + "\n", encoding="utf-8")
    print(f"run directories under {root}")
    return 0


def _budget(summary: dict[str, Any]) -> str:
    duration, startup = summary["sim_duration_s"], summary["startup_wall_s"]
    if duration is None or startup is None:
        return "-"
    return f"{duration / summary['requested_speedup']:.2f} + {startup:.2f}"


def _cpu(summary: dict[str, Any]) -> str:
    """CPU milliseconds per control tick of the ground (flight only) and the simulator (whole run)."""
    cpu, ticks = summary.get("cpu_s") or {}, summary["loop"]["ticks"]
    ground, sim = cpu.get("ground_flight"), cpu.get("simulator")
    if not ticks or ground is None or sim is None:
        return "-"
    return f"{1000 * ground / ticks:.2f}+{1000 * sim / ticks:.2f}"


def _logging(summary: dict[str, Any]) -> str:
    """The sinks' cost on both clocks, per sink call (mean/p99) and per control tick (everything the
    sinks cost over the control ticks, taps included), with the recording ("+rrd" = incl. Rerun)."""
    cost = summary["telemetry_overhead_ms"]
    wall, cpu, tick = cost["wall"], cost["cpu"], cost.get("per_control_tick_ms", {})
    rrd = "+rrd" if summary["files"]["rrd"] else "csv"
    per_tick = f" tick {tick['wall']:.3f}; {tick['cpu']:.3f}" if tick else ""
    return (f"call {wall['mean_ms']:.2f}/{wall['p99_ms']:.2f}; {cpu['mean_ms']:.2f}/{cpu['p99_ms']:.2f}"
            f"{per_tick} {rrd}")


def _num(value: Any, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)
