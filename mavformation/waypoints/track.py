"""A vehicle's planned track as timed waypoints: the fewest samples whose straight, constant-speed legs
stay within a tolerance of where the formation wants the vehicle *at each instant*.

The test is on position in time, not only on the path: between two chosen samples a and b, every
reference sample k must lie within `tol_m` of p_a + (t_k - t_a) / (t_b - t_a) (p_b - p_a). A vehicle that
flies each leg at its chord speed |p_b - p_a| / (t_b - t_a) is therefore never more than `tol_m` (plus its
own tracking error) from its formation target, and arrives at every waypoint when the formation does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class TimedTrack:
    """Waypoints (K, 2) in the core frame, their nominal arrival times (K,) and leg speeds (K - 1,)."""

    points_m: FloatArray
    times_s: FloatArray

    @property
    def leg_speeds_m_s(self) -> FloatArray:
        steps = np.hypot(*np.diff(self.points_m, axis=0).T)
        return np.asarray(steps / np.diff(self.times_s), dtype=np.float64)


def timed_waypoints(times_s: FloatArray, points_m: FloatArray, tol_m: float, max_leg_s: float) -> IntArray:
    """Indices of the samples kept (first and last always): legs grown greedily while the time-aligned
    chord test holds and the leg lasts at most `max_leg_s`."""
    t = np.asarray(times_s, dtype=np.float64)
    p = np.asarray(points_m, dtype=np.float64)
    if t.ndim != 1 or p.shape != (t.size, 2) or t.size < 2 or np.any(np.diff(t) <= 0.0):
        raise ValueError("timed_waypoints: need increasing times (K >= 2) and (K, 2) points")
    keep = [0]
    a = 0
    last = t.size - 1
    while a < last:
        b = a + 1
        while b < last and t[b + 1] - t[a] <= max_leg_s and _chord_ok(t, p, a, b + 1, tol_m):
            b += 1
        keep.append(b)
        a = b
    return np.asarray(keep, dtype=np.int64)


def _chord_ok(t: FloatArray, p: FloatArray, a: int, b: int, tol_m: float) -> bool:
    w = (t[a + 1:b] - t[a]) / (t[b] - t[a])
    chord = p[a] + w[:, None] * (p[b] - p[a])
    return bool(np.all(np.hypot(*(p[a + 1:b] - chord).T) <= tol_m))


def track_of(times_s: FloatArray, points_m: FloatArray, tol_m: float, max_leg_s: float) -> TimedTrack:
    keep = timed_waypoints(times_s, points_m, tol_m, max_leg_s)
    points = np.asarray(points_m, dtype=np.float64)
    return TimedTrack(points[keep], np.asarray(times_s, dtype=np.float64)[keep])
