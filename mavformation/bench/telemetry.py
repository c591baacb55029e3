"""telemetry: what the Rerun and run-directory sinks cost a flight, and how big the recording gets.

A synthetic N-vehicle flight is fed the way the runtime feeds a real one at `--speedup K`: `on_tick`
every ceil(K) control ticks, `on_signals` on the ticks in between, and every received frame
(LOCAL_POSITION_NED at 25 Hz per vehicle, HEARTBEAT at 1 Hz, real MAVLink 2 frames from the
bridge's codec) through the Rerun sink's frame tap first. Printed per case: the wall and thread-CPU
milliseconds per sink call (`on_tick`), the CPU milliseconds per control tick (everything the sinks
cost divided by every control tick, taps included), the share of one core that is at speed-up K
(control ticks arrive at 20 K per ground second), the `close` time (which finishes the .rrd), and the
finished .rrd in bytes per vehicle-minute of flight (every received position: the full rate).
Numbers are printed, never asserted (thresholds belong to no test).
"""

from __future__ import annotations

import argparse
import functools
import math
import tempfile
from pathlib import Path

from mavformation.bridge.codec import Codec
from mavformation.telemetry.overhead import FrameTap, measure_sink_overhead, synthetic_flight
from mavformation.telemetry.rerun_sink import RerunSink
from mavformation.telemetry.rundir import RunDirectorySink
from mavformation.telemetry.sink import FanoutSink, TelemetrySink
from mavformation.telemetry.targets import RerunTarget, open_rerun

POSITION_HZ = 25.0  # what the flight asks for: 1.25 x the 20 Hz loop (runtime/flight.py)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vehicles", type=int, nargs="+", default=[7], help="fleet sizes to run")
    parser.add_argument("--ticks", type=int, default=1200, help="20 Hz control ticks (1200 = one minute)")
    parser.add_argument("--speedup", type=float, nargs="+", default=[1.0, 20.0],
                        help="sim speed-ups K to feed the sinks at")


def received_frames(vehicles: int, ticks: int, rate_hz: float, speedup: float
                    ) -> list[list[tuple[int, bytes]]]:
    """Per control tick, the frames received since the previous one: (timestamp_us, frame), stamped
    on the ground clock (vehicle time / speedup)."""
    flight = synthetic_flight(vehicles, ticks, rate_hz)
    codecs = {s: Codec(src_system=s, src_component=1) for s in range(1, vehicles + 1)}
    out: list[list[tuple[int, bytes]]] = []
    sent_positions = 0
    for k, (t, snapshot, _, _) in enumerate(flight):
        frames: list[tuple[int, bytes]] = []
        stamp = int(1.7e15 + t / speedup * 1e6)
        due = math.floor((t + 1.0 / rate_hz) * POSITION_HZ) - sent_positions
        sent_positions += due
        for s, state in snapshot.items():
            codec = codecs[s]
            n, e, d = (float(v) for v in state.position_ned_m)
            vn, ve, vd = (float(v) for v in state.velocity_ned_m_s)
            for _ in range(due):
                frames.append((stamp, codec.encode(codec.mav.local_position_ned_encode(
                    round(t * 1000), n, e, d, vn, ve, vd))))
            if k % round(rate_hz) == 0:
                frames.append((stamp, codec.encode(codec.mav.heartbeat_encode(2, 12, 129, 6 << 16, 4))))
        out.append(frames)
    return out


def _rerun(path: Path) -> RerunSink:
    rec = open_rerun(RerunTarget("save", str(path)), recording_id="bench-telemetry")
    assert rec is not None  # "save" always opens a stream
    return RerunSink(rec, compact_path=path)


def run(args: argparse.Namespace) -> int:
    print("| sink | vehicles | speed-up | per sink call: wall mean / p99, CPU mean [ms] | per control tick: "
          "CPU [ms] | share of one core | close [ms] | .rrd [MB per vehicle-minute] |")
    print("|---|---|---|---|---|---|---|---|")
    rate_hz = 20.0
    minutes = args.ticks / rate_hz / 60.0
    for vehicles in args.vehicles:
        for speedup in args.speedup:
            frames = received_frames(vehicles, args.ticks, rate_hz, speedup)
            for name, with_rerun, with_rundir in (("run directory", False, True), ("rerun", True, False),
                                                  ("rerun + run directory", True, True)):
                with tempfile.TemporaryDirectory(prefix="mavformation-bench-") as tmp:
                    root = Path(tmp)
                    sink, tap = _sinks(root, rerun=with_rerun, rundir=with_rundir)
                    cost = measure_sink_overhead(functools.partial(_same, sink), vehicles=vehicles,
                                                 ticks=args.ticks, rate_hz=rate_hz, speedup=speedup,
                                                 tap=tap, frames=frames)
                    rrd = root / "flight.rrd"
                    size = f"{rrd.stat().st_size / 1e6 / (vehicles * minutes):.3f}" if with_rerun else "-"
                wall, cpu = cost.call_wall, cost.call_cpu
                print(f"| {name} | {vehicles} | {speedup:g} | {wall.mean_ms:.3f} / {wall.p99_ms:.3f}, "
                      f"{cpu.mean_ms:.3f} | {cost.per_tick_cpu_ms:.4f} | {100 * cost.core_share:.1f} % "
                      f"| {wall.close_ms:.0f} | {size} |", flush=True)
    return 0


def _same(sink: TelemetrySink) -> TelemetrySink:
    return sink


def _sinks(root: Path, *, rerun: bool, rundir: bool) -> tuple[TelemetrySink, FrameTap | None]:
    """The sinks of one case under `root` (flight.rrd, the run directory) and the Rerun frame tap."""
    sinks: list[TelemetrySink] = [RunDirectorySink(root / "rundir")] if rundir else []
    tap: FrameTap | None = None
    if rerun:
        recorder = _rerun(root / "flight.rrd")
        sinks.append(recorder)
        tap = recorder.tap
    return (sinks[0] if len(sinks) == 1 else FanoutSink(sinks)), tap
