"""A vehicle whose estimator disagrees with itself: reported velocities that its own positions deny.

An autopilot reports its position and velocity from one estimator, so over a few seconds the reported
positions move by what the reported velocities integrate to, up to the estimator's corrections. Flown
against 7 PX4 SIH instances, one reported +1.1 m/s north for 12 s while its positions drifted 0.04 m/s
south: its controller, trusting that velocity, held it 1.1-1.5 m off a setpoint that stood still, the
separation guard's prediction (which carries velocities on) was wrong for it, and its neighbour came to
0.29 m. A formation cannot be flown around such a vehicle, so the flight aborts (every vehicle holds or
lands) once the disagreement over `WINDOW_S` passes `MAX_MISMATCH_M`.

The bound comes from those flights' tlogs, over 10 s windows: ArduCopter SITL at most 0.38 m; healthy PX4
SIH vehicles (27 vehicle-flights) a median of 1.5 m and at most 6.5 m, its velocity estimate being that
loose on this machine; the faulty one 11.7 m. At 8 m the watch would have stopped that flight 6 s before
the breach and no other.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

WINDOW_S = 10.0  # vehicle seconds of reports compared
MIN_SPAN_S = 7.5  # a window judged must cover at least this much
MAX_GAP_S = 0.5  # a longer gap between reports starts the window again (an outage, a lossy spell)
MAX_MISMATCH_M = 8.0  # 0.8 m/s off on average over the window


class EstimatorWatch:
    """Per vehicle, (time, position, velocity, integrated velocity) of its reports over the last
    `WINDOW_S`."""

    def __init__(self, count: int) -> None:
        self._reports: list[deque[tuple[float, FloatArray, FloatArray, FloatArray]]] = \
            [deque() for _ in range(count)]

    def observe(self, stamps_s: FloatArray, xy: FloatArray, vel: FloatArray
                ) -> tuple[int, float, float] | None:
        """Take each vehicle's latest report (its own clock, mission-frame position and velocity, (N, 2));
        (index, mismatch m, window s) of the first vehicle over `MAX_MISMATCH_M`, else None."""
        for i, reports in enumerate(self._reports):
            t = float(stamps_s[i])
            if not np.isfinite(t) or (reports and t <= reports[-1][0]):
                continue  # no report yet, or the one already taken
            v = np.array(vel[i], dtype=np.float64)
            if reports and t - reports[-1][0] > MAX_GAP_S:
                reports.clear()
            if reports:
                t0, _, v0, integrated0 = reports[-1]
                integrated = integrated0 + 0.5 * (v + v0) * (t - t0)
            else:
                integrated = np.zeros(2)
            reports.append((t, np.array(xy[i], dtype=np.float64), v, integrated))
            while t - reports[0][0] > WINDOW_S:
                reports.popleft()
            span = t - reports[0][0]
            if span < MIN_SPAN_S:
                continue
            first, last = reports[0], reports[-1]
            mismatch = float(np.hypot(*((last[1] - first[1]) - (last[3] - first[3]))))
            if mismatch > MAX_MISMATCH_M:
                return i, mismatch, span
        return None
