"""The flight tests' hang detection: a flight is stopped when it stops showing life, not when slow."""

from __future__ import annotations

import asyncio

import pytest

from tests import flight_cases


def test_a_flight_that_stops_ticking_is_stopped_and_named(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(flight_cases, "STALL_S", 0.3)
    live = flight_cases._Liveness(None)
    live.line("taking off")

    async def silent() -> flight_cases.FlyResult:
        await asyncio.sleep(30.0)
        raise AssertionError("not stopped")

    with pytest.raises(TimeoutError, match=r"no progress for 0 s \(last: taking off\)"):
        asyncio.run(flight_cases._unless_stalled(silent(), live))


def test_a_slow_flight_that_keeps_showing_life_finishes(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(flight_cases, "STALL_S", 0.5)
    seen: list[str] = []
    live = flight_cases._Liveness(seen.append)

    async def slow() -> str:
        for step in range(4):  # 1.6 s in all, never 0.5 s without a step
            await asyncio.sleep(0.4)
            live.line(f"step {step}")
        return "landed"

    assert asyncio.run(flight_cases._unless_stalled(slow(), live)) == "landed"  # type: ignore[arg-type]
    assert seen == ["step 0", "step 1", "step 2", "step 3"]
