"""`mavformation-sim`: start N simulated vehicles and print their endpoints as one JSON line.

stdout carries machine-readable JSON lines only (flushed): first ``{"event": "ready", ...}`` with every
vehicle's endpoints once all sockets are bound, then on SIGINT/SIGTERM ``{"event": "stats", ...}`` with the
counters of malformed/ignored input and the achieved real-time factor. Logs go to stderr.

``--lockstep``: the pacing channel. stdin carries grants, one sim time in seconds per line ("you may run
to sim time T"); sim time waits at the latest grant and each stop is reported on stdout as
``{"event": "at", "sim_time_s": T}``. Without ``--lockstep`` the sim runs free at its speed-up.

The ground went away — stdin closed (``--lockstep``) or the ``--parent-pid`` process gone — the sim
lands every airborne vehicle (disarms the armed ones on the ground), keeps simulating at its speed-up until
all are disarmed (at most ``LAND_TIMEOUT_S`` sim seconds), then exits as on SIGTERM.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import math
import os
import signal
import sys
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .flavour import DYNAMICS, flavour_named
from .geo import GeoOrigin, local_origins, scatter_spawns
from .link import Impairment
from .ports import MAX_VEHICLES
from .server import SimConfig, SimServer
from .signing import read_key_file

DEFAULT_HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich)
SPAWN_SPACING_M = 3.0
_PORT_MAX = 65535
_PARENT_POLL_S = 0.5  # wall seconds between --parent-pid checks
LAND_TIMEOUT_S = 180.0  # sim seconds to land and disarm once the ground went away (10 m at 1 m/s: ~15 s)
DISARMED_LINGER_S = 2.0  # sim seconds of HEARTBEATs (1 Hz) after the last disarm, before exiting


def _floats(text: str, n: int, what: str) -> list[float]:
    parts = text.split(",") if n > 1 else [text]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{what}: expected {n} comma-separated numbers, got {text!r}"
        ) from None
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{what}: expected {n} finite numbers, got {text!r}")
    return values


def _outage(text: str) -> tuple[int, float, float]:
    parts = text.split(":")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(
            f"--outage expects I:T1:T2 (vehicle index, sim seconds), got {text!r}"
        )
    try:
        vehicle, t1, t2 = int(parts[0]), float(parts[1]), float(parts[2])
    except ValueError:
        raise argparse.ArgumentTypeError(f"--outage expects I:T1:T2 with numbers, got {text!r}") from None
    if vehicle < 0 or not t2 > t1 >= 0:
        raise argparse.ArgumentTypeError(f"--outage needs I >= 0 and 0 <= T1 < T2, got {text!r}")
    return vehicle, t1, t2


def _impair(text: str) -> tuple[int, str, float, float, float]:
    parts = text.split(":")
    if len(parts) not in (4, 5) or parts[1] not in ("up", "down", "both"):
        raise argparse.ArgumentTypeError(
            f"--impair expects I:up|down|both:LOSS:DELAY_MS[:JITTER_MS], got {text!r}"
        )
    try:
        numbers = [float(x) for x in parts[2:]]
        vehicle = int(parts[0])
    except ValueError:
        raise argparse.ArgumentTypeError(f"--impair expects numbers, got {text!r}") from None
    jitter = numbers[2] if len(numbers) == 3 else 0.0
    return vehicle, parts[1], numbers[0], numbers[1], jitter


def _param(text: str) -> tuple[int | None, str, float]:
    index, _, assignment = text.rpartition(":")
    name, sep, value = assignment.partition("=")
    try:
        return (int(index) if index else None), name.strip(), float(value) if sep else math.nan
    except ValueError:
        raise argparse.ArgumentTypeError(f"--param expects [I:]NAME=VALUE, got {text!r}") from None


def _port(lowest: int) -> Callable[[str], int]:
    """A parser of one UDP/TCP port number in `lowest`..65535 (below 1: the flag's special values)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
        if not lowest <= value <= _PORT_MAX:
            raise argparse.ArgumentTypeError(f"must lie in {lowest}..{_PORT_MAX}, got {value}")
        return value

    return parse


def _metres(flag: str) -> Callable[[str], float]:
    """A parser of one distance >= 0 for `flag` (its errors name the flag)."""

    def parse(text: str) -> float:
        value = _floats(text, 1, flag)[0]
        if value < 0.0:
            raise argparse.ArgumentTypeError(f"{flag} must be >= 0, got {text!r}")
        return value

    return parse


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mavformation-sim", description=__doc__.splitlines()[0])
    p.add_argument(
        "--count", type=int, default=None, help="number of vehicles (sysid 1..N, compid 1); default 1"
    )
    p.add_argument("--spawn-from", type=Path, help="mission TOML: spawn at start + formation positions")
    p.add_argument(
        "--home", type=lambda s: _floats(s, 3, "--home"), help="origin LAT,LON,ALT (deg, deg, m AMSL)"
    )
    p.add_argument(
        "--local-origin",
        choices=("vehicle", "fleet"),
        default="vehicle",
        help="LOCAL_POSITION_NED from each vehicle's own EKF origin at its spawn point (vehicle, as real "
        "vehicles booted apart), or from the one fleet origin (fleet)",
    )
    p.add_argument(
        "--origin-scatter-m",
        type=_metres("--origin-scatter-m"),
        default=0.0,
        help="with --local-origin vehicle: move each EKF origin by a seeded random offset so the origins "
        "spread over this many metres",
    )
    p.add_argument(
        "--spawn-scatter-m",
        type=_metres("--spawn-scatter-m"),
        default=0.0,
        help="move each spawn point by a seeded random offset of up to half this many metres (at least "
        f"{SPAWN_SPACING_M:g} m apart): a fleet that takes off away from its slots",
    )
    p.add_argument("--speedup", type=float, default=1.0, help="sim time = K x wall time")
    p.add_argument("--flavour", choices=("px4", "ardupilot"), default="px4")
    p.add_argument(
        "--dynamics",
        choices=DYNAMICS,
        default="ideal",
        help="the vehicle model: ideal (P loops, the demanded acceleration at once, no drag; the default, "
        "which the formation loop is tuned on) or calibrated (checked against the autopilot's SITL: PX4's "
        "cascade with velocity-loop I/D terms, the attitude lag, drag, the tilt limit in OFFBOARD; "
        "ArduCopter's jerk-limited command shaping in GUIDED before its PID cascade; docs/calibration.md)",
    )
    ports = (
        ("--base-port", 14540, 1, "vehicle i sends its offboard/API stream to BASE+i (clients listen there)"),
        ("--bind-port", 14580, 0, "vehicle i binds BIND+i (0 = OS-chosen)"),
        ("--gcs-port", 14550, 0, "GCS link destination port (0 = no GCS link)"),
        ("--gcs-bind-port", 18570, 0, "GCS link binds BIND+i (0 = OS-chosen)"),
        ("--tcp-port", 5760, -1, "ArduPilot: TCP listen port 5760+10i (0 = OS-chosen, -1 = none)"),
    )
    for flag, default, lowest, text in ports:
        p.add_argument(flag, type=_port(lowest), default=default, help=text)
    p.add_argument(
        "--radio-port",
        type=_port(0),
        default=0,
        help="serve the whole fleet on ONE UDP port, as a telemetry radio or mavlink-router does: every "
        "vehicle's offboard link is replaced by a share of one socket that sends to this port and routes "
        "incoming frames by target_system (0 = per-vehicle offboard links)",
    )
    p.add_argument("--radio-bind-port", type=_port(0), default=0,
                   help="the radio socket's port (0 = OS-chosen)")
    p.add_argument(
        "--param",
        type=_param,
        action="append",
        default=[],
        metavar="[I:]NAME=VALUE",
        help="start with parameter NAME at VALUE on vehicle I (every vehicle without I); repeatable",
    )
    p.add_argument("--loss", type=float, default=0.0, help="datagram loss probability, each direction")
    p.add_argument("--delay-ms", type=float, default=0.0, help="one-way delay in sim milliseconds")
    p.add_argument("--jitter-ms", type=float, default=0.0, help="uniform delay jitter (<= delay)")
    p.add_argument("--seed", type=int, default=0, help="seed of the impairment generators")
    p.add_argument(
        "--outage",
        type=_outage,
        action="append",
        default=[],
        help="I:T1:T2 — vehicle I silent (both directions) from sim time T1 to T2 s; repeatable",
    )
    p.add_argument(
        "--impair",
        type=_impair,
        action="append",
        default=[],
        help="I:up|down|both:LOSS:DELAY_MS[:JITTER_MS] — per-vehicle, per-direction override; repeatable "
        "(up = vehicle to ground)",
    )
    p.add_argument(
        "--parent-pid",
        type=int,
        default=None,
        help="once this process is no longer our parent (a ground station that was SIGKILLed), land "
        "every airborne vehicle, then exit: the sim never outlives the process that started it",
    )
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="read grants (sim seconds, one per line) from stdin and never run past the latest one; "
        "report each stop as {\"event\": \"at\"} on stdout; stdin closed = the ground is gone",
    )
    p.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        help="MAVLink 2 signing: sign every frame with this key (mavformation keys new) and ignore "
        "unsigned or badly signed input",
    )
    p.add_argument("--log-level", default="WARNING")
    return p


def spawn_from_mission(path: Path, count: int | None) -> tuple[np.ndarray, GeoOrigin]:
    """Spawn points (NED, on the ground) and origin from a mission TOML (core frame x east, y north)."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise SystemExit(f"{path}: cannot read mission: {exc}") from exc

    def need(table: dict[str, Any], key: str, where: str) -> Any:
        if key not in table:
            raise SystemExit(f"{path}: missing key {where}{key}")
        return table[key]

    start = np.array(need(data, "start", ""), dtype=np.float64).reshape(-1)[:2]
    formation = need(data, "formation", "")
    vehicles = need(data, "vehicles", "")
    if not isinstance(formation, dict) or not isinstance(vehicles, dict):
        raise SystemExit(f"{path}: [formation] and [vehicles] must be tables")
    positions = np.array(need(formation, "positions", "formation."), dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 2:
        raise SystemExit(f"{path}: formation.positions must be a list of [x, y] pairs")
    if count is not None and count != len(positions):
        raise SystemExit(f"{path}: --count {count} but the formation has {len(positions)} positions")
    centre = (positions.min(axis=0) + positions.max(axis=0)) / 2.0
    xy = start + positions - centre
    ned = np.stack([xy[:, 1], xy[:, 0], np.zeros(len(xy))], axis=1)
    try:
        origin = GeoOrigin(
            float(need(vehicles, "home_lat_deg", "vehicles.")),
            float(need(vehicles, "home_lon_deg", "vehicles.")),
            float(need(vehicles, "home_alt_m", "vehicles.")),
        )
    except (TypeError, ValueError) as exc:
        raise SystemExit(f"{path}: bad [vehicles] home: {exc}") from exc
    return ned, origin


def config_from_args(args: argparse.Namespace) -> SimConfig:
    if args.spawn_from is not None:
        spawn, origin = spawn_from_mission(args.spawn_from, args.count)
        yaw = np.full(len(spawn), math.pi / 2)  # facing +x (east), the formation's forward direction
    else:
        n = 1 if args.count is None else args.count
        if n < 1:
            raise SystemExit(f"--count must be >= 1, got {n}")
        origin = GeoOrigin(*DEFAULT_HOME)
        # a row along east, SPAWN_SPACING_M apart, centred on the origin
        east = (np.arange(n) - (n - 1) / 2.0) * SPAWN_SPACING_M
        spawn = np.stack([np.zeros(n), east, np.zeros(n)], axis=1)
        yaw = np.zeros(n)
    if args.home is not None:
        origin = GeoOrigin(*args.home)
    spawn = scatter_spawns(spawn, args.spawn_scatter_m, SPAWN_SPACING_M, args.seed)
    count = len(spawn)
    if count > MAX_VEHICLES:
        raise SystemExit(
            f"{count} vehicles: one simulator is one MAVLink network, whose system ids are "
            f"1..{MAX_VEHICLES}; for more, start several simulators on separate --base-port ranges (see "
            f"missions/README.md, 'More than 254 vehicles')"
        )
    for flag in ("base_port", "bind_port", "gcs_bind_port"):  # one port per vehicle from there on
        first = getattr(args, flag)
        if first and first + count - 1 > _PORT_MAX:
            raise SystemExit(f"--{flag.replace('_', '-')} {first}: vehicle {count - 1} would use port "
                             f"{first + count - 1} (> {_PORT_MAX})")
    if args.gcs_port and args.base_port <= args.gcs_port < args.base_port + count:
        raise SystemExit(
            f"offboard ports {args.base_port}..{args.base_port + count - 1} overlap the GCS port "
            f"{args.gcs_port}; pass --base-port or --gcs-port"
        )
    outages: dict[int, list[tuple[float, float]]] = {}
    for vehicle, t1, t2 in args.outage:
        if vehicle >= count:
            raise SystemExit(f"--outage vehicle {vehicle} does not exist (count {count})")
        outages.setdefault(vehicle, []).append((t1, t2))
    overrides: dict[tuple[int, str], tuple[float, float, float]] = {}
    for vehicle, direction, loss, delay_ms, jitter_ms in args.impair:
        if not 0 <= vehicle < count:
            raise SystemExit(f"--impair vehicle {vehicle} does not exist (count {count})")
        for d in ("up", "down") if direction == "both" else (direction,):
            overrides[(vehicle, d)] = (loss, delay_ms, jitter_ms)
    default = (args.loss, args.delay_ms, args.jitter_ms)
    known = flavour_named(args.flavour).new_params(1)
    for vehicle, name, value in args.param:
        if vehicle is not None and not 0 <= vehicle < count:
            raise SystemExit(f"--param vehicle {vehicle} does not exist (count {count})")
        if name not in known or not math.isfinite(value):
            raise SystemExit(f"--param {name}={value}: not a {args.flavour} parameter, or not finite")

    def impairment(vehicle: int, direction: str) -> Impairment:
        loss, delay_ms, jitter_ms = overrides.get((vehicle, direction), default)
        return Impairment(loss, delay_ms / 1000.0, jitter_ms / 1000.0, tuple(outages.get(vehicle, ())))

    try:
        up = tuple(impairment(i, "up") for i in range(count))
        down = tuple(impairment(i, "down") for i in range(count))
        return SimConfig(
            count=count,
            origin=origin,
            spawn_ned_m=spawn,
            spawn_yaw_rad=yaw,
            flavour=args.flavour,
            dynamics=args.dynamics,
            speedup=args.speedup,
            offboard_bind_base=args.bind_port,
            offboard_remote_base=args.base_port,
            gcs_bind_base=args.gcs_bind_port,
            gcs_remote_port=args.gcs_port,
            tcp_base=args.tcp_port,
            up=up,
            down=down,
            seed=args.seed,
            radio_remote_port=args.radio_port,
            radio_bind_port=args.radio_bind_port,
            local_origin_ned_m=local_origins(spawn, args.local_origin, args.origin_scatter_m, args.seed),
            params=tuple(args.param),
            signing_key=read_key_file(args.signing_key) if args.signing_key else None,
        )
    except (ValueError, OSError) as exc:
        raise SystemExit(f"mavformation-sim: {exc}") from exc


def _emit(obj: object) -> None:
    try:
        sys.stdout.write(json.dumps(obj, separators=(",", ":")) + "\n")
        sys.stdout.flush()
    except BrokenPipeError:
        logging.getLogger(__name__).info("stdout closed; not printing %s", type(obj).__name__)


async def _watch_parent(pid: int, gone: asyncio.Event) -> None:
    # a dead parent reparents us (to init or a subreaper), so getppid() changes; polling is the portable way
    while os.getppid() == pid:
        await asyncio.sleep(_PARENT_POLL_S)
    logging.getLogger(__name__).warning("parent process %d is gone", pid)
    gone.set()


class _GrantReader:
    """stdin in lockstep: one sim time per line to ``server.grant``; EOF sets ``gone``."""

    def __init__(self, server: SimServer, gone: asyncio.Event) -> None:
        self._server = server
        self._gone = gone
        self._buffer = b""
        self._fd = sys.stdin.fileno()
        os.set_blocking(self._fd, False)
        asyncio.get_running_loop().add_reader(self._fd, self._readable)

    def _readable(self) -> None:
        try:
            data = os.read(self._fd, 65536)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self.close()
            logging.getLogger(__name__).warning("the lockstep channel (stdin) closed")
            self._gone.set()
            return
        *lines, self._buffer = (self._buffer + data).split(b"\n")
        for line in lines:
            try:
                self._server.grant(float(line))
            except ValueError:
                self._server.grant(math.nan)  # counted as bad_grant

    def close(self) -> None:
        with contextlib.suppress(ValueError, OSError):
            asyncio.get_running_loop().remove_reader(self._fd)


async def _land_then_stop(server: SimServer, gone: asyncio.Event, stop: asyncio.Event) -> None:
    """When the ground is gone: land everything, wait (bounded, sim time) until all disarmed, stop."""
    await gone.wait()
    log = logging.getLogger(__name__)
    server.release_lockstep()
    log.warning("the ground station is gone: %s", "; ".join(server.land_all()))
    start = server.sim_time_s
    while not server.all_disarmed() and server.sim_time_s - start < LAND_TIMEOUT_S:
        await asyncio.sleep(0.05)
    if not server.all_disarmed():
        log.warning("vehicles still armed after %.0f sim s of landing; exiting anyway", LAND_TIMEOUT_S)
    else:  # a little longer, so that whoever listens hears the disarmed HEARTBEATs
        landed = server.sim_time_s
        while server.sim_time_s - landed < DISARMED_LINGER_S:
            await asyncio.sleep(0.05)
    stop.set()


async def _serve(config: SimConfig, parent_pid: int | None = None, lockstep: bool = False) -> None:
    server = SimServer(config)
    stop = asyncio.Event()
    gone = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        await server.start()
    except OSError as exc:
        await server.close()
        raise SystemExit(f"mavformation-sim: {exc}") from exc
    _emit(server.endpoints())
    tasks = [asyncio.create_task(_land_then_stop(server, gone, stop))]
    if parent_pid is not None:
        tasks.append(asyncio.create_task(_watch_parent(parent_pid, gone)))
    reader = None
    if lockstep:
        server.enable_lockstep(lambda t: _emit({"event": "at", "sim_time_s": t}))
        reader = _GrantReader(server, gone)
    try:
        await server.run(stop)
    finally:
        if reader is not None:
            reader.close()
        for task in tasks:
            task.cancel()
        _emit(server.stats())
        await server.close()


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=args.log_level.upper(),
        stream=sys.stderr,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    config = config_from_args(args)
    asyncio.run(_serve(config, args.parent_pid, args.lockstep))
    return 0
