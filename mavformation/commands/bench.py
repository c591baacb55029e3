"""`mavformation bench PROTOCOL ...`: benchmarks that print numbers (never asserted in tests).

Each protocol is a module `mavformation.bench.<name>` exposing `add_arguments(parser)` and
`run(args) -> int`.
"""

from __future__ import annotations

import importlib
from typing import Any

PROTOCOLS: tuple[str, ...] = ("planners", "telemetry", "formation", "free_space", "bridge", "sim", "flights",
                              "upload", "sweep", "viewer", "assembly", "calibration")


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("bench", help="run a benchmark protocol and print its table")
    protocols = parser.add_subparsers(dest="protocol", required=True, metavar="PROTOCOL")
    for name in PROTOCOLS:
        module = importlib.import_module(f"mavformation.bench.{name}")
        sub = protocols.add_parser(name, help=(module.__doc__ or "").strip().splitlines()[0])
        module.add_arguments(sub)
        sub.set_defaults(handler=module.run)
