"""telemetry layer (docs/architecture.md §1): sinks that record a flight; algorithms never log.

    sink.py        TelemetrySink protocol (what the runtime calls), FanoutSink, SIGNAL_NAMES
    rerun_sink.py  RerunSink: one explicit RecordingStream, batched columnar logging
    targets.py     --rerun save|spawn|connect|serve|off -> open_rerun(), finish(); the web viewer server
    stream.py      DeferredStream (one blueprint, sinks attached once), finish_file (.rrd + .rbl)
    tracks.py      vehicle tracks: every tapped position appended cheaply, sent in bulk
    rawframes.py   header and LOCAL_POSITION_NED straight from raw frames (for the frame tap)
    screenshot.py  headless viewer screenshots (one-shot, or paused at a time) and a rendered-map check
    layout.py      entity paths, colours, timelines, the default blueprint
    scene.py       static world / plan / maneuver logging shared by live and replay
    tlog.py        TlogWriter (pymavlink/MAVProxy format, bridge frame tap), iter_frames, read_tlog
    replay.py      tlog -> recording (load_tlog, replay, sample_tracks, recompute_signals)
    signals.py     δpf, separation, clearances and the flown affine shape from positions
    linkloss.py    per-vehicle link loss from MAVLink sequence gaps (live frame tap and replay)
    rundir.py      RunDirectorySink: scene.json + timeseries.csv, and their readers
    report.py      figures and markdown of a run directory (matplotlib, optional)
    overhead.py    TimedSink (per-tick cost in a real flight) and `mavformation bench telemetry`
"""
