"""The `mavformation` command line: a thin argparse shell over the command modules.

Each module in `mavformation.commands` exposes `register(subparsers)`; the handler it installs returns an
exit code. Errors that are the user's (a bad mission, an unreachable vehicle) print one line, no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence

# One BLAS thread: the work here is many small dense products (≤ a few hundred rows: stress selection,
# control ticks), where a second OpenBLAS thread gains nothing on two cores and, when the machine is
# busy, spin-waits: the stress selection of 50 vehicles took 5–10 s instead of 0.2 s. It must be set
# before numpy loads; a user's own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from mavformation import __version__
from mavformation.errors import MavformationError

COMMAND_MODULES: tuple[str, ...] = ("plan", "fly", "preflight", "replay", "report", "bench", "export",
                                     "import_plan", "upload", "download", "sweep", "keys", "homes")

DESCRIPTION = """\
Plan a UAV formation's path through clutter (BI-APF-RRT + certified B-spline), deform it along the path
(stress-matrix affine formation), fly it over MAVLink against the built-in PX4-like simulator or real
autopilots, and look at it in Rerun. Start with: mavformation fly missions/u_trap.toml"""


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The full parser, or with only `command`'s module imported when it names one.

    Importing every command pulls in rerun and pymavlink (~1 s); `mavformation plan` needs neither.
    """
    parser = argparse.ArgumentParser(
        prog="mavformation", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"mavformation {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in (command,) if command in COMMAND_MODULES else COMMAND_MODULES:
        importlib.import_module(f"mavformation.commands.{name}").register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # the first bare word is the command (the top-level options take no values)
    parser = build_parser(next((a for a in argv if not a.startswith("-")), None))
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    try:
        code: int = args.handler(args)
    except MavformationError as exc:
        print(f"mavformation {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mavformation {args.command}: interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
