"""``python -m mavformation_sim.calibration record|replay``: record a trace from a real vehicle, or replay
traces through the simulator and print the RMS distance per trace (docs/calibration.md)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from .recorder import RecordError, record
from .replay import replay
from .trace import read_trace, write_trace

DATA = Path(__file__).resolve().parents[2] / "tests" / "data" / "sitl"


def _pairs(items: list[str], what: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise SystemExit(f"{what} {item!r}: expected NAME=VALUE")
        out[name] = value
    return out


def _floats(items: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for name, value in _pairs(items, "--param").items():
        try:
            out[name] = float(value)
        except ValueError:
            raise SystemExit(f"--param {name}={value!r}: not a number") from None
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m mavformation_sim.calibration",
                                description=(__doc__ or "").splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="fly the standard programme on a real vehicle "
                                        "(PX4: OFFBOARD, ArduCopter: GUIDED)")
    rec.add_argument("--connect", required=True, help="pymavlink address, e.g. udpin:127.0.0.1:14540")
    rec.add_argument("--out", type=Path, required=True, help="the trace to write (.csv.gz)")
    rec.add_argument("--param", action="append", default=[], help="NAME=VALUE set on the vehicle first")
    rec.add_argument("--meta", action="append", default=[], help="KEY=VALUE header line (commit, airframe)")
    rec.add_argument("--altitude", type=float, default=5.0, help="hover height above the take-off point (m)")
    rep = sub.add_parser("replay", help="replay traces through the simulator; print RMS per trace")
    rep.add_argument("traces", nargs="*", type=Path, help=f"traces (default: every *.csv.gz in {DATA})")
    rep.add_argument("--param", action="append", default=[], help="NAME=VALUE set in the sim on top")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "record":
        try:
            trace = record(args.connect, _floats(args.param), _pairs(args.meta, "--meta"),
                           altitude_m=args.altitude)
        except RecordError as exc:
            print(f"record: {exc}", file=sys.stderr)
            return 1
        write_trace(args.out, trace)
        print(f"{args.out}: {len(trace.setpoints)} setpoints, {len(trace.states)} states")
        return 0
    paths = args.traces or sorted(DATA.glob("*.csv.gz"))
    overrides = _floats(args.param)
    print(f"{'trace':<34} {'params':<26} {'RMS m':>6} {'peak m':>6} {'rise real s':>11} {'rise sim s':>10}")
    for path in paths:
        try:
            trace = read_trace(path)
            result = replay(trace, overrides)
        except (OSError, ValueError, KeyError) as exc:
            print(f"replay: {exc}", file=sys.stderr)
            return 2
        params = " ".join(f"{k}={v:g}" for k, v in {**trace.params, **overrides}.items()) or "defaults"
        print(f"{path.name:<34} {params:<26} {result.rms_m:6.3f} {result.peak_m:6.3f} "
              f"{result.rise_time_s(simulated=False):11.2f} {result.rise_time_s(simulated=True):10.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
