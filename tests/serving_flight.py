"""A slow scripted flight logged to `--rerun serve` on a free loopback port, for the web viewer test:
prints the sink's "watch it in a browser at URL" line, then logs one tick every 0.1 s until Ctrl-C."""

from __future__ import annotations

import logging
import socket
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: `tests` importable
from mavformation.telemetry.rerun_sink import RerunSink
from mavformation.telemetry.targets import RerunTarget, finish, open_rerun
from tests.telemetry_cases import SYSIDS, scene_world, scripted_state


def _free_pair() -> int:
    """A port p with p + 1 free too (gRPC and web viewer)."""
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port + 1))
                return port
            except OSError:
                continue


def main() -> None:
    logging.basicConfig(stream=sys.stdout, level=logging.WARNING, format="%(message)s")
    rec = open_rerun(RerunTarget("serve", str(_free_pair())), recording_id="served-flight")
    assert rec is not None
    sink = RerunSink(rec, flush_every_ticks=2, keep_open=True)
    sink.on_world(scene_world(), (8.0, 50.0), (94.0, 50.0), inflation_m=1.55)
    sink.on_formation(SYSIDS, (1, 2, 3), ((1, 2), (2, 3), (3, 1), (1, 4)))
    sys.stdout.flush()
    try:
        for k in range(100_000):
            snapshot = {s: scripted_state(s, k) for s in SYSIDS}
            sink.on_tick(0.05 * k, snapshot, {}, {"dpf_actual": 0.1 + 0.05 * np.sin(0.1 * k)})
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        sink.close()
        finish(rec)


if __name__ == "__main__":
    main()
