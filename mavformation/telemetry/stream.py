"""A recording stream whose sinks are attached once, together with its one blueprint.

Why: Rerun 0.41's viewer opens a file through its local catalog, which streams the file's blueprint
store first and then the recording. A file holding several blueprint stores (one per
`send_blueprint`), or its blueprint only after the recording, intermittently opens on the error page
"Data source finished without loading a recording" (measured with `rerun --headless FILE
--screenshot-to`: 3 blueprint stores failed 4 of 5 opens, blueprint after the recording 2 of 15,
exactly one blueprint before the recording 0 of 15). A stream starts on Rerun's in-memory buffer;
`attach` sets the real sinks with the blueprint as their default, so that blueprint is the first and
only blueprint store of the file, and what was logged before is written after it.
"""

from __future__ import annotations

import subprocess
from collections.abc import Sequence
from typing import TypeAlias

import rerun as rr
import rerun.blueprint as rrb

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
