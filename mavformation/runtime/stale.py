"""The stale-vehicle policy of the control loop: hold the formation while a position is late, resume
when it is fresh again, abort once it is too old.

Pure (ages in, a verdict out) so the stale -> hold -> resume / abort machine can be property-tested
without a fleet. Thresholds are `failsafe.FailsafeTiming`'s, in vehicle seconds of position age; an age
of NaN (no position yet) is stale: it is not a position.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from mavformation.runtime.failsafe import FailsafeTiming


@dataclass(frozen=True, slots=True)
class StaleVerdict:
    """One tick's decision, by formation index."""

    stale: tuple[int, ...]  # older than hold_after_s (or NaN) now
    went_stale: tuple[int, ...]  # stale now, fresh on the previous tick
    came_back: tuple[int, ...]  # fresh now, stale on the previous tick
    abort: int | None  # the oldest stale vehicle when it is past abort_after_s (the flight aborts)

    @property
    def holding(self) -> bool:
        """The formation holds: someone is stale, nobody too old yet."""
        return bool(self.stale) and self.abort is None


@dataclass(slots=True)
class StalePolicy:
    """Which vehicles are stale since when, across ticks."""

    timing: FailsafeTiming
    since_s: dict[int, float] = field(default_factory=dict)  # stale vehicle -> the tick it went stale

    def update(self, ages_s: Sequence[float], now_s: float) -> StaleVerdict:
        stale = tuple(i for i, age in enumerate(ages_s) if not age <= self.timing.hold_after_s)
        went = tuple(i for i in stale if i not in self.since_s)
        back = tuple(i for i in self.since_s if i not in stale)
        for i in went:
            self.since_s[i] = now_s
        for i in back:
            del self.since_s[i]
        abort = None
        if stale:
            worst = max(stale, key=lambda i: math.inf if math.isnan(ages_s[i]) else ages_s[i])
            if not ages_s[worst] <= self.timing.abort_after_s:
                abort = worst
        return StaleVerdict(stale, went, back, abort)
