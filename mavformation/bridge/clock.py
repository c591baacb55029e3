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
_REBOOT_JUMP_S = 1.0  # vehicle time going back by more than this means a reboot: start over
_LEAD_INTERVALS = 3.0  # extrapolate at most this many mean sample intervals past the newest stamp
_MIN_LEAD_S = 0.05
_REBASE_WINDOWS = 8.0  # re-base the running sums once the newest sample is this many windows from the origin


@dataclass(slots=True)
class VehicleClock:
    """Sliding-window line fit vehicle_s ≈ rate · ground_s + offset.

    The fit is kept as running sums (Σg, Σv, Σgg, Σgv over the window), so observing a message and
    reading the estimate are O(1): at a sim speed-up of 20 a link delivers ~1000 stamped messages per
    ground second, and the control loop reads the clock several times per tick. The sums are taken
    relative to an origin sample, re-based every few windows, so they stay small and the centred sums
    (differences of large numbers otherwise) keep their precision in long flights.

    Attributes:
        window_s:  ground seconds of samples kept for the fit.
    """

    window_s: float = 2.0
    _samples: deque[tuple[float, float]] = field(default_factory=deque, init=False)  # (g, v) - origin
    _origin: tuple[float, float] = field(default=(0.0, 0.0), init=False)
    _sums: list[float] = field(default_factory=lambda: [0.0] * 4, init=False)  # Σg, Σv, Σgg, Σgv
    _fit: tuple[float, float, float] | None = field(default=None, init=False)  # (rate, mean_g, mean_v)

    def observe(self, vehicle_s: float, ground_s: float) -> None:
        """One message stamped `vehicle_s` (time_boot) received at `ground_s`."""
        samples = self._samples
        g0, v0 = self._origin
        if samples and vehicle_s - v0 < samples[-1][1] - _REBOOT_JUMP_S:
            samples.clear()
        if not samples:
            self._origin = g0, v0 = ground_s, vehicle_s
            self._sums = [0.0] * 4
        g, v = ground_s - g0, vehicle_s - v0
        samples.append((g, v))
        sums = self._sums
        sums[0] += g
        sums[1] += v
        sums[2] += g * g
        sums[3] += g * v
        oldest = g - self.window_s
        while samples[0][0] < oldest:
            og, ov = samples.popleft()
            sums[0] -= og
            sums[1] -= ov
            sums[2] -= og * og
            sums[3] -= og * ov
        if g > _REBASE_WINDOWS * self.window_s:
            self._rebase()
        self._fit = None

    def _rebase(self) -> None:
        """Move the origin to the oldest sample and recompute the sums exactly (amortised O(1))."""
        bg, bv = self._samples[0]
        g0, v0 = self._origin
        self._origin = (g0 + bg, v0 + bv)
        self._samples = deque((g - bg, v - bv) for g, v in self._samples)
        self._sums = [sum(g for g, _ in self._samples), sum(v for _, v in self._samples),
                      sum(g * g for g, _ in self._samples), sum(g * v for g, v in self._samples)]

    @property
    def has_samples(self) -> bool:
        return bool(self._samples)

    def _fitted(self) -> tuple[float, float, float]:
        if self._fit is None:
            n = len(self._samples)
            sg, sv, sgg, sgv = self._sums
            mean_g, mean_v = sg / n, sv / n
            span = self._samples[-1][0] - self._samples[0][0]
            rate = 1.0
            if span >= _MIN_SPAN_S:
                # centred sums: Σ(g - ḡ)² = Σgg - n ḡ², Σ(g - ḡ)(v - v̄) = Σgv - n ḡ v̄
                var_g = sgg - sg * mean_g
                cov_gv = sgv - sg * mean_v
                rate = max(cov_gv / var_g, 0.0) if var_g > 0.0 else 1.0
            g0, v0 = self._origin
            self._fit = (rate, g0 + mean_g, v0 + mean_v)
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
        newest = self._origin[1] + self._samples[-1][1]
        # never behind the newest stamp (a message cannot arrive before it was sent), and never more
        # than a few sample intervals ahead of it: if the vehicle (or a CPU-starved sim) stalls, its
        # clock stalls, and extrapolating the old rate would run away from it
        return min(max(mean_v + rate * (ground_s - mean_g), newest), newest + self._max_lead_s())

    def _max_lead_s(self) -> float:
        n = len(self._samples)
        interval = (self._samples[-1][1] - self._samples[0][1]) / (n - 1) if n > 1 else 0.0
        return max(_LEAD_INTERVALS * interval, _MIN_LEAD_S)
