"""telemetry: per-tick cost of the Rerun and run-directory sinks on a synthetic N-vehicle flight.

Prints, per sink configuration, mean / median / p99 / max wall milliseconds per `on_tick`, the
thread-CPU mean / p99 (the sink's own work, without preemption by other processes), the time of the
final `close` (which compacts the .rrd) and the size of the files written.
"""

from __future__ import annotations

import argparse
import functools
import tempfile
from collections.abc import Callable
from pathlib import Path

from mavformation.telemetry.overhead import measure_sink_overhead
from mavformation.telemetry.rerun_sink import RerunSink
from mavformation.telemetry.rundir import RunDirectorySink
from mavformation.telemetry.sink import FanoutSink, TelemetrySink
from mavformation.telemetry.targets import RerunTarget, open_rerun


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vehicles", type=int, default=7)
    parser.add_argument("--ticks", type=int, default=1200, help="20 Hz ticks (1200 = one minute)")
    parser.add_argument("--flush-every", type=int, nargs="+", default=[10, 20, 40],
                        help="RerunSink flush_every_ticks values to compare")


def _rerun(path: Path, flush_every: int) -> TelemetrySink:
    rec = open_rerun(RerunTarget("save", str(path)), recording_id="bench-telemetry")
    assert rec is not None  # "save" always opens a stream
    return RerunSink(rec, flush_every_ticks=flush_every, compact_path=path)


def run(args: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory(prefix="mavformation-bench-") as tmp:
        root = Path(tmp)
        print(f"| sink | {args.vehicles} vehicles x {args.ticks} ticks: mean | median | p99 | max [ms/tick] "
              "| CPU mean / p99 [ms/tick] | close [ms] | file [KiB] |")
        print("|---|---|---|---|---|---|---|---|")
        cases: list[tuple[str, Path, Callable[[], TelemetrySink]]] = [
            ("run directory (timeseries.csv)", root / "rundir" / "timeseries.csv",
             lambda: RunDirectorySink(root / "rundir"))]
        for n in args.flush_every:
            rrd = root / f"flight-{n}.rrd"
            cases.append((f"rerun, flush every {n}", rrd, functools.partial(_rerun, rrd, n)))
        both = root / "both"
        cases.append(("rerun (20) + run directory", both / "flight.rrd",
                      lambda: FanoutSink([RunDirectorySink(both), _rerun(both / "flight.rrd", 20)])))
        for name, output, factory in cases:
            result, cpu = measure_sink_overhead(factory, vehicles=args.vehicles, ticks=args.ticks)
            size = output.stat().st_size / 1024 if output.exists() else float("nan")
            print(f"| {name} | {result.mean_ms:.3f} | {result.median_ms:.3f} | {result.p99_ms:.3f} "
                  f"| {result.max_ms:.3f} | {cpu.mean_ms:.3f} / {cpu.p99_ms:.3f} | {result.close_ms:.1f} "
                  f"| {size:.0f} |")
    return 0
