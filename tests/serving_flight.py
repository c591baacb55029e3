"""A slow scripted flight logged to `--rerun serve` on a free loopback port through the flight's own
recorders (`open_recorders`: the complete recording saved to argv[1], the live view served), for the
web viewer test: prints the "watch it in a browser at URL" line, then logs one tick (0.05 s of vehicle
time) every 0.1 s until Ctrl-C."""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: `tests` importable
from mavformation.state import FlightMode, LandedState, VehicleState
from mavformation.telemetry.recorders import open_recorders
from mavformation.telemetry.sink import FanoutSink
from mavformation.telemetry.targets import RerunTarget, finish
from mavformation.telemetry.webview import free_port_pair
from tests.telemetry_cases import SYSIDS, scene_world


def circling(sysid: int, k: int) -> VehicleState:
    """Vehicle `sysid` at tick k: on a 30 m circle round the map's centre, one lap a minute (so it
    stays on the map however long the test watches)."""
    phase = 2.0 * np.pi * (0.05 * k / 60.0 + sysid / len(SYSIDS))
    north, east = 50.0 + 30.0 * np.sin(phase), 50.0 + 30.0 * np.cos(phase)
    return VehicleState(sysid=sysid, time_s=0.05 * k, position_ned_m=[north, east, -10.0],
                        velocity_ned_m_s=[0.0, 0.0, 0.0], armed=True, mode=FlightMode.OFFBOARD,
                        landed_state=LandedState.IN_AIR, link_ok=True, age_s=0.01)


def main() -> None:
    logging.basicConfig(stream=sys.stdout, level=logging.WARNING, format="%(message)s")
    recorders = open_recorders(RerunTarget("serve", str(free_port_pair())), Path(sys.argv[1]),
                               recording_id="served-flight")
    assert recorders.serving is not None
    sink = FanoutSink(recorders.sinks)
    sink.on_world(scene_world(), (8.0, 50.0), (94.0, 50.0), inflation_m=1.55)
    sink.on_formation(SYSIDS, (1, 2, 3), ((1, 2), (2, 3), (3, 1), (1, 4)))
    sys.stdout.flush()
    try:
        for k in range(100_000):
            snapshot = {s: circling(s, k) for s in SYSIDS}
            sink.on_tick(0.05 * k, snapshot, {}, {"dpf_actual": 0.1 + 0.05 * np.sin(0.1 * k)})
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        sink.close()
        finish(recorders.serving)


if __name__ == "__main__":
    main()
