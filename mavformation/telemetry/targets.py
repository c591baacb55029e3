"""Where a recording goes: `--rerun save PATH | spawn | connect URL | serve [[HOST:]PORT]`.

`open_rerun` builds one explicit `rr.RecordingStream` (never the global one) with wall-clock
`log_time` off, so the same flight gives the same file. Anything served binds to 127.0.0.1 unless a
host is given explicitly. A live target can also write a file at the same time (`also_save`).
rerun is imported only when a stream is opened, so commands whose recording is optional (`plan`) can
declare `--rerun` with `add_rerun_argument` without paying the rerun import (~0.5 s).
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from mavformation.errors import MavformationError

if TYPE_CHECKING:
    import rerun as rr

log = logging.getLogger(__name__)

RerunMode = Literal["save", "spawn", "connect", "serve", "off"]
MODES: tuple[RerunMode, ...] = ("save", "spawn", "connect", "serve", "off")
DEFAULT_VIEWER_PORT = 9876
DEFAULT_CONNECT_URL = f"rerun+http://127.0.0.1:{DEFAULT_VIEWER_PORT}/proxy"
SERVER_MEMORY_LIMIT = "256MiB"  # a one-minute 7-vehicle flight is ~2 MB; the oldest data goes first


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
                        help="save PATH | spawn | connect [URL] | serve [[HOST:]PORT] | off "
                             f"({default_help})")


def _serve_address(arg: str | None) -> tuple[str, int]:
    if not arg:
        return "127.0.0.1", DEFAULT_VIEWER_PORT
    host, _, port = arg.rpartition(":")
    try:
        return host or "127.0.0.1", int(port)
    except ValueError:
        raise MavformationError(f"--rerun serve: expected [HOST:]PORT, got {arg!r}") from None


def open_rerun(target: RerunTarget, *, recording_id: str, also_save: str | Path | None = None,
               application_id: str | None = None,
               batcher: rr.ChunkBatcherConfig | None = None) -> rr.RecordingStream | None:
    """A new recording stream connected to `target` (None for `off`).

    `recording_id` should name the flight (the same id merges streams in the viewer). `also_save`
    adds a file sink to a live target, so `fly --rerun spawn` still leaves `flight.rrd` behind.
    `application_id` defaults to `layout.APP_ID`.
    """
    if target.mode == "off":
        return None
    import rerun as rr  # noqa: PLC0415 - loaded only when a recording is made

    from mavformation.telemetry import layout  # noqa: PLC0415 - imports rerun

    rec = rr.RecordingStream(application_id or layout.APP_ID, recording_id=recording_id,
                             batcher_config=batcher)
    rec.set_log_time_enabled(False)
    blueprint = layout.make_blueprint()
    sinks: list[rr.FileSink | rr.GrpcSink | rr.GrpcServerSink] = []
    files = [Path(p) for p in (target.arg if target.mode == "save" else None, also_save) if p is not None]
    for path in files:
        path.parent.mkdir(parents=True, exist_ok=True)
    if target.mode == "save":
        sinks.append(rr.FileSink(str(target.arg)))
    elif target.mode == "spawn":
        # the detached viewer inherits stdout/stderr (RERUN.md §7.9); it is the user's window
        rec.spawn(connect=False, default_blueprint=blueprint)
        sinks.append(rr.GrpcSink(DEFAULT_CONNECT_URL))
    elif target.mode == "connect":
        sinks.append(rr.GrpcSink(target.arg or DEFAULT_CONNECT_URL))
    else:
        host, port = _serve_address(target.arg)
        # the server keeps the recording for viewers that connect late: cap it on long flights
        server = rr.GrpcServerSink(bind_ip=host, port=port, server_memory_limit=SERVER_MEMORY_LIMIT)
        log.warning("rerun: serving the recording at %s", server.uri)
        sinks.append(server)
    if also_save is not None and target.mode != "save":
        sinks.append(rr.FileSink(str(also_save)))
    rec.set_sinks(*sinks, default_blueprint=blueprint)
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


def compact_rrd(path: str | Path, *, timeout_s: float = 120.0) -> tuple[int, int]:
    """Merge the many small chunks of a live recording (`rerun rrd optimize`), in place.

    Batched live logging writes one chunk per entity per flush; compaction cuts a one-minute 7-vehicle
    file to about a third, keeping every row and the embedded blueprints. Returns (bytes before, after).
    """
    source = Path(path)
    before = source.stat().st_size
    tmp = source.with_name(source.name + ".compact")
    env = dict(os.environ, RERUN_ANALYTICS="0")
    result = subprocess.run([str(rerun_cli()), "rrd", "optimize", str(source), "-o", str(tmp)],
                            capture_output=True, text=True, timeout=timeout_s, env=env, check=False)
    if result.returncode != 0 or not tmp.is_file():
        tmp.unlink(missing_ok=True)
        raise MavformationError(f"rerun rrd optimize {source} failed: {result.stderr.strip()[-300:]}")
    tmp.replace(source)
    return before, source.stat().st_size
