"""Where a recording goes: `--rerun save PATH | spawn [PORT] | connect URL | serve [[HOST:]PORT]`.

`open_rerun` builds one explicit `rr.RecordingStream` (never the global one) with wall-clock
`log_time` off, so the same flight gives the same file. Anything served binds to 127.0.0.1 unless a
host is given explicitly. A live target can also write a file at the same time (`also_save`).
rerun is imported only when a stream is opened, so commands whose recording is optional (`plan`) can
declare `--rerun` with `add_rerun_argument` without paying the rerun import (~0.5 s).
"""

from __future__ import annotations

import argparse
import atexit
import logging
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal
from urllib.parse import quote, urlsplit

from mavformation.errors import MavformationError

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

    from mavformation.telemetry.stream import DeferredStream

log = logging.getLogger(__name__)

RerunMode = Literal["save", "spawn", "connect", "serve", "off"]
MODES: tuple[RerunMode, ...] = ("save", "spawn", "connect", "serve", "off")
DEFAULT_VIEWER_PORT = 9876
DEFAULT_CONNECT_URL = f"rerun+http://127.0.0.1:{DEFAULT_VIEWER_PORT}/proxy"
SERVER_MEMORY_LIMIT = "256MiB"  # a one-minute 7-vehicle flight is ~2 MB; the oldest data goes first
# A flight's live view (`liveview.py`): its scene and blueprint (static and persistent, ~70 KB for
# u_trap, kept) plus the newest ~10 s of its temporal messages (~5 KB/s), so a viewer opened late is
# not first fed the whole flight
LIVE_SERVER_MEMORY_LIMIT = "128KiB"
FLUSH_TIMEOUT_S = 15.0  # a live viewer that went away must not hang the end of a flight
SPAWN_TIMEOUT_S = 20.0


@dataclass(frozen=True, slots=True)
class RerunTarget:
    """A parsed `--rerun` value. `arg` is the path (save), URL (connect) or [HOST:]PORT (serve)."""

    mode: RerunMode
    arg: str | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise MavformationError(f"--rerun: unknown mode {self.mode!r} (choose from {', '.join(MODES)})")
        if self.mode == "save" and not self.arg:
            raise MavformationError("--rerun save: needs a PATH for the .rrd file")


def parse_target(tokens: list[str] | None, default: RerunTarget) -> RerunTarget:
    """`["save", "x.rrd"]`, `["spawn"]`, `["connect", URL]`, `["serve", "9877"]` -> RerunTarget."""
    if not tokens:
        return default
    if len(tokens) > 2:
        raise MavformationError(f"--rerun: expected MODE [ARG], got {' '.join(tokens)!r}")
    return RerunTarget(tokens[0], tokens[1] if len(tokens) == 2 else None)  # type: ignore[arg-type]


def add_rerun_argument(parser: argparse.ArgumentParser, default_help: str) -> None:
    parser.add_argument("--rerun", nargs="+", metavar="MODE", default=None,
                        help="save PATH | spawn [PORT] | connect [URL] | serve [[HOST:]PORT] | off "
                             f"({default_help})")


def _port(text: str | None, default: int) -> int:
    if not text:
        return default
    try:
        return int(text)
    except ValueError:
        raise MavformationError(f"--rerun: expected a port number, got {text!r}") from None


def _serve_address(arg: str | None) -> tuple[str, int]:
    host, _, port = (arg or "").rpartition(":")
    return host or "127.0.0.1", _port(port, DEFAULT_VIEWER_PORT)


def _listening(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=1.0):
            return True
    except OSError:
        return False


def _require_listener(url: str) -> None:
    """Fail at once, not at the end of a flight, when nothing listens at a `connect` URL."""
    parts = urlsplit(url)
    if not parts.scheme.startswith("rerun") or parts.hostname is None:
        raise MavformationError(f"--rerun connect: expected rerun+http://HOST:PORT/proxy, got {url!r}")
    if not _listening(parts.hostname, parts.port or DEFAULT_VIEWER_PORT):
        raise MavformationError(f"--rerun connect: nothing listens at {url} (start a viewer with "
                                "`rerun`, or use --rerun spawn | save PATH | serve)")


def spawn_viewer(port: int = DEFAULT_VIEWER_PORT, timeout_s: float = SPAWN_TIMEOUT_S) -> str:
    """Start the native viewer on 127.0.0.1:`port` (or reuse one already there); its gRPC URL.

    Started by hand rather than with `rr.spawn`, which listens on 0.0.0.0 and lets the viewer write
    into our stdout. The viewer outlives this process (it is the user's window,
    in its own session); one that exits at start-up (no display) raises a clear error.
    """
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    if _listening("127.0.0.1", port):
        return url
    with tempfile.TemporaryFile("w+") as errors:
        viewer = subprocess.Popen([str(rerun_cli()), "--port", str(port), "--bind", "127.0.0.1",
                                   "--expect-data-soon"], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                  stderr=errors, start_new_session=True,
                                  env=dict(os.environ, RERUN_ANALYTICS="0"))
        deadline = time.monotonic() + timeout_s
        up_since: float | None = None
        while time.monotonic() < deadline:
            if viewer.poll() is not None:
                errors.seek(0)
                lines = [line for line in errors.read().splitlines() if line.strip()] or ["no output"]
                why = lines[-1] if len(lines[-1]) <= 160 else "..." + lines[-1][-160:]
                raise MavformationError(f"--rerun spawn: the viewer exited at start-up ({why}); "
                                        "without a display use --rerun save PATH or serve")
            if up_since is None and _listening("127.0.0.1", port):
                up_since = time.monotonic()
            if up_since is not None and time.monotonic() - up_since > 1.0:  # still alive once up
                return url
            time.sleep(0.1)
    viewer.terminate()
    raise MavformationError(f"--rerun spawn: the viewer did not listen on 127.0.0.1:{port} "
                            f"within {timeout_s:.0f} s")


SERVE_PROMPT = "serving the recording; press Ctrl-C to stop"


def _stop_serving(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def serve_until_interrupted(sleep: Callable[[float], None] = time.sleep, *,
                            prompt: str = SERVE_PROMPT) -> None:
    """A `serve` recording lives in the server this process started: keep the process (and so the
    server) up until Ctrl-C, SIGTERM or SIGHUP, for the commands that end right after logging (replay,
    plan, fly). The prompt is printed inside the guard, so a Ctrl-C right after it still ends cleanly.
    SIGTERM and SIGHUP end the wait like Ctrl-C: their default action would skip the cleanup and leave
    the server (its own session) running."""
    previous = {signum: signal.signal(signum, _stop_serving) for signum in (signal.SIGTERM, signal.SIGHUP)}
    try:
        print(prompt, flush=True)
        while True:
            sleep(3600.0)
    except KeyboardInterrupt:
        return
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def serve_then_finish(rec: rr.RecordingStream) -> None:
    """For a `serve` target: keep serving until Ctrl-C, then close. Call it outside any event loop
    (asyncio's own SIGINT handler would swallow the first Ctrl-C)."""
    serve_until_interrupted()
    finish(rec)


def finish(rec: rr.RecordingStream) -> None:
    """Deliver what is buffered (at most FLUSH_TIMEOUT_S: a live viewer may be gone), close the sinks and
    stop a `serve` target's web server. A stream never attached gets the empty blueprint first."""
    from mavformation.telemetry.stream import DeferredStream  # noqa: PLC0415 - imports rerun

    if isinstance(rec, DeferredStream) and not rec.attached:
        from mavformation.telemetry import layout  # noqa: PLC0415 - imports rerun

        rec.attach(layout.make_blueprint(live=rec.live))
    try:
        rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
    except RuntimeError as exc:  # rerun reports an unreachable viewer this way
        log.warning("rerun: the recording was not fully delivered: %s", exc)
    rec.disconnect()
    if isinstance(rec, DeferredStream) and rec.server is not None:
        stop_process(rec.server)


def stop_process(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def web_viewer_url(host: str, web_port: int, grpc_port: int) -> str:
    """The address that opens the web viewer on the recording served at `host:grpc_port`."""
    return f"http://{host}:{web_port}/?url=" + quote(f"rerun+http://{host}:{grpc_port}/proxy", safe="")


def serve_web(host: str, grpc_port: int, web_port: int, *, memory_limit: str = SERVER_MEMORY_LIMIT,
              timeout_s: float = SPAWN_TIMEOUT_S) -> subprocess.Popen[bytes]:
    """Start `rerun --serve-web` on `host`: a gRPC proxy that keeps the recording for late viewers
    (at most `memory_limit`: then the oldest temporal messages go first) and the web viewer (HTTP).
    The SDK's own `serve_grpc` / `serve_web_viewer` cannot bind anything but 0.0.0.0, the CLI can. Its own
    session, so a Ctrl-C aimed at the flight leaves it serving until `finish` (or, at the latest, this
    process's exit: `atexit`). Not `--newest-first`: the web viewer then showed only its welcome page."""
    for port in (grpc_port, web_port):
        if _listening(host, port):
            raise MavformationError(f"--rerun serve: port {port} on {host} is already in use "
                                    "(give another: --rerun serve [HOST:]PORT, the web viewer takes PORT+1)")
    errors = tempfile.TemporaryFile()  # noqa: SIM115 - read below, closed with the process's end
    server = subprocess.Popen([str(rerun_cli()), "--serve-web", "--bind", host, "--port", str(grpc_port),
                               "--web-viewer-port", str(web_port), "--server-memory-limit",
                               memory_limit],
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=errors,
                              start_new_session=True, env=dict(os.environ, RERUN_ANALYTICS="0"))
    atexit.register(stop_process, server)  # however this process ends, short of being killed
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if server.poll() is not None:
            errors.seek(0)
            lines = [ln for ln in errors.read().decode(errors="replace").splitlines() if ln.strip()]
            raise MavformationError(f"--rerun serve: rerun --serve-web exited at start-up "
                                    f"({(lines or ['no output'])[-1][-160:]})")
        if _listening(host, grpc_port) and _listening(host, web_port):
            errors.close()
            return server
        time.sleep(0.1)
    stop_process(server)
    errors.close()
    raise MavformationError(f"--rerun serve: rerun --serve-web did not listen on {host}:{grpc_port} and "
                            f":{web_port} within {timeout_s:.0f} s")


def open_rerun(target: RerunTarget, *, recording_id: str, also_save: str | Path | None = None,
               application_id: str | None = None, blueprint: rrb.Blueprint | None = None,
               batcher: rr.ChunkBatcherConfig | None = None,
               server_memory_limit: str = SERVER_MEMORY_LIMIT) -> DeferredStream | None:
    """A new recording stream for `target` (None for `off`).

    `recording_id` should name the flight (the same id merges streams in the viewer). `also_save`
    adds a file sink to a live target, so `fly --rerun spawn` still leaves `flight.rrd` behind.
    `application_id` defaults to `layout.APP_ID`. `server_memory_limit`: what a `serve` target's
    proxy keeps for late viewers. With `blueprint` the sinks are attached at once;
    without, they wait for the first `attach` (the `RerunSink` attaches once it knows the vehicles
    and the world, so a file holds exactly one blueprint, ahead of the recording: see `stream.py`).
    """
    if target.mode == "off":
        return None
    import rerun as rr  # noqa: PLC0415 - loaded only when a recording is made

    from mavformation.telemetry import layout  # noqa: PLC0415 - imports rerun
    from mavformation.telemetry.stream import DeferredStream  # noqa: PLC0415 - imports rerun

    sinks: list[rr.FileSink | rr.GrpcSink | rr.GrpcServerSink] = []
    files = [Path(p) for p in (target.arg if target.mode == "save" else None, also_save) if p is not None]
    for path in files:
        path.parent.mkdir(parents=True, exist_ok=True)
    server: subprocess.Popen[bytes] | None = None
    web_url: str | None = None
    if target.mode == "save":
        sinks.append(rr.FileSink(str(target.arg)))
    elif target.mode == "spawn":
        sinks.append(rr.GrpcSink(spawn_viewer(_port(target.arg, DEFAULT_VIEWER_PORT))))
    elif target.mode == "connect":
        url = target.arg or DEFAULT_CONNECT_URL
        _require_listener(url)
        sinks.append(rr.GrpcSink(url))
    else:
        host, port = _serve_address(target.arg)
        server = serve_web(host, port, port + 1, memory_limit=server_memory_limit)
        web_url = web_viewer_url(host, port + 1, port)
        sinks.append(rr.GrpcSink(f"rerun+http://{host}:{port}/proxy"))
        log.warning("rerun: serving the recording at rerun+http://%s:%d/proxy; watch it in a browser at %s",
                    host, port, web_url)
    if also_save is not None and target.mode != "save":
        sinks.append(rr.FileSink(str(also_save)))
    rec = DeferredStream(application_id or layout.APP_ID, recording_id=recording_id, sinks=sinks,
                         live=target.mode != "save", batcher=batcher, server=server, web_url=web_url)
    if blueprint is not None:
        rec.attach(blueprint)
    return rec


def rerun_cli() -> Path:
    """The `rerun` binary bundled with rerun-sdk (the console script is only on PATH inside a venv)."""
    import rerun_cli as bundled  # noqa: PLC0415 - ships with rerun-sdk

    exe = Path(bundled.__file__).parent / "rerun"
    if exe.is_file():
        return exe
    found = shutil.which("rerun")
    if found is None:
        raise MavformationError("rerun: the viewer/CLI binary of rerun-sdk was not found")
    return Path(found)
