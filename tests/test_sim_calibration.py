"""The built-in simulator against recorded real-autopilot traces (tests/data/sitl/, docs/calibration.md).

Each trace's setpoint stream is replayed in-process through the simulator's own setpoint decoding and
point-mass dynamics with the flavour's tuning of the parameters the trace was recorded with; the
simulated track must stay within 0.5 m RMS of the recorded one. The lowered-limit traces must be slower
on the real autopilot and, with the same parameter set in the sim, in the sim too.
`mavformation bench calibration` prints the same numbers as a table.
"""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest
from mavformation_sim.calibration.replay import replay
from mavformation_sim.calibration.trace import Trace, read_trace, write_trace

DATA = Path(__file__).parent / "data" / "sitl"
TRACES = sorted(DATA.glob("*.csv.gz"))
RMS_LIMIT_M = 0.5
# (default trace, trace recorded with one limit lowered): the lowered one must rise slower in both
SLOWER = [("px4_sih_default.csv.gz", "px4_sih_tilt_20.csv.gz"),
          ("ap_copter_default.csv.gz", "ap_copter_wpnav_accel_100.csv.gz")]


@pytest.mark.parametrize("path", TRACES, ids=[p.name for p in TRACES])
def test_sim_stays_within_half_a_metre_of_the_recorded_track(path: Path) -> None:
    result = replay(read_trace(path))
    print(f"{path.name}: RMS {result.rms_m:.3f} m, peak {result.peak_m:.3f} m")
    assert result.rms_m <= RMS_LIMIT_M


@pytest.mark.parametrize(("default", "lowered"), SLOWER)
def test_a_lowered_limit_is_slower_on_the_autopilot_and_in_the_sim(default: str, lowered: str) -> None:
    base, slow = replay(read_trace(DATA / default)), replay(read_trace(DATA / lowered))
    assert slow.rise_time_s(simulated=False) > base.rise_time_s(simulated=False)
    assert slow.rise_time_s(simulated=True) > base.rise_time_s(simulated=True)


def test_a_trace_survives_writing_and_reading(tmp_path: Path) -> None:
    original = read_trace(TRACES[0])
    copy = tmp_path / "copy.csv.gz"
    write_trace(copy, original)
    again = read_trace(copy)
    assert again.meta == original.meta and again.params == original.params
    assert np.allclose(again.setpoints, original.setpoints) and np.allclose(again.states, original.states)


def test_a_malformed_trace_is_named_with_its_row(tmp_path: Path) -> None:
    bad = Trace({"flavour": "px4"}, np.array([[0.0, 3576, 0, 0, -5, 0, 0, 0]]), np.zeros((1, 7)))
    path = tmp_path / "bad.csv.gz"
    write_trace(path, bad)
    with gzip.open(path, "rt") as f:
        text = f.read().replace("lp,0.000", "xx,0.000")
    with gzip.open(path, "wt") as f:
        f.write(text)
    with pytest.raises(ValueError, match=r"bad\.csv\.gz: data row 3: kind 'xx'"):
        read_trace(path)
