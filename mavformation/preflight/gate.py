"""Preflight as the gate of a flight: `fly` hands `PreflightGate` to the flight as its ground check
(`runtime.flight.GroundCheck`), so the checks run on the flight's own healthy fleet, before anything arms.

No-go ends the flight on the ground with the failed checks as its reason; `dry_run` ends it there after
a go too, once `upload` (when given: the waypoint plans, fences and rally points, verified) has run.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable

from mavformation.bridge import Fleet
from mavformation.preflight.checks import Expectations
from mavformation.preflight.report import PreflightReport
from mavformation.preflight.runner import check_fleet


class PreflightGate:
    def __init__(self, expect: Expectations, *, dry_run: bool = False,
                 upload: Callable[[Fleet], Awaitable[str]] | None = None) -> None:
        self.expect = expect
        self.dry_run = dry_run
        self.upload = upload  # a dry run's last step on a go: what it did, as a clause
        self.report: PreflightReport | None = None

    async def __call__(self, fleet: Fleet) -> tuple[bool, str] | None:
        self.report = report = await check_fleet(fleet, self.expect)
        if not report.go:
            return False, report.reason()
        if self.dry_run:
            uploaded = f"; {await self.upload(fleet)}" if self.upload is not None else ""
            return True, f"dry run: {report.reason()}{uploaded}; nothing armed, nothing streamed"
        return None
