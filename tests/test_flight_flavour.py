"""The same flight against the simulator's ArduPilot flavour: GUIDED instead of OFFBOARD, plain mode
numbers, relative take-off; the summary's safety numbers from telemetry."""

from __future__ import annotations

from pathlib import Path

import pytest

from mavformation.runtime.simproc import SimOptions
from tests.flight_cases import SPEEDUP, fly, read_tlog, short_mission

pytestmark = pytest.mark.integration


def test_short_mission_flies_against_the_ardupilot_flavour(tmp_path: Path) -> None:
    mission = short_mission(tmp_path)
    result = fly(tmp_path, mission, sim=SimOptions(speedup=SPEEDUP, flavour="ardupilot"), flavour="ardupilot",
                 flight={"wait_landed": True})
    summary = result.summary
    assert summary["success"], summary["outcome"]
    assert summary["safe_state"] == "all landed"
    assert not any(v["armed"] for v in summary["vehicles"]), summary["vehicles"]  # DISARM_DELAY heard
    assert summary["min_clearance_m"] > 0.0
    assert summary["min_separation_m"] >= 1.5
    assert summary["max_dpf_m"] is not None and summary["max_dpf_m"] <= 1.0
    assert summary["settings"]["flavour"] == "ardupilot"
    tlog = read_tlog(result.run_dir / "flight.tlog")
    for sysid in range(1, 8):
        assert tlog.counts[(sysid, "LOCAL_POSITION_NED")] > 100
        assert tlog.last_mode[sysid] == "LAND"  # ArduCopter mode 9, named by pymavlink
