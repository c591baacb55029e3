"""Simulator calibration: RMS distance of the built-in simulator from recorded real-autopilot traces.

A thin relay like `bench sim`: the ground side may not import the simulator package, so this runs
``python -m mavformation_sim.calibration replay`` (the traces under tests/data/sitl/ by default) and passes
its table through.
"""

from __future__ import annotations

import argparse
import subprocess
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("traces", nargs="*", help="trace files (default: tests/data/sitl/*.csv.gz)")
    parser.add_argument("--param", action="append", default=[], help="NAME=VALUE set in the sim on top")


def run(args: argparse.Namespace) -> int:
    cmd = [sys.executable, "-m", "mavformation_sim.calibration", "replay", *args.traces]
    for item in args.param:
        cmd += ["--param", item]
    return subprocess.run(cmd, check=False).returncode
