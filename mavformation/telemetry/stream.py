"""A recording stream whose sinks are attached once, with its one blueprint; and the finished file.

Why the file ends up without a blueprint: Rerun 0.41's viewer opens a file (`rerun FILE`, also
`--headless ... --screenshot-to`) through its local catalog, which streams the file's blueprint store
and then, separately, the recording. A screen drawn between the two stays on "Failed to load File:
Data source finished without loading a recording" (the debug log shows the UI's first frame landing
after the blueprint download and before "Streaming StoreId(Recording ...)"). The longer the blueprint
takes, the likelier: three blueprint stores (one per `send_blueprint`, what the live sink used to
write) failed 4 of 5 opens; one blueprint of a real 5 MB flight still 3 of 6 on this loaded machine;
the same files without a blueprint store opened every time (14 of 14). So `finish_file` keeps only the
recording in `FILE.rrd` and writes the blueprint beside it as `FILE.rbl` (`rerun FILE.rrd FILE.rbl`
opened 6 of 6 with the layout). Live viewers get the blueprint over gRPC, where no catalog is involved.

A stream starts on Rerun's in-memory buffer; `attach` sets the real sinks with the blueprint as their
default, so there is exactly one blueprint, and what was logged before is delivered after it.
"""

from __future__ import annotations

import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import TypeAlias

import rerun as rr
import rerun.blueprint as rrb

from mavformation.telemetry.layout import APP_ID

Sink: TypeAlias = rr.FileSink | rr.GrpcSink | rr.GrpcServerSink


class DeferredStream(rr.RecordingStream):
    """An `rr.RecordingStream` (no wall-clock `log_time`) holding its sinks until `attach`.

    `live`: the target shows the flight while it happens (spawn, connect, serve), so the blueprint
    follows the newest data. `server`: the `rerun --serve-web` process of a `serve` target (stopped
    by `targets.finish`), `web_url` the address of its web viewer.
    """

    def __init__(self, application_id: str, *, recording_id: str, sinks: Sequence[Sink], live: bool,
                 batcher: rr.ChunkBatcherConfig | None = None,
                 server: subprocess.Popen[bytes] | None = None, web_url: str | None = None) -> None:
        super().__init__(application_id, recording_id=recording_id, batcher_config=batcher)
        self.set_log_time_enabled(False)
        self._pending: tuple[Sink, ...] | None = tuple(sinks)
        self.live = live
        self.server = server
        self.web_url = web_url

    @property
    def attached(self) -> bool:
        return self._pending is None

    def attach(self, blueprint: rrb.Blueprint | None) -> None:
        """Connect the sinks, `blueprint` their default (the only one the file gets). Idempotent:
        later calls change nothing."""
        if self._pending is None:
            return
        sinks, self._pending = self._pending, None
        self.set_sinks(*sinks, default_blueprint=blueprint)


def blueprint_path(rrd: str | Path) -> Path:
    """Where `finish_file` puts the blueprint of `rrd`: beside it, `.rbl`."""
    return Path(rrd).with_suffix(".rbl")


def finish_file(rrd: str | Path, blueprint: rrb.Blueprint | None) -> tuple[int, int]:
    """Rewrite `rrd` with its recording store only, compacted (live logging writes one small chunk per
    entity per flush: this cuts a flight to about a third), and save `blueprint` as `rrd`'s `.rbl`.
    Every row is kept. Returns (bytes before, after)."""
    from rerun.chunk import OptimizationProfile, RrdReader  # noqa: PLC0415 - loaded when a file is finished

    path = Path(rrd)
    before = path.stat().st_size
    application_id = APP_ID
    reader = RrdReader(str(path))
    recordings = reader.recordings()
    if recordings:
        store = reader.stream(store=recordings[0]).collect(optimize=OptimizationProfile.LIVE)
        application_id = recordings[0].application_id
        tmp = path.with_name(path.name + ".tmp")
        store.write_rrd(tmp, application_id=application_id, recording_id=recordings[0].recording_id)
        tmp.replace(path)
    if blueprint is not None:  # a blueprint applies to the recordings of its application id
        blueprint.save(application_id, str(blueprint_path(path)))
    return before, path.stat().st_size
