"""The ground's stale-vehicle policy (runtime/stale.py) as a state machine: vehicles fall silent and come
back while the clock runs; the formation must hold exactly while someone is late, resume when all are
fresh, and abort once the oldest silence passes the window — and say each transition once."""

from __future__ import annotations

import math

from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule

from mavformation.runtime.failsafe import FailsafeTiming
from mavformation.runtime.stale import StalePolicy

TIMING = FailsafeTiming(hold_after_s=0.5, abort_after_s=2.0, vehicle_timeout_s=2.5, limited_by="test")
N = 3
REPORT_AGE_S = 0.04  # a vehicle that is heard: its latest position is one report old


def test_an_outage_shorter_than_the_window_holds_then_resumes() -> None:
    policy = StalePolicy(TIMING)
    assert policy.update([0.04, 0.04], 0.0) == (verdict := policy.update([0.04, 0.04], 0.04))
    assert not verdict.holding and verdict.stale == ()
    held = policy.update([0.04, 0.6], 0.6)
    assert (held.stale, held.went_stale, held.came_back, held.abort) == ((1,), (1,), (), None)
    assert held.holding
    again = policy.update([0.04, 1.9], 1.9)
    assert (again.went_stale, again.holding) == ((), True)  # said once
    back = policy.update([0.04, 0.04], 2.0)
    assert (back.stale, back.came_back, back.holding) == ((), (1,), False)
    assert policy.since_s == {}


def test_the_oldest_silence_past_the_window_aborts_and_no_position_yet_counts_as_oldest() -> None:
    policy = StalePolicy(TIMING)
    assert policy.update([2.5, 1.0, 0.04], 0.0).abort == 0
    assert policy.update([1.0, math.nan, 0.04], 0.1).abort == 1


class StaleMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self._new_flight()

    def _new_flight(self) -> None:
        self.policy = StalePolicy(TIMING)
        self.now = 0.0
        self.silent_since: list[float | None] = [None] * N  # None: heard every tick
        self.was_stale: set[int] = set()
        self.went_at: dict[int, float] = {}  # the tick each stale vehicle went stale

    def _ages(self) -> list[float]:
        return [REPORT_AGE_S if s is None else self.now - s + REPORT_AGE_S for s in self.silent_since]

    @rule(i=st.integers(0, N - 1))
    def cut(self, i: int) -> None:
        if self.silent_since[i] is None:
            self.silent_since[i] = self.now

    @rule(i=st.integers(0, N - 1))
    def restore(self, i: int) -> None:
        self.silent_since[i] = None

    @rule(dt=st.floats(0.04, 0.8))
    def tick(self, dt: float) -> None:
        self.now += dt
        ages = self._ages()
        verdict = self.policy.update(ages, self.now)
        stale = {i for i, age in enumerate(ages) if age > TIMING.hold_after_s}
        assert set(verdict.stale) == stale
        assert set(verdict.went_stale) == stale - self.was_stale
        assert set(verdict.came_back) == self.was_stale - stale
        oldest = max(ages)
        if oldest > TIMING.abort_after_s:
            assert verdict.abort is not None and ages[verdict.abort] == oldest and not verdict.holding
            self._new_flight()  # that flight is over: the machine goes on with the next one
            return
        else:
            assert verdict.abort is None
            assert verdict.holding == bool(stale)
        self.was_stale = stale
        self.went_at = {i: self.went_at.get(i, self.now) for i in stale}

    @invariant()
    def stale_since_is_the_tick_it_went_stale(self) -> None:
        assert self.policy.since_s == self.went_at


TestStaleHoldResumeAbort = StaleMachine.TestCase
TestStaleHoldResumeAbort.settings = settings(max_examples=60, stateful_step_count=30, deadline=None)
