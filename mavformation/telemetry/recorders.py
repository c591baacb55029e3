"""A flight's Rerun recorders for a `--rerun` target: the complete recording, and for `serve` the
light live view beside it.

`save`, `spawn` and `connect` get one `RerunSink` (a live target also saves `rrd`). `serve` gets two
streams with the same recording id: the `RerunSink` writing every received position to `rrd` only,
and a `LiveViewSink` feeding the served proxy a few messages a second (`liveview.py` says why), its
proxy bounded to `LIVE_SERVER_MEMORY_LIMIT`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mavformation.telemetry.liveview import LiveViewSink
from mavformation.telemetry.rerun_sink import RerunSink
from mavformation.telemetry.sink import TelemetrySink
from mavformation.telemetry.stream import DeferredStream
from mavformation.telemetry.targets import LIVE_SERVER_MEMORY_LIMIT, RerunTarget, open_rerun


@dataclass(frozen=True, slots=True)
class Recorders:
    """`recorder`: the sink of the complete recording (its `tap` takes the bridge's frames), saved to
    `saved`; `sinks`: every Rerun sink to feed; `serving`: a `serve` target's live stream, left open
    on close (serve it, then `targets.finish` it)."""

    recorder: RerunSink | None
    sinks: tuple[TelemetrySink, ...]
    saved: Path | None
    serving: DeferredStream | None


def open_recorders(target: RerunTarget, rrd: Path, *, recording_id: str) -> Recorders:
    """The recorders of one flight; `rrd` is where a live target's complete recording is saved."""
    if target.mode == "off":
        return Recorders(None, (), None, None)
    if target.mode == "serve":
        live = open_rerun(target, recording_id=recording_id, server_memory_limit=LIVE_SERVER_MEMORY_LIMIT)
        full = open_rerun(RerunTarget("save", str(rrd)), recording_id=recording_id)
        assert live is not None and full is not None  # only "off" opens no stream
        recorder = RerunSink(full, compact_path=rrd)
        return Recorders(recorder, (recorder, LiveViewSink(live, keep_open=True)), rrd, live)
    saved = Path(str(target.arg)) if target.mode == "save" else rrd
    rec = open_rerun(target, recording_id=recording_id, also_save=None if target.mode == "save" else rrd)
    assert rec is not None
    recorder = RerunSink(rec, compact_path=saved)
    return Recorders(recorder, (recorder,), saved, None)
