"""Preflight: a go / no-go per vehicle before anything arms (`mavformation preflight`, and `fly`'s gate).

`probe.py` reads each vehicle (messages, parameters, TIMESYNC, sequence gaps), `checks.py` judges what
was read against what the mission needs (pure), `report.py` holds the verdicts (table, JSON),
`runner.py` runs them on a fleet or its own connection, `gate.py` puts them in front of a flight.
"""

from mavformation.preflight.checks import Expectations, start_slots_xy
from mavformation.preflight.gate import PreflightGate
from mavformation.preflight.report import Check, PreflightReport, VehicleReport
from mavformation.preflight.runner import (
    HOME_TOLERANCE_M,
    PreflightSettings,
    check_fleet,
    expectations,
    preflight,
)

__all__ = [
    "HOME_TOLERANCE_M",
    "Check",
    "Expectations",
    "PreflightGate",
    "PreflightReport",
    "PreflightSettings",
    "VehicleReport",
    "check_fleet",
    "expectations",
    "preflight",
    "start_slots_xy",
]
