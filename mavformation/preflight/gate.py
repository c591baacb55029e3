"""Preflight as the gate of a flight: `fly` hands `PreflightGate` to the flight as its ground check
(`runtime.flight.GroundCheck`), so the checks run on the flight's own healthy fleet, before anything arms.

No-go ends the flight on the ground with the failed checks as its reason; `dry_run` ends it there after
a go too. The steps a dry run will add once waypoint missions exist (uploading the fences and the
mission) belong after the checks, in `__call__`.
"""

from __future__ import annotations

from mavformation.bridge import Fleet
from mavformation.preflight.checks import Expectations
from mavformation.preflight.report import PreflightReport
from mavformation.preflight.runner import check_fleet


class PreflightGate:
    def __init__(self, expect: Expectations, *, dry_run: bool = False) -> None:
        self.expect = expect
        self.dry_run = dry_run
        self.report: PreflightReport | None = None

    async def __call__(self, fleet: Fleet) -> tuple[bool, str] | None:
        self.report = report = await check_fleet(fleet, self.expect)
        if not report.go:
            return False, report.reason()
        if self.dry_run:
            return True, f"dry run: {report.reason()}; nothing armed, nothing streamed"
        return None
