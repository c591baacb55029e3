"""`mavformation report RUN_DIR [--mission MISSION]`: PNG figures and a markdown summary of a flight.

Reads `timeseries.csv` + `scene.json` from the run directory (written by the flight runtime), or
rebuilds the curves from `flight.tlog` (with `--mission` for the world, δpf and the formation shape).
A sweep folder (`mavformation sweep --out DIR`, holding results.parquet) gets the sweep's distributions
instead: δpf vs loss per follower law, success rate per map (`sweep/figures.py`).
Needs matplotlib: `pip install 'mavformation[report]'`.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mavformation.commands.replay import context_from_mission
from mavformation.sweep.results import RESULTS_FILE
from mavformation.telemetry.report import write_report


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("report", help="figures (PNG) and a markdown summary of a run directory",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=Path, help="the flight's run directory, or a sweep's folder")
    parser.add_argument("--mission", type=Path, default=None,
                        help="mission TOML, used when the run directory has no timeseries.csv/scene.json")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    if (args.run_dir / RESULTS_FILE).exists():
        from mavformation.sweep.figures import write_sweep_figures  # noqa: PLC0415 - needs pyarrow

        for path in write_sweep_figures(args.run_dir):
            print(path)
        return 0
    context = context_from_mission(args.mission, plan=False) if args.mission is not None else None
    for path in write_report(args.run_dir, context=context):
        print(path)
    return 0
