"""Estimate of one vehicle's clock (time_boot_ms) between its messages, on the ground's monotonic clock.

A simulator running K times faster than real time (or a lagging one) advances time_boot_ms K seconds
per ground second. The controller must follow that clock, so each link fits vehicle time against
ground arrival time over a sliding window (least squares: robust to arrival jitter) and extrapolates.
Pure: the caller passes the ground time in.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

_MIN_SPAN_S = 0.2  # ground seconds of samples needed before a fitted rate is trusted
_REBOOT_JUMP_S = 1.0
_LEAD_INTERVALS = 3.0  # extrapolate at most this many mean sample intervals past the newest stamp
_MIN_LEAD_S = 0.05  # vehicle time going back by more than this means a reboot: start over


@dataclass(slots=True)
class VehicleClock:
    """Sliding-window line fit vehicle_s ≈ rate · ground_s + offset.

    Attributes:
        window_s:  ground seconds of samples kept for the fit.
    """

    window_s: float = 2.0
    _samples: deque[tuple[float, float]] = field(default_factory=deque, init=False)
    _fit: tuple[float, float, float] | None = field(default=None, init=False)  # (rate, mean_g, mean_v)

    def observe(self, vehicle_s: float, ground_s: float) -> None:
        """One message stamped `vehicle_s` (time_boot) received at `ground_s`."""
        if self._samples and vehicle_s < self._samples[-1][1] - _REBOOT_JUMP_S:
            self._samples.clear()
        self._samples.append((ground_s, vehicle_s))
        while self._samples and self._samples[0][0] < ground_s - self.window_s:
            self._samples.popleft()
        self._fit = None

    @property
    def has_samples(self) -> bool:
        return bool(self._samples)

    def _fitted(self) -> tuple[float, float, float]:
        if self._fit is None:
            n = len(self._samples)
            mean_g = sum(g for g, _ in self._samples) / n
            mean_v = sum(v for _, v in self._samples) / n
            span = self._samples[-1][0] - self._samples[0][0]
            rate = 1.0
            if span >= _MIN_SPAN_S:
                sgg = sum((g - mean_g) ** 2 for g, _ in self._samples)
                sgv = sum((g - mean_g) * (v - mean_v) for g, v in self._samples)
                rate = max(sgv / sgg, 0.0)
            self._fit = (rate, mean_g, mean_v)
        return self._fit

    def rate(self) -> float:
        """Vehicle seconds per ground second (1.0 until the window spans 0.2 s)."""
        if not self._samples:
            return 1.0
        return self._fitted()[0]

    def estimate(self, ground_s: float) -> float:
        """The vehicle's clock at ground time `ground_s`; ValueError before the first sample."""
        if not self._samples:
            raise ValueError("VehicleClock.estimate: no time_boot_ms sample received yet")
        rate, mean_g, mean_v = self._fitted()
        newest = self._samples[-1][1]
        # never behind the newest stamp (a message cannot arrive before it was sent), and never more
        # than a few sample intervals ahead of it: if the vehicle (or a CPU-starved sim) stalls, its
        # clock stalls, and extrapolating the old rate would run away from it
        return min(max(mean_v + rate * (ground_s - mean_g), newest), newest + self._max_lead_s())

    def _max_lead_s(self) -> float:
        n = len(self._samples)
        interval = (self._samples[-1][1] - self._samples[0][1]) / (n - 1) if n > 1 else 0.0
        return max(_LEAD_INTERVALS * interval, _MIN_LEAD_S)
