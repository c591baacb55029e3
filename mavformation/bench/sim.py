"""Simulator benchmark: real-time factor, CPU use and telemetry jitter versus fleet size.

A thin relay: the ground side may not import the simulator package, so this runs
``python -m mavformation_sim.bench`` as a subprocess with the same arguments and passes its table through.
"""

from __future__ import annotations

import argparse
import subprocess
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vehicles", default="1,10,50,100,200", help="comma-separated fleet sizes")
    parser.add_argument("--speedup", type=float, default=1.0, help="speed-up for the --vehicles cases")
    parser.add_argument("--extra", default="7@20", help="extra cases N@K (N vehicles at speed-up K)")
    parser.add_argument("--duration", type=float, default=8.0, help="measured wall seconds per case")
    parser.add_argument("--warmup", type=float, default=2.0, help="wall seconds before measuring")


def run(args: argparse.Namespace) -> int:
    cmd = [
        sys.executable,
        "-m",
        "mavformation_sim.bench",
        "--vehicles",
        args.vehicles,
        "--speedup",
        str(args.speedup),
        "--extra",
        args.extra,
        "--duration",
        str(args.duration),
        "--warmup",
        str(args.warmup),
    ]
    return subprocess.run(cmd, check=False).returncode
