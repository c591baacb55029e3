"""`mavformation fly MISSION`: plan, deform and fly the formation over MAVLink, then print its summary.

By default the built-in simulator is started (spawned from the mission, on free loopback ports) and
stopped afterwards; `--connect` flies external vehicles instead (PX4 / ArduPilot SITL or hardware).
Every run writes a run directory (`runs/<mission>-<timestamp>/` or `--out DIR`) with `flight.tlog`,
`flight.rrd`, `summary.json`, `scene.json`, `timeseries.csv` (and `sim.log` for the built-in sim).
Exit code 0 when the formation reached the goal safely (separation and clearance from telemetry), 1 when
the flight failed, was aborted or breached a safety limit, 2 for bad input. Ctrl-C, SIGTERM and SIGHUP
abort the flight: every vehicle is switched to HOLD and the results are written.

On stderr a line names each step (planning, simulator, connecting, each phase, fleet events), then the
progress line: [phase] t = vehicle time since the simulator or autopilot booted; σ = the formation
centre's arc length along the planned tape / the tape's length; δpf = the formation error now (largest
distance of a vehicle from where the affine formation puts it); clear = the smallest obstacle clearance
of any vehicle body; sep = the closest pair's distance (centre to centre); ×K = vehicle seconds per
ground second achieved (lockstep lowers it when the ground is late); STALE = sysids not heard from.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time
from pathlib import Path
from typing import Any, Literal, TextIO

from mavformation.bridge.signing import SigningKey
from mavformation.commands.vehicles import add_vehicle_arguments, connect_of, fleet_from_args
from mavformation.config import FOLLOWER_LAWS, PLANNER_NAMES, SHAPE_MODES
from mavformation.errors import MavformationError
from mavformation.runtime.abort import SIGNAL_REASONS, AbortSwitch, signal_handlers
from mavformation.runtime.flight import Progress
from mavformation.runtime.session import FlyRequest, FlyResult, Overrides, fly_mission
from mavformation.runtime.simproc import Outage, SimOptions
from mavformation.runtime.summary import format_table
from mavformation.telemetry.targets import add_rerun_argument

_REDRAW_S = 0.25  # terminal progress line
_LOG_EVERY_S = 10.0  # non-terminal progress line


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("fly", help="fly a mission over MAVLink (built-in simulator by default)",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("mission", type=Path, help="mission file (TOML)")
    parser.add_argument("--connect", metavar="ENDPOINTS",
                        help="external vehicles: a template such as 'udpin://0.0.0.0:{14540+i}' or a "
                             "comma-separated list, one per vehicle (default: start the built-in simulator)")
    parser.add_argument("--flavour", choices=("auto", "px4", "ardupilot"), default="auto",
                        help="autopilot flavour (auto: from HEARTBEAT; with the built-in sim: its flavour)")
    parser.add_argument("--sim-flavour", choices=("px4", "ardupilot"), default=None,
                        help="flavour of the built-in simulator (default: --flavour, or px4)")
    parser.add_argument("--sim-dynamics", choices=("ideal", "calibrated"), default="ideal",
                        help="built-in sim's vehicle model: ideal (default) or calibrated (checked against "
                             "PX4 SITL or ArduCopter SITL, by flavour: docs/calibration.md)")
    parser.add_argument("--speedup", type=float, default=1.0, help="built-in sim speed-up K (default 1)")
    parser.add_argument("--loss", type=float, default=0.0, help="built-in sim: datagram loss each way (0..1)")
    parser.add_argument("--delay-ms", type=float, default=0.0, help="built-in sim: one-way delay (sim ms)")
    parser.add_argument("--outage", action="append", default=[], metavar="I:T1:T2", type=parse_outage,
                        help="built-in sim: vehicle index I silent from sim time T1 to T2 s (repeatable)")
    parser.add_argument("--planner", choices=PLANNER_NAMES, help="override planner.algorithm")
    parser.add_argument("--seed", type=int, help="override planner.seed")
    parser.add_argument("--map", type=int, dest="map_index", help="map index of a random-map mission")
    parser.add_argument("--shape-mode", choices=SHAPE_MODES, help="override formation.shape_mode")
    parser.add_argument("--follower-law", choices=FOLLOWER_LAWS, help="override control.follower_law")
    parser.add_argument("--rate-hz", type=float, help="override control.rate_hz (loop, setpoints; > 2)")
    parser.add_argument("--offboard-loss-timeout", type=float, metavar="S",
                        help="PX4 COM_OF_LOSS_T to set before OFFBOARD; the stale window is kept 0.5 s "
                             "under it (default: the built-in sim gets 5.5 s, external vehicles keep theirs)")
    parser.add_argument("--silence-timeout", type=float, default=3.0, metavar="S",
                        help="abort when no vehicle was heard from for S ground seconds (default 3)")
    parser.add_argument("--gcs-port", type=int, default=0, metavar="PORT",
                        help="built-in sim: every vehicle's GCS link also sends to this UDP port, e.g. 14550 "
                             "for QGroundControl watching the flight (default: no GCS link)")
    parser.add_argument("--mode", choices=("offboard", "mission"), default="offboard",
                        help="offboard (default): the ground flies the formation; mission: after the "
                             "assembly the vehicles fly their uploaded waypoint plans in AUTO, the ground "
                             "only watches")
    parser.add_argument("--free-run", action="store_true",
                        help="built-in sim: no lockstep (it runs at --speedup even when the ground is late)")
    parser.add_argument("--signing-key", type=Path, metavar="FILE",
                        help="MAVLink 2 signing with this fleet key (mavformation keys new/push): every "
                             "frame signed, unsigned telemetry dropped; the built-in sim signs with it too")
    parser.add_argument("--skip-preflight", action="store_true",
                        help="fly without the preflight checks (mavformation preflight) before take-off")
    parser.add_argument("--dry-run", action="store_true",
                        help="plan, connect and run preflight, then stop: nothing armed, nothing streamed; "
                             "exit 0 on go, 1 on no-go")
    add_vehicle_arguments(parser)
    parser.add_argument("--out", type=Path, help="run directory (default runs/<mission>-<timestamp>)")
    add_rerun_argument(parser, "default: save RUN_DIR/flight.rrd")
    parser.set_defaults(handler=run)


def parse_outage(text: str) -> Outage:
    parts = text.split(":")
    try:
        index, t1, t2 = int(parts[0]), float(parts[1]), float(parts[2])
    except (IndexError, ValueError):
        raise argparse.ArgumentTypeError(f"expected I:T1:T2, got {text!r}") from None
    if index < 0 or not t2 > t1 >= 0.0:
        raise argparse.ArgumentTypeError(f"needs I >= 0 and 0 <= T1 < T2, got {text!r}")
    return Outage(index, t1, t2)


def request_from_args(args: argparse.Namespace) -> FlyRequest:
    wanted = args.sim_flavour or args.flavour
    sim_flavour: Literal["px4", "ardupilot"] = "ardupilot" if wanted == "ardupilot" else "px4"
    sim = SimOptions(speedup=args.speedup, flavour=sim_flavour, dynamics=args.sim_dynamics,
                     loss=args.loss, delay_ms=args.delay_ms,
                     outages=tuple(args.outage), gcs_port=args.gcs_port, lockstep=not args.free_run,
                     radio=args.sim_radio, params=tuple(args.sim_param),
                     signing_key=args.signing_key)
    if args.dry_run and args.skip_preflight:
        raise ValueError("--dry-run runs the preflight checks; it cannot --skip-preflight")
    fleet = fleet_from_args(args)
    overrides = Overrides(planner=args.planner, seed=args.seed, shape_mode=args.shape_mode,
                          follower_law=args.follower_law, rate_hz=args.rate_hz)
    flight: dict[str, object] = {"silence_abort_wall_s": args.silence_timeout, "mode": args.mode}
    if args.signing_key is not None:
        flight["signing"] = SigningKey.from_file(args.signing_key)  # KeyFileError: one line, exit 2
    if args.offboard_loss_timeout is not None:
        flight["offboard_loss_timeout_s"] = args.offboard_loss_timeout
    return FlyRequest(mission_path=args.mission, map_index=args.map_index, settings=tuple(args.settings),
                      overrides=overrides,
                      connect=connect_of(fleet, args.connect),
                      flavour=fleet.flavour if fleet is not None else args.flavour, sim=sim, out=args.out,
                      rerun=tuple(args.rerun) if args.rerun else None, flight=flight, fleet=fleet,
                      preflight=not args.skip_preflight, dry_run=args.dry_run,
                      home_tolerance_m=args.home_tolerance)


class ProgressLine:
    """The live progress line on stderr: redrawn in place on a terminal, a line every 10 s otherwise."""

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = -1e9
        self._drawn = False

    def __call__(self, p: Progress) -> None:
        now = time.monotonic()
        if now - self._last < (_REDRAW_S if self.tty else _LOG_EVERY_S):
            return
        self._last = now
        stale = f" STALE {list(p.stale_sysids)}" if p.stale_sysids else ""
        text = (f"[{p.phase:>8}] t {p.vehicle_time_s:7.1f} s  σ {p.sigma_m:6.1f}/{p.length_m:.1f} m  "
                f"δpf {p.dpf_m:5.2f} m  clear {p.clearance_m:5.2f} m  sep {p.separation_m:4.2f} m  "
                f"×{p.clock_rate:.1f}{stale}")
        if self.tty:
            self.stream.write("\r" + text + "\033[K")
            self._drawn = True
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def stage(self, text: str) -> None:
        """A step of the flight (planning, connecting, a phase, a fleet event): its own line, at once."""
        self.stream.write(("\r\033[K" if self._drawn else "") + f"mavformation fly: {text}\n")
        self.stream.flush()
        self._drawn = False

    def close(self) -> None:
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()


async def _fly(request: FlyRequest, line: ProgressLine) -> FlyResult:
    """The flight with Ctrl-C, SIGTERM and SIGHUP routed into its abort path."""
    abort = AbortSwitch()
    with signal_handlers(abort):
        return await fly_mission(request, line, abort=abort, stage=line.stage)


def run(args: argparse.Namespace) -> int:
    try:
        request = request_from_args(args)
    except ValueError as exc:
        raise MavformationError(str(exc)) from exc
    line = ProgressLine()
    try:
        result = asyncio.run(_fly(request, line))
    finally:
        line.close()
    summary = result.summary
    if result.preflight is not None:
        print(result.preflight.table())
    print(format_table([summary]))
    print(summary["outcome"])
    print(f"run directory: {result.run_dir}")
    if result.serving is not None:
        from mavformation.telemetry.targets import finish, serve_then_finish  # noqa: PLC0415 - loads rerun

        if summary["reason"] in SIGNAL_REASONS.values():
            finish(result.serving)  # a signal asked the process to end: do not stay up serving
        else:
            serve_then_finish(result.serving)
    return 0 if summary["success"] else 1
