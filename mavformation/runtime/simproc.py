"""The built-in simulator as a child process: started on free loopback ports, stopped on every exit path.

`SimProcess.start` runs `python -m mavformation_sim` (same interpreter, so the same install) spawned from
the mission, waits for its machine-readable `{"event": "ready", ...}` stdout line and exposes one
endpoint per vehicle for the bridge. The ground side listens (`udpin://127.0.0.1:PORT`) on a block of
consecutive ports found free just before the start (the PX4 scheme "vehicle i sends to BASE+i"), the
sim binds OS-chosen ports. A free block is also *reserved* (`free_port_block`: one advisory lock file
per port, held until `stop`): between the probe and the ground's own bind a second or so passes, in
which a parallel flight (another sweep worker) probing the same block would find it free too. `stop`
sends SIGINT, waits, then kills, and reads the sim's final `stats` line (achieved real-time factor, drop
counters). The runtime and the sim share no code: this module only speaks the sim's command line and
its JSON lines.

With `SimOptions.lockstep` (the default) the sim runs `--lockstep`: its stdin is the pacing channel held
by `SimProcess.lockstep` (`lockstep.py`), its `at` lines are routed there by a reader task, and a closed
stdin (this process died, even by SIGKILL) makes the sim land its vehicles before it exits. `exited()`
completes when the process is gone, so a flight can abort at once when its simulator dies.
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import json
import logging
import os
import random
import signal
import socket
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

from mavformation.errors import LinkError
from mavformation.runtime.lockstep import Lockstep

log = logging.getLogger(__name__)

HOST = "127.0.0.1"
READY_TIMEOUT_S = 20.0
STOP_TIMEOUT_S = 5.0
# below Linux's ephemeral range (32768-60999), so the OS-chosen ports the sim binds never land in it
_PORT_RANGE = (20000, 32768)
_PORT_TRIES = 200
_LOCK_DIR = Path(tempfile.gettempdir()) / "mavformation-ports"


@dataclass(frozen=True, slots=True)
class Outage:
    """Vehicle `index` (0-based formation order) silent in both directions from t1 to t2 sim seconds."""

    index: int
    start_s: float
    end_s: float

    def arg(self) -> str:
        return f"{self.index}:{self.start_s:g}:{self.end_s:g}"


@dataclass(frozen=True, slots=True)
class SimOptions:
    """How to run the built-in simulator.

    loss: datagram loss probability in each direction of every link; delay_ms: one-way delay (sim ms).
    gcs_port: where each vehicle's GCS link sends (0 = no GCS link), e.g. for an independent listener.
    lockstep: pace the sim from this process (`lockstep.py`); False = free-running at `speedup`.
    radio: the whole fleet on ONE UDP port (`--radio-port`, a telemetry radio / mavlink-router) instead
        of one port per vehicle. params: `[I:]NAME=VALUE` parameters the vehicles start with.
    local_origin / origin_scatter_m: each vehicle's LOCAL_NED from its own EKF origin at its spawn point,
        scattered over that many metres (`vehicle`, as real vehicles), or from one shared origin (`fleet`).
    spawn_scatter_m: the vehicles take off up to half that many metres from their formation slots.
    dynamics: the sim's vehicle model, `ideal` (the default) or `calibrated` (the flavour's cascade checked
        against PX4 SITL or ArduCopter SITL, docs/calibration.md).
    """

    speedup: float = 1.0
    flavour: Literal["px4", "ardupilot"] = "px4"
    dynamics: Literal["ideal", "calibrated"] = "ideal"
    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    outages: tuple[Outage, ...] = ()
    gcs_port: int = 0
    seed: int = 0
    lockstep: bool = True
    radio: bool = False
    params: tuple[str, ...] = ()
    local_origin: Literal["vehicle", "fleet"] = "vehicle"
    origin_scatter_m: float = 0.0
    spawn_scatter_m: float = 0.0
    signing_key: Path | None = None  # the vehicles sign with this key file (MAVLink 2 signing)

    def __post_init__(self) -> None:
        if not self.speedup > 0.0:
            raise ValueError(f"speedup must be > 0 (got {self.speedup!r})")
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"loss must lie in [0, 1) (got {self.loss!r})")
        if self.delay_ms < 0.0 or self.jitter_ms < 0.0:
            raise ValueError(f"delay_ms and jitter_ms must be >= 0 (got {self.delay_ms}, {self.jitter_ms})")
        for name in ("origin_scatter_m", "spawn_scatter_m"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0 (got {getattr(self, name)!r})")
        if not 0 <= self.gcs_port <= 65535:
            raise ValueError(f"gcs_port must be a UDP port 0..65535 (got {self.gcs_port})")


def _block_free(base: int, count: int, kind: int) -> bool:
    socks: list[socket.socket] = []
    try:
        for port in range(base, base + count):
            s = socket.socket(socket.AF_INET, kind)
            socks.append(s)
            s.bind((HOST, port))
        return True
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()


class PortBlock:
    """Ports base..base+count-1, reserved for this process until `release()` (or its exit: the kernel
    drops a dead process's locks, so a crash leaves no stale reservation)."""

    def __init__(self, base: int, fds: list[int]) -> None:
        self.base = base
        self._fds = fds

    def release(self) -> None:
        for fd in self._fds:
            os.close(fd)  # closing the file drops its lock
        self._fds = []

    def __enter__(self) -> PortBlock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _reserve(base: int, count: int) -> list[int] | None:
    """Non-blocking exclusive locks on every port's lock file; None (nothing held) if one is taken."""
    _LOCK_DIR.mkdir(exist_ok=True)
    fds: list[int] = []
    try:
        for port in range(base, base + count):
            fd = os.open(_LOCK_DIR / f"{port}.lock", os.O_CREAT | os.O_RDWR, 0o666)
            fds.append(fd)
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        for fd in fds:
            os.close(fd)
        return None
    return fds


def free_port_block(count: int, *, start: int | None = None) -> PortBlock:
    """A block of `count` consecutive UDP ports on loopback, free right now and reserved against every
    other mavformation process until released.

    Candidates are random in a range below the OS's ephemeral ports (so parallel callers spread out
    and the sim's own OS-chosen ports cannot take them); LinkError if nothing is found.
    """
    rng = random.Random()
    for attempt in range(_PORT_TRIES):
        base = start + attempt * count if start is not None else rng.randrange(*_PORT_RANGE)
        if not _PORT_RANGE[0] <= base <= _PORT_RANGE[1] - count:
            continue
        fds = _reserve(base, count)  # reserve first: a port another flight holds is not probed at all
        if fds is None:
            continue
        if _block_free(base, count, socket.SOCK_DGRAM):
            return PortBlock(base, fds)
        PortBlock(base, fds).release()
    raise LinkError(f"no block of {count} free UDP ports on {HOST}")


@dataclass(slots=True)
class SimProcess:
    """A running simulator. Use `async with await SimProcess.start(...)` or call `stop()` in a finally."""

    process: asyncio.subprocess.Process
    ready: dict[str, Any]
    ports: PortBlock
    log_path: Path | None
    stats: dict[str, Any] | None = None
    lockstep: Lockstep | None = None
    _log_file: Any = field(default=None, repr=False)
    _events: dict[str, asyncio.Future[dict[str, Any]]] = field(default_factory=dict, repr=False)
    _reader: asyncio.Task[None] | None = field(default=None, repr=False)

    @classmethod
    async def start(cls, mission_path: str | Path, count: int, options: SimOptions, *,
                    log_path: Path | None = None, ready_timeout_s: float = READY_TIMEOUT_S,
                    period_s: float = 0.05) -> SimProcess:
        """Start the sim spawned from `mission_path` (`count` vehicles); LinkError (with the tail of its
        stderr) if it does not become ready. `period_s`: the lockstep grant step (the control period)."""
        ports = free_port_block(count)
        base = ports.base
        args = [sys.executable, "-m", "mavformation_sim", "--spawn-from", str(mission_path),
                "--speedup", f"{options.speedup:g}", "--flavour", options.flavour,
                "--dynamics", options.dynamics,
                "--base-port", str(base), "--bind-port", "0", "--gcs-port", str(options.gcs_port),
                "--gcs-bind-port", "0", "--tcp-port", "-1", "--seed", str(options.seed),
                "--parent-pid", str(os.getpid())]
        if options.lockstep:
            args.append("--lockstep")
        if options.loss:
            args += ["--loss", f"{options.loss:g}"]
        if options.signing_key is not None:
            args += ["--signing-key", str(options.signing_key)]
        if options.delay_ms:
            args += ["--delay-ms", f"{options.delay_ms:g}", "--jitter-ms", f"{options.jitter_ms:g}"]
        for outage in options.outages:
            args += ["--outage", outage.arg()]
        for param in options.params:
            args += ["--param", param]
        if options.radio:  # the ground listens on `base`, where the radio sends (its first port is enough)
            args += ["--radio-port", str(base)]
        args += ["--local-origin", options.local_origin,
                 "--origin-scatter-m", f"{options.origin_scatter_m:g}",
                 "--spawn-scatter-m", f"{options.spawn_scatter_m:g}"]
        log_file = open(log_path, "wb") if log_path is not None else None  # noqa: SIM115 - closed in stop()
        stderr: Any = log_file if log_file is not None else asyncio.subprocess.DEVNULL
        log.info("starting the simulator: %s", " ".join(args))
        # A session of its own: a terminal's Ctrl-C reaches only the ground process, which first makes
        # the fleet safe over MAVLink and then stops the sim itself (`stop`). If the ground process is
        # killed outright (SIGKILL), the closed lockstep stdin (or `--parent-pid`) makes the sim land its
        # vehicles and exit instead of orphaning them in the air.
        stdin = asyncio.subprocess.PIPE if options.lockstep else asyncio.subprocess.DEVNULL
        try:
            process = await asyncio.create_subprocess_exec(*args, stdin=stdin, stdout=asyncio.subprocess.PIPE,
                                                           stderr=stderr, start_new_session=True)
        except BaseException:
            ports.release()
            if log_file is not None:
                log_file.close()
            raise
        sim = cls(process, {}, ports, log_path, _log_file=log_file)
        if options.lockstep:
            sim.lockstep = Lockstep(sim._send_grant, period_s)
        loop = asyncio.get_running_loop()
        sim._events = {name: loop.create_future() for name in ("ready", "stats", "exit")}
        sim._reader = asyncio.create_task(sim._read_stdout(), name="simulator stdout")
        try:
            sim.ready = await asyncio.wait_for(asyncio.shield(sim._events["ready"]), ready_timeout_s)
        except BaseException as exc:
            await sim.stop()
            if isinstance(exc, TimeoutError | EOFError):
                raise LinkError(f"the simulator did not become ready in {ready_timeout_s:g} s "
                                f"(exit code {process.returncode}){sim._stderr_tail()}") from None
            raise
        return sim

    def _send_grant(self, until_s: float) -> None:
        stdin = self.process.stdin
        if stdin is None or stdin.is_closing():
            raise BrokenPipeError("the simulator's stdin is closed")
        stdin.write(f"{until_s!r}\n".encode())

    async def _read_stdout(self) -> None:
        """Route the sim's JSON lines: ready / stats to their futures, `at` to the lockstep."""
        assert self.process.stdout is not None
        try:
            while line := await self.process.stdout.readline():
                try:
                    data = json.loads(line)
                except json.JSONDecodeError:
                    log.debug("sim stdout: %r", line)
                    continue
                if not isinstance(data, dict):
                    continue
                event = data.get("event")
                if event == "at" and self.lockstep is not None:
                    self.lockstep.on_stop(float(data["sim_time_s"]))
                elif event in ("ready", "stats") and not self._events[event].done():
                    self._events[event].set_result(data)
        finally:
            if self.lockstep is not None:
                self.lockstep.close()
            for name, future in self._events.items():
                if future.done():
                    continue
                if name == "exit":
                    future.set_result({})
                else:
                    future.set_exception(EOFError("simulator stdout closed"))
                    future.exception()  # retrieved: nobody may be waiting for it any more

    async def exited(self) -> int | None:
        """Completes when the simulator's stdout closed (it exited); its exit code."""
        await asyncio.shield(self._events["exit"])
        with contextlib.suppress(TimeoutError):
            return await asyncio.wait_for(self.process.wait(), STOP_TIMEOUT_S)
        return None

    def _stderr_tail(self) -> str:
        if self.log_path is None or not self.log_path.exists():
            return ""
        if self._log_file is not None:
            self._log_file.flush()
        tail = self.log_path.read_text(errors="replace").strip().splitlines()[-5:]
        return (": " + " | ".join(tail)) if tail else ""

    @property
    def count(self) -> int:
        return int(self.ready["count"])

    @property
    def endpoints(self) -> list[str]:
        """One bridge endpoint per vehicle index (the ground listens where vehicle i sends), or the one
        endpoint of the radio that carries them all."""
        if self.ready.get("radio"):
            return [f"udpin://{HOST}:{self.base_port}"]
        return [f"udpin://{HOST}:{self.base_port + i}" for i in range(self.count)]

    @property
    def base_port(self) -> int:
        return self.ports.base

    @property
    def sysids(self) -> list[int]:
        return [int(v["sysid"]) for v in self.ready["vehicles"]]

    @property
    def real_time_factor(self) -> float | None:
        """The sim's achieved real-time factor (from its final stats line; None before `stop`)."""
        value = None if self.stats is None else self.stats.get("real_time_factor")
        return None if value is None else float(value)

    async def stop(self) -> None:
        """SIGINT, wait up to STOP_TIMEOUT_S for the stats line and exit, then kill. Idempotent."""
        proc = self.process
        if proc.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGINT)
            try:
                if self.stats is None and self.ready:
                    with contextlib.suppress(EOFError):
                        self.stats = await asyncio.wait_for(asyncio.shield(self._events["stats"]),
                                                            STOP_TIMEOUT_S)
                await asyncio.wait_for(proc.wait(), STOP_TIMEOUT_S)
            except TimeoutError:
                log.warning("the simulator did not stop on SIGINT; killing it")
                with contextlib.suppress(ProcessLookupError):
                    proc.kill()
                await proc.wait()
        elif self.stats is None and self._events.get("stats") is not None and self._events["stats"].done():
            with contextlib.suppress(EOFError):
                self.stats = self._events["stats"].result()
        if self._reader is not None:
            with contextlib.suppress(TimeoutError, asyncio.CancelledError):
                await asyncio.wait_for(self._reader, STOP_TIMEOUT_S)
            self._reader = None
        if proc.stdin is not None and not proc.stdin.is_closing():
            proc.stdin.close()
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None
        self.ports.release()  # the ground has closed its links by now (the flight ended before stop)

    async def __aenter__(self) -> SimProcess:
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                        tb: TracebackType | None) -> None:
        await self.stop()

